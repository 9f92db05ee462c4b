#include "server/learner/embedding.h"

#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

TEST(EmbeddingTest, FeatureRidgeEqualsDualFormDenseSolve) {
  // Psi (Psi^T Psi + l I)^{-1} Psi^T Y = Psi Psi^T (Psi Psi^T + l I)^{-1} Y (push-through
  // identity), the second computed with a dense LU solve as the slow reference.
  Rng rng(1);
  const Eigen::MatrixXd psi = testing::RandomMatrix(40, 15, rng);
  const Eigen::MatrixXd y = testing::RandomMatrix(40, 6, rng);
  auto emb = FeatureEmbedding::Fit(psi, 0.3);
  ASSERT_TRUE(emb.ok());
  const Eigen::MatrixXd k = psi * psi.transpose();
  const Eigen::MatrixXd ref =
      k * (k + 0.3 * Eigen::MatrixXd::Identity(40, 40)).fullPivLu().solve(y);
  EXPECT_LT((emb->Predict(psi, y) - ref).cwiseAbs().maxCoeff(), 1e-10);
}

TEST(EmbeddingTest, KernelStrengthsSolveTheRegularisedSystem) {
  Rng rng(2);
  const Eigen::MatrixXd a = testing::RandomMatrix(20, 20, rng);
  const Eigen::MatrixXd k = a * a.transpose() / 20.0;
  const Eigen::MatrixXd q = testing::RandomMatrix(20, 3, rng);
  auto emb = KernelEmbedding::Fit(k, 0.1);
  ASSERT_TRUE(emb.ok());
  const Eigen::MatrixXd beta = emb->Strengths(q);
  EXPECT_LT(((k + 0.1 * Eigen::MatrixXd::Identity(20, 20)) * beta - q).cwiseAbs().maxCoeff(),
            1e-10);
}

TEST(EmbeddingTest, FeatureAndKernelFormsAgreeForTheLinearKernelOnFeatures) {
  Rng rng(3);
  const Eigen::MatrixXd psi = testing::RandomMatrix(30, 10, rng);
  const Eigen::MatrixXd psi_q = testing::RandomMatrix(5, 10, rng);
  const Eigen::MatrixXd y = testing::RandomMatrix(30, 4, rng);
  auto fe = FeatureEmbedding::Fit(psi, 0.05);
  auto ke = KernelEmbedding::Fit(psi * psi.transpose(), 0.05);
  ASSERT_TRUE(fe.ok() && ke.ok());
  EXPECT_LT((fe->Predict(psi_q, y) - ke->Predict(psi * psi_q.transpose(), y))
                .cwiseAbs().maxCoeff(), 1e-9);
}

TEST(EmbeddingTest, SmallRegulariserReproducesLinearTargets) {
  // Targets exactly linear in psi are predicted (nearly) exactly.
  Rng rng(4);
  const Eigen::MatrixXd psi = testing::RandomMatrix(50, 8, rng);
  const Eigen::MatrixXd w = testing::RandomMatrix(8, 3, rng);
  auto emb = FeatureEmbedding::Fit(psi, 1e-8);
  ASSERT_TRUE(emb.ok());
  EXPECT_LT((emb->Predict(psi, psi * w) - psi * w).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT((emb->Weights(psi * w) - w).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(EmbeddingTest, BellmanDesignByHand) {
  Eigen::MatrixXd cur(2, 2), next(2, 2);
  cur << 1, 2, 3, 4;
  next << 0.5, 0.5, 1, 0;
  const Eigen::Vector2d mu(10, 20);
  const Eigen::MatrixXd d = BellmanDesign(cur, next, mu, 0.9);
  // 0.9 * next + 0.1 * mu - cur
  EXPECT_NEAR(d(0, 0), 0.45 + 1.0 - 1.0, 1e-12);
  EXPECT_NEAR(d(0, 1), 0.45 + 2.0 - 2.0, 1e-12);
  EXPECT_NEAR(d(1, 0), 0.9 + 1.0 - 3.0, 1e-12);
  EXPECT_NEAR(d(1, 1), 0.0 + 2.0 - 4.0, 1e-12);
}

TEST(EmbeddingTest, RejectsBadRegularisers) {
  EXPECT_THAT(std::string(FeatureEmbedding::Fit(Eigen::MatrixXd::Ones(3, 2), 0.0)
                              .status().message()),
              ::testing::HasSubstr("l_C must be positive"));
  EXPECT_FALSE(KernelEmbedding::Fit(Eigen::MatrixXd::Identity(3, 3), -1.0).ok());
  EXPECT_TRUE(KernelEmbedding::Fit(Eigen::MatrixXd::Identity(3, 3), 0.0).ok());
}

}  // namespace
}  // namespace reps
