#include "server/learner/sparse_policy.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/runtime/status_macros.h"
#include "server/learner/nystrom.h"
#include "server/learner/policy_fit.h"

namespace reps {
namespace {

constexpr char kWeights[] = "sparse GP policy: weights";

}  // namespace

const char* SparsePolicyKindName(SparsePolicyKind kind) {
  switch (kind) {
    case SparsePolicyKind::kPlv:
      return "plv";
    case SparsePolicyKind::kSpgp:
      return "spgp";
    case SparsePolicyKind::kRegression:
      return "sparse-gp";
  }
  return "?";
}

absl::StatusOr<SparseGpPolicy> SparseGpPolicy::Fit(SparsePolicyKind kind, KernelSpec spec,
                                                   Eigen::MatrixXd inducing,
                                                   const Eigen::MatrixXd& states,
                                                   const Eigen::MatrixXd& actions,
                                                   const Eigen::VectorXd& weights,
                                                   double noise_variance, ActionBounds bounds,
                                                   double ridge_factor) {
  RETURN_IF_ERROR(CheckPolicyWeights(weights, kWeights));
  return FitWithNoiseWeights(kind, std::move(spec), std::move(inducing), states, actions,
                             NormalizePolicyWeights(weights), noise_variance, std::move(bounds),
                             ridge_factor);
}

absl::StatusOr<SparseGpPolicy> SparseGpPolicy::FitWithNoiseWeights(
    SparsePolicyKind kind, KernelSpec spec, Eigen::MatrixXd inducing,
    const Eigen::MatrixXd& states, const Eigen::MatrixXd& actions,
    const Eigen::VectorXd& weights, double noise_variance, ActionBounds bounds,
    double ridge_factor) {
  RETURN_IF_ERROR(CheckVariance(spec.variance, "sparse GP policy: prior variance"));
  RETURN_IF_ERROR(CheckVariance(noise_variance, "sparse GP policy: noise variance"));
  RETURN_IF_ERROR(CheckVariance(ridge_factor, "sparse GP policy: ridge factor"));
  if (absl::Status s = bounds.Validate("policy bounds"); !s.ok()) return s;
  const Eigen::Index dims = static_cast<Eigen::Index>(spec.periodic.size());
  if (spec.bandwidths.size() != spec.periodic.size() || inducing.rows() < 1 ||
      inducing.cols() != dims || states.cols() != dims || states.rows() != actions.rows() ||
      weights.size() != states.rows() || actions.cols() != bounds.dim() || states.rows() < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "sparse GP policy: inducing inputs ", inducing.rows(), " x ", inducing.cols(),
        ", states ", states.rows(), " x ", states.cols(), ", actions ", actions.rows(), " x ",
        actions.cols(), ", weights ", weights.size(), "; expected m >= 1 and n >= 1 rows of the "
        "kernel's ", dims, " dims, n weights and ", bounds.dim(), " action dims"));
  }
  for (std::size_t d = 0; d < spec.bandwidths.size(); ++d) {
    if (!(std::isfinite(spec.bandwidths[d]) && spec.bandwidths[d] > 0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "sparse GP policy: bandwidth of dim ", d, " is ", spec.bandwidths[d], "; need > 0"));
    }
  }
  if (!inducing.allFinite() || !states.allFinite() || !actions.allFinite()) {
    return absl::InvalidArgumentError(
        "sparse GP policy: inducing inputs, states and actions must be finite");
  }
  RETURN_IF_ERROR(CheckPolicyWeights(weights, kWeights));
  const Eigen::VectorXd w = weights.cwiseMax(kMinPolicyWeight);
  const double l = noise_variance;
  const Eigen::Index m = inducing.rows();

  SparseGpPolicy p;
  p.kind_ = kind;
  Eigen::MatrixXd kmm = GaussianGram(spec, inducing, inducing);
  Eigen::MatrixXd kmn = GaussianGram(spec, inducing, states);  // m x n
  if (kind == SparsePolicyKind::kRegression) {
    // K~ = K_mm + l I, with at least the jitter of the other kinds on its diagonal.
    kmm.diagonal().array() += std::max(l, NystromMap::kRelativeJitter * spec.variance);
    p.outer_.compute(kmm);
    if (p.outer_.info() != Eigen::Success) {
      return absl::InternalError(
          absl::StrCat("sparse GP policy: Cholesky of K_mm + l I failed (m = ", m, ")"));
    }
    // Design K_nm K~^{-1} (n x m), as its transpose K~^{-1} K_mn.
    const Eigen::MatrixXd design_t = p.outer_.solve(kmn);
    Eigen::MatrixXd normal = design_t * w.asDiagonal() * design_t.transpose();
    normal.diagonal().array() += ridge_factor * l / spec.variance;  // l_2
    Eigen::LLT<Eigen::MatrixXd> llt(normal);
    if (llt.info() != Eigen::Success) {
      return absl::InternalError(absl::StrCat(
          "sparse GP policy: Cholesky of the pseudo-outputs' normal equations failed (m = ", m,
          ")"));
    }
    const Eigen::MatrixXd pseudo = llt.solve(design_t * (w.asDiagonal() * actions));  // y~
    p.coefficients_ = p.outer_.solve(pseudo);
  } else {
    kmm.diagonal().array() += NystromMap::kRelativeJitter * spec.variance;
    p.outer_.compute(kmm);
    if (p.outer_.info() != Eigen::Success) {
      return absl::InternalError(
          absl::StrCat("sparse GP policy: Cholesky of K_mm + jitter failed (m = ", m, ")"));
    }
    Eigen::MatrixXd v = std::move(kmn);
    p.outer_.matrixL().solveInPlace(v);  // V = L^{-1} K_mn
    // G = l D (+ Lambda for SPGP), D_ii = 1 / w_i.
    Eigen::VectorXd g = l * w.cwiseInverse();
    if (kind == SparsePolicyKind::kSpgp) {
      g.array() += (spec.variance - v.colwise().squaredNorm().transpose().array()).max(0.0);
    }
    const Eigen::VectorXd g_inv = g.cwiseInverse();
    Eigen::MatrixXd b = v * g_inv.asDiagonal() * v.transpose();
    b.diagonal().array() += 1.0;
    p.inner_.emplace(b);
    if (p.inner_->info() != Eigen::Success) {
      return absl::InternalError(
          absl::StrCat("sparse GP policy: Cholesky of I + V G^{-1} V^T failed (m = ", m, ")"));
    }
    // Q^{-1} K_mn G^{-1} Y = L^{-T} B^{-1} V G^{-1} Y.
    Eigen::MatrixXd c = p.inner_->solve(v * (g_inv.asDiagonal() * actions));
    p.outer_.matrixU().solveInPlace(c);
    p.coefficients_ = std::move(c);
  }
  p.spec_ = std::move(spec);
  p.inducing_ = std::move(inducing);
  p.noise_variance_ = l;
  p.bounds_ = std::move(bounds);
  return p;
}

void SparseGpPolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                              double* variance) const {
  Eigen::MatrixXd means;
  Eigen::VectorXd variances;
  EvaluateBatch(s.transpose(), &means, &variances);
  *mean = means.row(0).transpose();
  *variance = variances(0);
}

void SparseGpPolicy::EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                                   Eigen::MatrixXd* means, Eigen::VectorXd* variances) const {
  Eigen::MatrixXd k = GaussianGram(spec_, inducing_, states);  // m x q
  *means = k.transpose() * coefficients_;
  outer_.matrixL().solveInPlace(k);  // L^{-1} k_m(x)
  Eigen::ArrayXd v =
      spec_.variance + noise_variance_ - k.colwise().squaredNorm().transpose().array();
  if (inner_) {
    inner_->matrixL().solveInPlace(k);  // L_B^{-1} L^{-1} k_m(x)
    v += k.colwise().squaredNorm().transpose().array();
  }
  // The exact value is at least l (both subtracted forms are at most k(x, x)); rounding is not.
  *variances = v.max(noise_variance_).matrix();
}

}  // namespace reps
