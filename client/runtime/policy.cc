#include "client/runtime/policy.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace reps {

absl::Status ActionBounds::Validate(const char* field) const {
  if (low.size() != high.size()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": low has ", low.size(),
                                                   " dims but high has ", high.size()));
  }
  if (low.size() == 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": at least one action dim needed"));
  }
  for (Eigen::Index d = 0; d < low.size(); ++d) {
    if (!std::isfinite(low(d)) || !std::isfinite(high(d)) || !(low(d) < high(d))) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", d,
                                                     "]: need finite low < high, got [", low(d),
                                                     ", ", high(d), "]"));
    }
  }
  return absl::OkStatus();
}

void Policy::EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                           Eigen::MatrixXd* means, Eigen::VectorXd* variances) const {
  means->resize(states.rows(), action_dim());
  variances->resize(states.rows());
  Eigen::VectorXd mean;
  for (Eigen::Index i = 0; i < states.rows(); ++i) {
    Evaluate(states.row(i).transpose(), &mean, &(*variances)(i));
    means->row(i) = mean.transpose();
  }
}

ActionSample Policy::Sample(const Eigen::Ref<const Eigen::VectorXd>& s, Rng& rng) const {
  ActionSample out;
  double variance = 0.0;
  Evaluate(s, &out.mean, &variance);
  out.stddev = std::sqrt(std::max(variance, 0.0));
  const ActionBounds& b = bounds();
  out.raw.resize(out.mean.size());
  out.action.resize(out.mean.size());
  for (Eigen::Index d = 0; d < out.mean.size(); ++d) {
    out.raw(d) = out.mean(d) + out.stddev * rng.Normal();
    const double clipped = std::min(std::max(out.raw(d), b.low(d)), b.high(d));
    if (clipped != out.raw(d)) out.clipped = true;
    out.action(d) = clipped;
  }
  return out;
}

Eigen::VectorXd Policy::MeanAction(const Eigen::Ref<const Eigen::VectorXd>& s) const {
  Eigen::VectorXd mean;
  double variance = 0.0;
  Evaluate(s, &mean, &variance);
  const ActionBounds& b = bounds();
  return mean.cwiseMax(b.low).cwiseMin(b.high);
}

}  // namespace reps
