// The random-Fourier-feature Gaussian policy of Eq. 15: a(s) ~ N(W^T phi(s), phi(s)^T S_n phi(s)
// + 1/beta), with phi the policy's FeatureMap, W the L x action_dim mean weights, and S_n the
// posterior covariance held as its lower Cholesky factor F (S_n = F F^T), so the variance is
// |F^T phi(s)|^2 + 1/beta. This is what the learner ships and the workers run; the learner uses
// the batch methods on the very same object, so fitting and execution cannot disagree.
// Immutable after Create(); thread-safe to share.
#ifndef REPS_CLIENT_RUNTIME_GAUSSIAN_POLICY_H_
#define REPS_CLIENT_RUNTIME_GAUSSIAN_POLICY_H_

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/policy.h"

namespace reps {

// A standard deviation whose square can be a GaussianPolicy's noise variance: positive, finite
// and normal, so roughly 1e-150 to 1e150 (1e-300 squares to 0, 1e300 to infinity). The one check
// behind every place that turns a configured std into a policy's variance (reps-experiment's
// flags, the service's experiment configs, Exploratory below); `field` names it in the message,
// for example "exploration_std is 1e+300; its square, a policy's noise variance, is not a finite
// double; expected 1e-150 to 1e150".
absl::Status CheckNoiseStd(absl::string_view field, double stddev);

class GaussianPolicy : public Policy {
 public:
  // Validates shapes (weights L x action dims, factor L x L lower triangular), finiteness and
  // noise_variance > 0; names the offending field.
  static absl::StatusOr<GaussianPolicy> Create(FeatureMap features, Eigen::MatrixXd mean_weights,
                                               Eigen::MatrixXd covariance_factor,
                                               double noise_variance, ActionBounds bounds);
  // The exploratory initial policy: zero mean, standard deviation `stddev` everywhere.
  static absl::StatusOr<GaussianPolicy> Exploratory(int state_dim, ActionBounds bounds,
                                                    double stddev);

  int state_dim() const override { return features_.input_dim(); }
  int action_dim() const override { return bounds_.dim(); }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;

  // MeanBatch and VarianceBatch, the features computed once.
  void EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states, Eigen::MatrixXd* means,
                     Eigen::VectorXd* variances) const override;

  Eigen::VectorXd Mean(const Eigen::Ref<const Eigen::VectorXd>& s) const;
  double Variance(const Eigen::Ref<const Eigen::VectorXd>& s) const;
  // Rows are states: n x state_dim -> n x action_dim means, n variances.
  Eigen::MatrixXd MeanBatch(const Eigen::Ref<const Eigen::MatrixXd>& states) const;
  Eigen::VectorXd VarianceBatch(const Eigen::Ref<const Eigen::MatrixXd>& states) const;

  const FeatureMap& features() const { return features_; }
  const Eigen::MatrixXd& mean_weights() const { return mean_weights_; }
  const Eigen::MatrixXd& covariance_factor() const { return covariance_factor_; }
  double noise_variance() const { return noise_variance_; }
  bool is_exploratory() const { return features_.num_features() == 0; }

 private:
  GaussianPolicy() = default;
  // noise + |F^T phi|^2 per row of phi (n x L features of the states; L > 0).
  Eigen::VectorXd VariancesOf(const Eigen::MatrixXd& phi) const;

  FeatureMap features_;
  Eigen::MatrixXd mean_weights_;       // L x action_dim
  Eigen::MatrixXd covariance_factor_;  // L x L, lower triangular
  double noise_variance_ = 1.0;        // 1 / beta
  ActionBounds bounds_;
};

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_GAUSSIAN_POLICY_H_
