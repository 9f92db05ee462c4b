#include "server/learner/feature_stats.h"

#include <algorithm>
#include <cstddef>
#include <memory>
#include <utility>

namespace reps {
namespace {

// Rows per block: 256 x 500 doubles is 1 MB, about one core's L2 here.
constexpr Eigen::Index kBlockRows = 256;

}  // namespace

FeatureFunction FeatureFunction::Referring(const FeatureMap& map) {
  const FeatureMap* m = &map;
  return FeatureFunction(
      [m](const Eigen::Ref<const Eigen::MatrixXd>& x) { return m->FeaturesBatch(x); },
      map.num_features());
}

BlockFeatures::BlockFeatures(FeatureFunction map, const Eigen::MatrixXd& inputs, bool hold)
    : map_(std::move(map)), inputs_(inputs) {
  const int64_t values = static_cast<int64_t>(inputs.rows()) * map_.num_features();
  if (!hold || values == 0 || values > kMaxHeldFeatureValues) return;
  // One matrix per block, as FeaturesBatch returns it: the products below then see the same
  // layout (and alignment) as on the streamed path, which their rounding depends on.
  for (Eigen::Index begin = 0; begin < inputs.rows(); begin += kBlockRows) {
    const Eigen::Index rows = std::min(kBlockRows, inputs.rows() - begin);
    held_.push_back(map_.FeaturesBatch(inputs.middleRows(begin, rows)));
  }
}

template <typename F>
void BlockFeatures::ForEachBlock(F&& f) const {
  std::size_t block = 0;
  for (Eigen::Index begin = 0; begin < inputs_.rows(); begin += kBlockRows, ++block) {
    const Eigen::Index rows = std::min(kBlockRows, inputs_.rows() - begin);
    if (!held_.empty()) {
      f(begin, held_[block]);
    } else {
      f(begin, map_.FeaturesBatch(inputs_.middleRows(begin, rows)));
    }
  }
}

FeatureStats BlockFeatures::Stats(const Eigen::VectorXd& weights,
                                  const Eigen::MatrixXd& targets) const {
  const Eigen::Index num = map_.num_features();
  const bool weighted = weights.size() > 0;
  const bool with_targets = targets.cols() > 0;
  FeatureStats s;
  s.gram = Eigen::MatrixXd::Zero(num, num);
  s.sum = Eigen::VectorXd::Zero(num);
  if (with_targets) s.cross = Eigen::MatrixXd::Zero(num, targets.cols());
  ForEachBlock([&](Eigen::Index begin, const Eigen::Ref<const Eigen::MatrixXd>& z) {
    const Eigen::Index rows = z.rows();
    if (weighted) {
      const Eigen::VectorXd w = weights.segment(begin, rows);
      s.sum.noalias() += z.transpose() * w;
      if (with_targets) {
        s.cross.noalias() += z.transpose() * (w.asDiagonal() * targets.middleRows(begin, rows));
      }
      const Eigen::MatrixXd zw = w.cwiseSqrt().asDiagonal() * z;
      s.gram.selfadjointView<Eigen::Lower>().rankUpdate(zw.transpose());
    } else {
      s.sum += z.colwise().sum().transpose();
      if (with_targets) s.cross.noalias() += z.transpose() * targets.middleRows(begin, rows);
      s.gram.selfadjointView<Eigen::Lower>().rankUpdate(z.transpose());
    }
  });
  s.gram.triangularView<Eigen::StrictlyUpper>() = s.gram.transpose();
  return s;
}

Eigen::MatrixXd BlockFeatures::Cross(const Eigen::MatrixXd& targets) const {
  Eigen::MatrixXd cross = Eigen::MatrixXd::Zero(map_.num_features(), targets.cols());
  ForEachBlock([&](Eigen::Index begin, const Eigen::Ref<const Eigen::MatrixXd>& z) {
    cross.noalias() += z.transpose() * targets.middleRows(begin, z.rows());
  });
  return cross;
}

Eigen::MatrixXd BlockFeatures::Project(const Eigen::MatrixXd& projection) const {
  Eigen::MatrixXd out(inputs_.rows(), projection.cols());
  ForEachBlock([&](Eigen::Index begin, const Eigen::Ref<const Eigen::MatrixXd>& z) {
    out.middleRows(begin, z.rows()).noalias() = z * projection;
  });
  return out;
}

FeatureStats AccumulateFeatureStats(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                    const Eigen::VectorXd& weights,
                                    const Eigen::MatrixXd& targets) {
  return BlockFeatures(map, inputs, /*hold=*/false).Stats(weights, targets);
}

Eigen::MatrixXd ProjectFeatures(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection) {
  return BlockFeatures(map, inputs, /*hold=*/false).Project(projection);
}

Eigen::MatrixXd ProjectFeatures(const FeatureFunction& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection) {
  return BlockFeatures(map, inputs, /*hold=*/false).Project(projection);
}

}  // namespace reps
