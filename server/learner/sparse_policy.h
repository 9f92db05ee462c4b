// The sparse GP policies of Sec. 2.7 (compared in Sec. 3.3 / 3.7, Fig. 5): the weighted GP of
// Eq. 16-17 on m inducing inputs Z (rows of the window's states chosen at random, as Sec. 3.3
// does) instead of all n states, with k_m(x) = k(Z, x), K_mm = k(Z, Z), K_mn = k(Z, X), the
// per-sample noise l D (D_ii = 1 / w_i, weights normalised to mean 1) and Y the actions.
//
// kPlv, the projected latent variables of Seeger et al. (2003) with the reward weighting: the
// effective kernel k_m(x)^T K_mm^{-1} k_m(x'), so with Q = K_mm + K_mn G^{-1} K_nm, G = l D,
//   mu(x)      = k_m(x)^T Q^{-1} K_mn G^{-1} Y,
//   sigma^2(x) = k(x, x) - k_m(x)^T (K_mm^{-1} - Q^{-1}) k_m(x) + l.
// kSpgp, Snelson and Ghahramani's (2006) pseudo-input GP: the same with G = l D + Lambda,
// Lambda_nn = k(x_n, x_n) - k_m(x_n)^T K_mm^{-1} k_m(x_n). (The paper prints the variance with
// "K_mm^{-1} + Q^{-1}" and Lambda with "K_nm^{-1}"; the signs and indices here are the SPGP's
// own, which reduce to Eq. 17 when Z holds every state.)
// kRegression, the regression-based sparse GP: a GP on Z with pseudo-outputs y~ fitted by
// weighted linear regression with the design K_nm K~^{-1}, K~ = K_mm + l I:
//   y~ = (K~^{-1} K_mn W K_nm K~^{-1} + l_2 I)^{-1} K~^{-1} K_mn W Y,  W = diag(w),
//   mu(x) = k_m(x)^T K~^{-1} y~,  sigma^2(x) = k(x, x) - k_m(x)^T K~^{-1} k_m(x) + l
// (the paper's "D" in y~ is the regression's weighting W, the desirabilities; its l_2, "an
// additional regularization parameter", is ridge_factor x l / variance: 1 is the ridge of a
// prior of the kernel's variance on the pseudo-outputs, as Eq. 15's alpha / beta, and the learner
// searches the factor with the policy's other hyper-parameters (HyperParameters::
// policy_ridge_factor); as a multiple of l / variance it keeps the mean depending on the prior
// and noise only through their ratio, as the other policies' does).
// This variance depends on neither the data nor the weights, as the paper writes it: the
// policy CV sets it through l and the kernel alone. K~'s diagonal term is at least
// NystromMap::kRelativeJitter x variance.
//
// K_mm gets NystromMap::kRelativeJitter x variance on its diagonal ("we regularize K_mm where
// necessary"). Every product goes through Cholesky factors (Q = L B L^T with K_mm = L L^T), no
// inverse is formed. Offline: workers run random-feature policies only. Immutable; thread-safe.
#ifndef REPS_SERVER_LEARNER_SPARSE_POLICY_H_
#define REPS_SERVER_LEARNER_SPARSE_POLICY_H_

#include <optional>
#include <string_view>

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "server/learner/kernels.h"

namespace reps {

enum class SparsePolicyKind { kPlv, kSpgp, kRegression };
// "plv", "spgp", "sparse-gp" (the learner methods' names).
const char* SparsePolicyKindName(SparsePolicyKind kind);

class SparseGpPolicy : public Policy {
 public:
  // spec: the policy kernel (spec.variance the prior variance); inducing: m x state dims
  // (m >= 1); states n x state dims, actions n x action dims, weights n (>= 0, positive sum,
  // any scale: normalised to mean 1, then floored at kMinPolicyWeight); noise_variance l > 0;
  // ridge_factor > 0 (kRegression's l_2 = ridge_factor x l / variance; the other kinds ignore
  // it). InvalidArgument names the mismatched or bad input, Internal a failed factorisation.
  static absl::StatusOr<SparseGpPolicy> Fit(SparsePolicyKind kind, KernelSpec spec,
                                            Eigen::MatrixXd inducing,
                                            const Eigen::MatrixXd& states,
                                            const Eigen::MatrixXd& actions,
                                            const Eigen::VectorXd& weights, double noise_variance,
                                            ActionBounds bounds, double ridge_factor = 1.0);
  // The same with the weights as given (floored at kMinPolicyWeight, not normalised): sample
  // i's noise is l / w_i. The policy CV's fits on part of a window use it with the window's
  // normalisation, as the other paths' leave-out downdates keep it.
  static absl::StatusOr<SparseGpPolicy> FitWithNoiseWeights(
      SparsePolicyKind kind, KernelSpec spec, Eigen::MatrixXd inducing,
      const Eigen::MatrixXd& states, const Eigen::MatrixXd& actions,
      const Eigen::VectorXd& weights, double noise_variance, ActionBounds bounds,
      double ridge_factor = 1.0);

  SparsePolicyKind kind() const { return kind_; }
  int num_inducing() const { return static_cast<int>(inducing_.rows()); }
  int state_dim() const override { return static_cast<int>(spec_.periodic.size()); }
  int action_dim() const override { return bounds_.dim(); }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;
  // One m x q Gram matrix and triangular solves with every state as a right-hand side.
  void EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states, Eigen::MatrixXd* means,
                     Eigen::VectorXd* variances) const override;

 private:
  SparseGpPolicy() = default;
  SparsePolicyKind kind_ = SparsePolicyKind::kPlv;
  KernelSpec spec_;
  Eigen::MatrixXd inducing_;          // Z, m x state dims
  Eigen::LLT<Eigen::MatrixXd> outer_;  // K_mm + jitter (kPlv, kSpgp) or K~ (kRegression)
  // kPlv, kSpgp: B = I + V G^{-1} V^T with V = L^{-1} K_mn, so that Q = L B L^T.
  std::optional<Eigen::LLT<Eigen::MatrixXd>> inner_;
  Eigen::MatrixXd coefficients_;  // m x action dims: mu(x) = k_m(x)^T coefficients_
  double noise_variance_ = 0;
  ActionBounds bounds_;
};

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_SPARSE_POLICY_H_
