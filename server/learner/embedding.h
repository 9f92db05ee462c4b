// The conditional embedding of the transition model (Eq. 9-10) in both forms, and the
// Bellman-error design matrix of Eq. 12 with resets (Eq. 14). Both forms are ridge regressions
// onto the values of the V basis at the next states:
//   features: E[y(s') | s, a] ~ psi(s, a)^T (Psi^T Psi + l_C I)^{-1} Psi^T Y'      (primal)
//   kernels:  E[y(s') | s, a] ~ k_sa(s, a)^T (K_sa + l_C I)^{-1} Y' = beta(s, a)^T Y'  (Eq. 9)
// Cholesky-factorised once, never inverted. Immutable after Fit(); thread-safe to share.
#ifndef REPS_SERVER_LEARNER_EMBEDDING_H_
#define REPS_SERVER_LEARNER_EMBEDDING_H_

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace reps {

class FeatureEmbedding {
 public:
  // psi_train: n x L state-action features of the training transitions; reg = l_C > 0.
  static absl::StatusOr<FeatureEmbedding> Fit(const Eigen::MatrixXd& psi_train, double reg);
  // Predicted targets at query state-actions: psi_query (q x L), targets (n x k) aligned with
  // the training rows -> q x k.
  Eigen::MatrixXd Predict(const Eigen::MatrixXd& psi_query, const Eigen::MatrixXd& targets) const;
  // Regression weights (Psi^T Psi + l_C I)^{-1} Psi^T targets (L x k).
  Eigen::MatrixXd Weights(const Eigen::MatrixXd& targets) const;

 private:
  Eigen::MatrixXd psi_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

class KernelEmbedding {
 public:
  // k_sa_train: n x n state-action Gram of the training transitions; reg = l_C >= 0 (0 only
  // when the Gram is itself positive definite, as for the indicator kernel of Eq. 13).
  static absl::StatusOr<KernelEmbedding> Fit(const Eigen::MatrixXd& k_sa_train, double reg);
  // Embedding strengths beta(q) = (K_sa + l_C I)^{-1} k_sa(q) for k_train_query (n x q).
  Eigen::MatrixXd Strengths(const Eigen::MatrixXd& k_train_query) const;
  // beta(q)^T targets: targets (n x k) -> q x k.
  Eigen::MatrixXd Predict(const Eigen::MatrixXd& k_train_query,
                          const Eigen::MatrixXd& targets) const;

 private:
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

// D = gamma * predicted_next + (1 - gamma) * 1 mu_1^T - current, the design of
// delta = r + D alpha (Eq. 12 with the reset of Eq. 14): current (n x m) holds the V basis at
// s_i, predicted_next (n x m) its predicted conditional expectation at (s_i, a_i), mu_1 (m)
// its mean over the observed initial states.
Eigen::MatrixXd BellmanDesign(const Eigen::MatrixXd& current, const Eigen::MatrixXd& predicted_next,
                              const Eigen::VectorXd& initial_mean, double gamma);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_EMBEDDING_H_
