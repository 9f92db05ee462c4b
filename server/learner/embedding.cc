#include "server/learner/embedding.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "server/learner/linalg.h"

namespace reps {

absl::StatusOr<FeatureEmbedding> FeatureEmbedding::Fit(const Eigen::MatrixXd& psi_train,
                                                       double reg) {
  if (!(reg > 0.0) || !std::isfinite(reg)) {
    return absl::InvalidArgumentError(
        absl::StrCat("embedding regulariser l_C must be positive and finite, got ", reg));
  }
  FeatureEmbedding e;
  e.psi_ = psi_train;
  Eigen::MatrixXd gram = GramOfColumns(psi_train);
  gram.diagonal().array() += reg;
  e.llt_.compute(gram);
  if (e.llt_.info() != Eigen::Success) {
    return absl::InternalError(
        absl::StrCat("embedding: Cholesky of Psi^T Psi + l_C I failed (l_C = ", reg, ")"));
  }
  return e;
}

Eigen::MatrixXd FeatureEmbedding::Weights(const Eigen::MatrixXd& targets) const {
  return llt_.solve(psi_.transpose() * targets);
}

Eigen::MatrixXd FeatureEmbedding::Predict(const Eigen::MatrixXd& psi_query,
                                          const Eigen::MatrixXd& targets) const {
  return psi_query * Weights(targets);
}

absl::StatusOr<KernelEmbedding> KernelEmbedding::Fit(const Eigen::MatrixXd& k_sa_train,
                                                     double reg) {
  if (!(reg >= 0.0) || !std::isfinite(reg)) {
    return absl::InvalidArgumentError(
        absl::StrCat("embedding regulariser l_C must be >= 0 and finite, got ", reg));
  }
  KernelEmbedding e;
  Eigen::MatrixXd k = k_sa_train;
  k.diagonal().array() += reg;
  e.llt_.compute(k);
  if (e.llt_.info() != Eigen::Success) {
    return absl::InternalError(
        absl::StrCat("embedding: Cholesky of K_sa + l_C I failed (l_C = ", reg, ")"));
  }
  return e;
}

Eigen::MatrixXd KernelEmbedding::Strengths(const Eigen::MatrixXd& k_train_query) const {
  return llt_.solve(k_train_query);
}

Eigen::MatrixXd KernelEmbedding::Predict(const Eigen::MatrixXd& k_train_query,
                                         const Eigen::MatrixXd& targets) const {
  return Strengths(k_train_query).transpose() * targets;
}

Eigen::MatrixXd BellmanDesign(const Eigen::MatrixXd& current, const Eigen::MatrixXd& predicted_next,
                              const Eigen::VectorXd& initial_mean, double gamma) {
  Eigen::MatrixXd d = gamma * predicted_next - current;
  d.rowwise() += ((1.0 - gamma) * initial_mean).transpose();
  return d;
}

}  // namespace reps
