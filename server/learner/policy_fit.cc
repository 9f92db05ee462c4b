#include "server/learner/policy_fit.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/learner/linalg.h"

namespace reps {

absl::Status CheckVariance(double v, const char* field) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    return absl::InvalidArgumentError(absl::StrCat(field, " must be positive and finite, got ", v));
  }
  return absl::OkStatus();
}

absl::Status CheckPolicyWeights(const Eigen::VectorXd& weights, const char* what) {
  if (weights.size() == 0 || !weights.allFinite() || (weights.array() < 0.0).any() ||
      !(weights.maxCoeff() > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " need finite values >= 0 with a positive sum"));
  }
  return absl::OkStatus();
}

Eigen::VectorXd NormalizePolicyWeights(const Eigen::VectorXd& weights) {
  const double mean = weights.mean();
  Eigen::VectorXd w = weights / mean;
  return w.cwiseMax(kMinPolicyWeight);
}

double WeightedResidualVariance(const Policy& policy, const Eigen::MatrixXd& states,
                                const Eigen::MatrixXd& actions, const Eigen::VectorXd& weights) {
  double total = 0.0;
  Eigen::VectorXd mean;
  double variance = 0.0;
  for (Eigen::Index i = 0; i < states.rows(); ++i) {
    policy.Evaluate(states.row(i).transpose(), &mean, &variance);
    total += weights(i) * (actions.row(i).transpose() - mean).squaredNorm();
  }
  return total / (static_cast<double>(actions.cols()) * weights.sum());
}

absl::StatusOr<GaussianPolicy> FitFeaturePolicyFromStats(const FeatureMap& features,
                                                         const Eigen::MatrixXd& weighted_gram,
                                                         const Eigen::MatrixXd& weighted_cross,
                                                         double prior_variance,
                                                         double noise_variance,
                                                         const ActionBounds& bounds) {
  if (absl::Status s = CheckVariance(prior_variance, "policy prior variance"); !s.ok()) return s;
  if (absl::Status s = CheckVariance(noise_variance, "policy noise variance"); !s.ok()) return s;
  const Eigen::Index num = features.num_features();
  if (weighted_gram.rows() != num || weighted_gram.cols() != num ||
      weighted_cross.rows() != num) {
    return absl::InvalidArgumentError(absl::StrCat(
        "policy fit: statistics are ", weighted_gram.rows(), " x ", weighted_gram.cols(), " and ",
        weighted_cross.rows(), " x ", weighted_cross.cols(), "; expected ", num, " features"));
  }
  const double beta = 1.0 / noise_variance;
  // Precision P = beta Phi^T W Phi + alpha I.
  Eigen::MatrixXd precision = weighted_gram * beta;
  precision.diagonal().array() += 1.0 / prior_variance;
  // S_n = P^{-1} = F F^T with F lower triangular: with J the reversal permutation,
  // J P J = R R^T (Cholesky), so P = U U^T for the upper triangular U = J R J and
  // S_n = U^{-T} U^{-1}; F = U^{-T} = J R^{-T} J is lower triangular. The triangular solve
  // against the identity is the one place the factor of the inverse is formed: workers need
  // it to evaluate the variance with one triangular product.
  Eigen::LLT<Eigen::MatrixXd> llt(precision.reverse());
  if (llt.info() != Eigen::Success) {
    return absl::InternalError("policy fit: Cholesky of the posterior precision failed");
  }
  const Eigen::MatrixXd r_inv_t = llt.matrixU().solve(Eigen::MatrixXd::Identity(num, num));
  Eigen::MatrixXd factor = r_inv_t.reverse();
  factor.triangularView<Eigen::StrictlyUpper>().setZero();
  // Mean weights beta S_n Phi^T W A = beta F F^T Phi^T W A.
  const Eigen::MatrixXd tmp = factor.triangularView<Eigen::Lower>().transpose() * weighted_cross;
  Eigen::MatrixXd mean_weights = factor.triangularView<Eigen::Lower>() * tmp;
  mean_weights *= beta;
  return GaussianPolicy::Create(features, std::move(mean_weights), std::move(factor),
                                noise_variance, bounds);
}

