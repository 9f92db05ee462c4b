#include "client/runtime/policy_divergence.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace reps {
namespace {

absl::Status CheckVariance(const char* which, double variance, int row) {
  if (std::isfinite(variance) && variance > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("policy KL: the ", which,
                                                 " policy's variance at state row ", row, " is ",
                                                 variance, "; it must be finite and > 0"));
}

}  // namespace

double GaussianKl(const Eigen::Ref<const Eigen::VectorXd>& mean_p, double var_p,
                  const Eigen::Ref<const Eigen::VectorXd>& mean_q, double var_q) {
  const double d = static_cast<double>(mean_p.size());
  const double ratio = var_p / var_q;
  return 0.5 * (d * (ratio - 1.0 - std::log(ratio)) + (mean_p - mean_q).squaredNorm() / var_q);
}

absl::StatusOr<double> MeanPolicyKl(const Policy& next, const Policy& previous,
                                    const Eigen::Ref<const Eigen::MatrixXd>& states) {
  if (states.rows() == 0) return absl::InvalidArgumentError("policy KL: no states given");
  if (next.state_dim() != previous.state_dim() || states.cols() != next.state_dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "policy KL: state dims differ: next policy ", next.state_dim(), ", previous policy ",
        previous.state_dim(), ", states ", states.cols()));
  }
  if (next.action_dim() != previous.action_dim()) {
    return absl::InvalidArgumentError(absl::StrCat("policy KL: action dims differ: next policy ",
                                                   next.action_dim(), ", previous policy ",
                                                   previous.action_dim()));
  }
  Eigen::MatrixXd mean_p, mean_q;
  Eigen::VectorXd var_p, var_q;
  next.EvaluateBatch(states, &mean_p, &var_p);
  previous.EvaluateBatch(states, &mean_q, &var_q);
  double sum = 0.0;
  for (Eigen::Index i = 0; i < states.rows(); ++i) {
    const int row = static_cast<int>(i);
    if (absl::Status st = CheckVariance("next", var_p(i), row); !st.ok()) return st;
    if (absl::Status st = CheckVariance("previous", var_q(i), row); !st.ok()) return st;
    sum += GaussianKl(mean_p.row(i).transpose(), var_p(i), mean_q.row(i).transpose(), var_q(i));
  }
  return sum / static_cast<double>(states.rows());
}

Eigen::MatrixXd WindowActionStates(const std::vector<Rollout>& window) {
  Eigen::Index rows = 0, cols = 0;
  for (const Rollout& r : window) {
    rows += r.steps();
    if (r.steps() > 0) cols = r.observations.cols();
  }
  Eigen::MatrixXd states(rows, cols);
  Eigen::Index at = 0;
  for (const Rollout& r : window) {
    if (r.steps() == 0) continue;
    states.middleRows(at, r.steps()) = r.observations.topRows(r.steps());
    at += r.steps();
  }
  return states;
}

}  // namespace reps
