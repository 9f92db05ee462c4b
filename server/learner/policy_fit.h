// Generalising the weighted samples to a policy (Sec. 2.4-2.5). Feature path, Eq. 15: weighted
// Bayesian linear regression in the policy features, S_n = (beta Phi^T W Phi + alpha I)^{-1},
// mean weights beta S_n Phi^T W A, with W = D^{-1} = diag(w); the result is the GaussianPolicy
// workers run, holding the lower Cholesky factor of S_n. Exact path, Eq. 16-17: the weighted GP
// mu(s) = k(s)^T (K + l D)^{-1} A, sigma^2(s) = k(s, s) + l - k(s)^T (K + l D)^{-1} k(s).
// Weights are normalised to mean 1 (uniform weights give ordinary BLR / GP regression) and
// floored at kMinPolicyWeight so that D stays finite.
#ifndef REPS_SERVER_LEARNER_POLICY_FIT_H_
#define REPS_SERVER_LEARNER_POLICY_FIT_H_

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/policy.h"
#include "server/learner/kernels.h"

namespace reps {

inline constexpr double kMinPolicyWeight = 1e-12;

// Weights scaled to mean 1 and floored at kMinPolicyWeight.
Eigen::VectorXd NormalizePolicyWeights(const Eigen::VectorXd& weights);

// OK when v is positive and finite; else InvalidArgument "<field> must be positive and finite,
// got <v>".
absl::Status CheckVariance(double v, const char* field);
// OK when every weight is finite and >= 0 and one is positive (its largest, so no sum can
// overflow); else InvalidArgument "<what> need finite values >= 0 with a positive sum".
absl::Status CheckPolicyWeights(const Eigen::VectorXd& weights, const char* what);

// Eq. 15 from its sufficient statistics: weighted_gram = Phi^T W Phi (L x L) and
// weighted_cross = Phi^T W A (L x action dims), with W the normalised weights.
absl::StatusOr<GaussianPolicy> FitFeaturePolicyFromStats(const FeatureMap& features,
                                                         const Eigen::MatrixXd& weighted_gram,
                                                         const Eigen::MatrixXd& weighted_cross,
                                                         double prior_variance,
                                                         double noise_variance,
                                                         const ActionBounds& bounds);

// Eq. 15. phi: n x L features of the states under `features`; actions: n x action dims;
// weights: n (any positive scale). prior_variance = 1/alpha, noise_variance = 1/beta.
absl::StatusOr<GaussianPolicy> FitFeaturePolicy(const FeatureMap& features,
                                                const Eigen::MatrixXd& phi,
                                                const Eigen::MatrixXd& actions,
                                                const Eigen::VectorXd& weights,
                                                double prior_variance, double noise_variance,
                                                const ActionBounds& bounds);

// The weighted in-sample residual variance of a policy's mean, per action dim:
// sum_i w_i |actions_i - mean(states_i)|^2 / (action dims x sum_i w_i) (the weighted maximum-
// likelihood noise of a Gaussian about that mean). states: n x state dims, actions:
// n x action dims, weights: n, non-negative with a positive sum.
double WeightedResidualVariance(const Policy& policy, const Eigen::MatrixXd& states,
                                const Eigen::MatrixXd& actions, const Eigen::VectorXd& weights);

// Eq. 16-17 with kernel k = spec (spec.variance is the prior variance) and l = noise_variance.
class KernelPolicy : public Policy {
 public:
  static absl::StatusOr<KernelPolicy> Fit(KernelSpec spec, const Eigen::MatrixXd& states,
                                          const Eigen::MatrixXd& actions,
                                          const Eigen::VectorXd& weights, double noise_variance,
                                          ActionBounds bounds);

  int state_dim() const override { return static_cast<int>(spec_.periodic.size()); }
  int action_dim() const override { return bounds_.dim(); }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;
  // One Gram matrix and one triangular solve with every state as a right-hand side.
  void EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states, Eigen::MatrixXd* means,
                     Eigen::VectorXd* variances) const override;

 private:
  KernelSpec spec_;
  Eigen::MatrixXd states_;        // n x state dims
  Eigen::LLT<Eigen::MatrixXd> llt_;  // of K + l D
  Eigen::MatrixXd coefficients_;  // (K + l D)^{-1} A, n x action dims
  double noise_variance_ = 0;
  ActionBounds bounds_;
};

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_POLICY_FIT_H_