absl::StatusOr<GaussianPolicy> FitFeaturePolicy(const FeatureMap& features,
                                                const Eigen::MatrixXd& phi,
                                                const Eigen::MatrixXd& actions,
                                                const Eigen::VectorXd& weights,
                                                double prior_variance, double noise_variance,
                                                const ActionBounds& bounds) {
  const Eigen::Index num = features.num_features();
  if (phi.cols() != num || phi.rows() != actions.rows() || weights.size() != phi.rows()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "policy fit: phi is ", phi.rows(), " x ", phi.cols(), ", actions ", actions.rows(),
        " rows, weights ", weights.size(), "; expected n x ", num, ", n, n"));
  }
  const Eigen::VectorXd w = NormalizePolicyWeights(weights);
  return FitFeaturePolicyFromStats(features, WeightedGramOfColumns(phi, w),
                                   phi.transpose() * (w.asDiagonal() * actions), prior_variance,
                                   noise_variance, bounds);
}

absl::StatusOr<KernelPolicy> KernelPolicy::Fit(KernelSpec spec, const Eigen::MatrixXd& states,
                                               const Eigen::MatrixXd& actions,
                                               const Eigen::VectorXd& weights,
                                               double noise_variance, ActionBounds bounds) {
  if (absl::Status s = CheckVariance(spec.variance, "policy prior variance"); !s.ok()) return s;
  if (absl::Status s = CheckVariance(noise_variance, "policy noise variance"); !s.ok()) return s;
  if (absl::Status s = bounds.Validate("policy bounds"); !s.ok()) return s;
  if (states.rows() != actions.rows() || weights.size() != states.rows() ||
      states.cols() != static_cast<Eigen::Index>(spec.periodic.size()) ||
      actions.cols() != bounds.dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "kernel policy fit: states ", states.rows(), " x ", states.cols(), ", actions ",
        actions.rows(), " x ", actions.cols(), ", weights ", weights.size(),
        " do not match the kernel's ", spec.periodic.size(), " dims and ", bounds.dim(),
        " action dims"));
  }
  KernelPolicy p;
  const Eigen::VectorXd w = NormalizePolicyWeights(weights);
  Eigen::MatrixXd k = GaussianGram(spec, states, states);
  k.diagonal() += noise_variance * w.cwiseInverse();  // + l D, D_ii = 1 / w_i
  p.llt_.compute(k);
  if (p.llt_.info() != Eigen::Success) {
    return absl::InternalError("kernel policy fit: Cholesky of K + l D failed");
  }
  p.coefficients_ = p.llt_.solve(actions);
  p.spec_ = std::move(spec);
  p.states_ = states;
  p.noise_variance_ = noise_variance;
  p.bounds_ = std::move(bounds);
  return p;
}

void KernelPolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                            double* variance) const {
  const Eigen::MatrixXd ks = GaussianGram(spec_, states_, s.transpose());  // n x 1
  mean->noalias() = coefficients_.transpose() * ks.col(0);
  const Eigen::VectorXd v = llt_.matrixL().solve(ks.col(0));
  *variance = std::max(spec_.variance + noise_variance_ - v.squaredNorm(), noise_variance_ * 1e-6);
}

void KernelPolicy::EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                                 Eigen::MatrixXd* means, Eigen::VectorXd* variances) const {
  Eigen::MatrixXd ks = GaussianGram(spec_, states_, states);  // n x q
  *means = ks.transpose() * coefficients_;                    // q x action dims
  llt_.matrixL().solveInPlace(ks);
  *variances = ((spec_.variance + noise_variance_) -
                ks.colwise().squaredNorm().transpose().array())
                   .max(noise_variance_ * 1e-6)
                   .matrix();
}

}  // namespace reps
