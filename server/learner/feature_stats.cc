#include "server/learner/feature_stats.h"

#include <algorithm>

namespace reps {
namespace {

// Rows per block: 256 x 500 doubles is 1 MB, about one core's L2 here.
constexpr Eigen::Index kBlockRows = 256;

}  // namespace

FeatureStats AccumulateFeatureStats(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                    const Eigen::VectorXd& weights,
                                    const Eigen::MatrixXd& targets) {
  const Eigen::Index num = map.num_features();
  const bool weighted = weights.size() > 0;
  const bool with_targets = targets.cols() > 0;
  FeatureStats s;
  s.gram = Eigen::MatrixXd::Zero(num, num);
  s.sum = Eigen::VectorXd::Zero(num);
  if (with_targets) s.cross = Eigen::MatrixXd::Zero(num, targets.cols());
  for (Eigen::Index begin = 0; begin < inputs.rows(); begin += kBlockRows) {
    const Eigen::Index rows = std::min(kBlockRows, inputs.rows() - begin);
    Eigen::MatrixXd z = map.FeaturesBatch(inputs.middleRows(begin, rows));
    if (weighted) {
      const Eigen::VectorXd w = weights.segment(begin, rows);
      s.sum.noalias() += z.transpose() * w;
      if (with_targets) {
        s.cross.noalias() += z.transpose() * (w.asDiagonal() * targets.middleRows(begin, rows));
      }
      z = w.cwiseSqrt().asDiagonal() * z;
    } else {
      s.sum += z.colwise().sum().transpose();
      if (with_targets) s.cross.noalias() += z.transpose() * targets.middleRows(begin, rows);
    }
    s.gram.selfadjointView<Eigen::Lower>().rankUpdate(z.transpose());
  }
  s.gram.triangularView<Eigen::StrictlyUpper>() = s.gram.transpose();
  return s;
}

Eigen::MatrixXd ProjectFeatures(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection) {
  Eigen::MatrixXd out(inputs.rows(), projection.cols());
  for (Eigen::Index begin = 0; begin < inputs.rows(); begin += kBlockRows) {
    const Eigen::Index rows = std::min(kBlockRows, inputs.rows() - begin);
    out.middleRows(begin, rows).noalias() =
        map.FeaturesBatch(inputs.middleRows(begin, rows)) * projection;
  }
  return out;
}

}  // namespace reps
