#include "client/runtime/gaussian_policy.h"

#include <cmath>
#include <utility>

#include "Eigen/Core"
#include "absl/strings/str_cat.h"
#include "client/runtime/status_macros.h"

namespace reps {

absl::Status CheckNoiseStd(absl::string_view field, double stddev) {
  if (!(stddev > 0.0) || !std::isfinite(stddev)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " is ", stddev, "; expected a finite value > 0"));
  }
  const double v = stddev * stddev;
  if (!std::isnormal(v)) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, " is ", stddev, "; its square, a policy's noise variance, is ",
        v == 0.0 ? "0" : std::isfinite(v) ? "below the smallest normal double" : "not a finite double",
        "; expected 1e-150 to 1e150"));
  }
  return absl::OkStatus();
}

absl::StatusOr<GaussianPolicy> GaussianPolicy::Create(FeatureMap features,
                                                      Eigen::MatrixXd mean_weights,
                                                      Eigen::MatrixXd covariance_factor,
                                                      double noise_variance,
                                                      ActionBounds bounds) {
  RETURN_IF_ERROR(bounds.Validate("GaussianPolicy.bounds"));
  const Eigen::Index num = features.num_features();
  if (mean_weights.rows() != num || mean_weights.cols() != bounds.dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GaussianPolicy.mean_weights: expected ", num, " x ", bounds.dim(),
        " (features x action dims), got ", mean_weights.rows(), " x ", mean_weights.cols()));
  }
  if (covariance_factor.rows() != num || covariance_factor.cols() != num) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GaussianPolicy.covariance_factor: expected ", num, " x ", num, ", got ",
        covariance_factor.rows(), " x ", covariance_factor.cols()));
  }
  if (!mean_weights.allFinite()) {
    return absl::InvalidArgumentError("GaussianPolicy.mean_weights: contains NaN or Inf");
  }
  if (!covariance_factor.allFinite()) {
    return absl::InvalidArgumentError("GaussianPolicy.covariance_factor: contains NaN or Inf");
  }
  for (Eigen::Index j = 1; j < num; ++j) {
    for (Eigen::Index i = 0; i < j; ++i) {
      if (covariance_factor(i, j) != 0.0) {
        return absl::InvalidArgumentError(
            absl::StrCat("GaussianPolicy.covariance_factor: must be lower triangular, entry (",
                         i, ", ", j, ") is ", covariance_factor(i, j)));
      }
    }
  }
  if (!(noise_variance > 0.0) || !std::isfinite(noise_variance)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "GaussianPolicy.noise_variance must be positive and finite, got ", noise_variance));
  }
  GaussianPolicy p;
  p.features_ = std::move(features);
  p.mean_weights_ = std::move(mean_weights);
  p.covariance_factor_ = std::move(covariance_factor);
  p.noise_variance_ = noise_variance;
  p.bounds_ = std::move(bounds);
  return p;
}

absl::StatusOr<GaussianPolicy> GaussianPolicy::Exploratory(int state_dim, ActionBounds bounds,
                                                           double stddev) {
  if (state_dim < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("Exploratory policy: state_dim must be >= 1, got ", state_dim));
  }
  RETURN_IF_ERROR(CheckNoiseStd("Exploratory policy: stddev", stddev));
  ASSIGN_OR_RETURN(FeatureMap empty,
                   FeatureMap::Create({std::vector<bool>(state_dim, false),
                                       std::vector<double>(state_dim, 1.0), 0, 0}));
  const int action_dim = bounds.dim();
  return Create(std::move(empty), Eigen::MatrixXd::Zero(0, action_dim), Eigen::MatrixXd(0, 0),
                stddev * stddev, std::move(bounds));
}

void GaussianPolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                              double* variance) const {
  const int num = features_.num_features();
  if (num == 0) {
    mean->setZero(action_dim());
    *variance = noise_variance_;
    return;
  }
  Eigen::VectorXd phi(num);
  features_.Features(s.data(), phi.data());
  mean->noalias() = mean_weights_.transpose() * phi;
  const Eigen::VectorXd v =
      covariance_factor_.triangularView<Eigen::Lower>().transpose() * phi;
  *variance = v.squaredNorm() + noise_variance_;
}

Eigen::VectorXd GaussianPolicy::Mean(const Eigen::Ref<const Eigen::VectorXd>& s) const {
  Eigen::VectorXd mean;
  double variance;
  Evaluate(s, &mean, &variance);
  return mean;
}

double GaussianPolicy::Variance(const Eigen::Ref<const Eigen::VectorXd>& s) const {
  Eigen::VectorXd mean;
  double variance;
  Evaluate(s, &mean, &variance);
  return variance;
}

Eigen::MatrixXd GaussianPolicy::MeanBatch(const Eigen::Ref<const Eigen::MatrixXd>& states) const {
  if (features_.num_features() == 0) return Eigen::MatrixXd::Zero(states.rows(), action_dim());
  return features_.FeaturesBatch(states) * mean_weights_;
}

void GaussianPolicy::EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                                   Eigen::MatrixXd* means, Eigen::VectorXd* variances) const {
  if (features_.num_features() == 0) {
    *means = Eigen::MatrixXd::Zero(states.rows(), action_dim());
    *variances = Eigen::VectorXd::Constant(states.rows(), noise_variance_);
    return;
  }
  // The features once for both.
  const Eigen::MatrixXd phi = features_.FeaturesBatch(states);
  *means = phi * mean_weights_;
  *variances = VariancesOf(phi);
}

Eigen::VectorXd GaussianPolicy::VarianceBatch(
    const Eigen::Ref<const Eigen::MatrixXd>& states) const {
  if (features_.num_features() == 0) {
    return Eigen::VectorXd::Constant(states.rows(), noise_variance_);
  }
  return VariancesOf(features_.FeaturesBatch(states));
}

Eigen::VectorXd GaussianPolicy::VariancesOf(const Eigen::MatrixXd& phi) const {
  const Eigen::MatrixXd v = phi * covariance_factor_.triangularView<Eigen::Lower>();
  return (v.rowwise().squaredNorm().array() + noise_variance_).matrix();
}

}  // namespace reps
