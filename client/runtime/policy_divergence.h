// How far one policy moved from another: the KL divergence of their Gaussians over a set of
// states. The NP-REPS update bounds the KL of the *sample* weights by epsilon (Eq. 6); the
// policy fitted to those weights (Sec. 2.4-2.5) only approximates them, so its own distance
// from the policy that produced the data is worth watching: reps-experiment prints it and the
// service records it per iteration (IterationMetrics.policy_kl).
#ifndef REPS_CLIENT_RUNTIME_POLICY_DIVERGENCE_H_
#define REPS_CLIENT_RUNTIME_POLICY_DIVERGENCE_H_

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "client/runtime/rollout.h"

namespace reps {

// KL(N(mean_p, var_p I) || N(mean_q, var_q I)) in d = mean_p.size() dims:
// (d (var_p / var_q - 1 - log(var_p / var_q)) + |mean_p - mean_q|^2 / var_q) / 2.
// Requires var_p > 0 and var_q > 0 and equal mean sizes (not checked here; see MeanPolicyKl).
double GaussianKl(const Eigen::Ref<const Eigen::VectorXd>& mean_p, double var_p,
                  const Eigen::Ref<const Eigen::VectorXd>& mean_q, double var_q);

// The mean over the rows of `states` (n x state dims) of KL(next(.|s) || previous(.|s)), the
// policies' Gaussians before clipping to the action bounds. InvalidArgument (naming the policy
// and the value) for no states, a state-dim or action-dim mismatch, or a non-positive or
// non-finite variance at a state (a policy with variance 0, such as MeanPolicy, has no finite
// KL). Stateful policies (HeldDrawPolicy) must be passed as their inner policy.
absl::StatusOr<double> MeanPolicyKl(const Policy& next, const Policy& previous,
                                    const Eigen::Ref<const Eigen::MatrixXd>& states);

// The states at which the window's actions were taken, oldest roll-out first: for each
// roll-out its observations 0 .. T-1 (the final observation chose no action). Empty if the
// window has no steps.
Eigen::MatrixXd WindowActionStates(const std::vector<Rollout>& window);

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_POLICY_DIVERGENCE_H_
