#include "server/learner/linalg.h"

#include <vector>

#include "Eigen/Eigenvalues"
#include "Eigen/QR"
#include "gtest/gtest.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

TEST(LinalgTest, GramOfColumnsEqualsDenseProduct) {
  Rng rng(1);
  const Eigen::MatrixXd x = testing::RandomMatrix(30, 7, rng);
  EXPECT_LT((GramOfColumns(x) - x.transpose() * x).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::VectorXd w = testing::RandomMatrix(30, 1, rng).cwiseAbs();
  EXPECT_LT((WeightedGramOfColumns(x, w) - x.transpose() * w.asDiagonal() * x).cwiseAbs().maxCoeff(),
            1e-12);
}

TEST(LinalgTest, WeightedGramWithScratchMatchesWithoutAndReusesTheBuffer) {
  Rng rng(11);
  const Eigen::MatrixXd x = testing::RandomMatrix(50, 9, rng);
  Eigen::MatrixXd scratch;
  for (int call = 0; call < 3; ++call) {
    const Eigen::VectorXd w = testing::RandomMatrix(50, 1, rng).cwiseAbs();
    const Eigen::MatrixXd g = WeightedGramOfColumns(x, w, &scratch);
    EXPECT_EQ(g, WeightedGramOfColumns(x, w)) << "call " << call;  // bit-identical
    EXPECT_LT((g - x.transpose() * w.asDiagonal() * x).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_EQ(scratch.rows(), 50);
    ASSERT_EQ(scratch.cols(), 9);
    const double* buffer = scratch.data();
    (void)WeightedGramOfColumns(x, w, &scratch);
    EXPECT_EQ(scratch.data(), buffer) << "same shape: the buffer is reused, not reallocated";
  }
  // A different shape resizes the scratch.
  const Eigen::MatrixXd y = testing::RandomMatrix(20, 4, rng);
  const Eigen::VectorXd v = Eigen::VectorXd::Ones(20);
  EXPECT_LT((WeightedGramOfColumns(y, v, &scratch) - y.transpose() * y).cwiseAbs().maxCoeff(),
            1e-12);
  EXPECT_EQ(scratch.rows(), 20);
}

TEST(LinalgTest, PivotedCholeskyRecoversLowRankMatrixAndItsRank) {
  Rng rng(2);
  const Eigen::MatrixXd a = testing::RandomMatrix(40, 6, rng);
  const Eigen::MatrixXd g = a * a.transpose();  // rank 6
  std::vector<int> pivots;
  const Eigen::MatrixXd f = PivotedCholesky(g, 1e-12, 0, &pivots);
  EXPECT_EQ(f.cols(), 6);
  EXPECT_EQ(pivots.size(), 6u);
  EXPECT_LT((f * f.transpose() - g).cwiseAbs().maxCoeff(), 1e-9 * g.cwiseAbs().maxCoeff());
  // max_rank caps the factor.
  EXPECT_EQ(PivotedCholesky(g, 0.0, 3).cols(), 3);
}

TEST(LinalgTest, RangeEigenMatchesFullEigenSolver) {
  Rng rng(3);
  const Eigen::MatrixXd a = testing::RandomMatrix(25, 9, rng);
  const Eigen::MatrixXd g = a * a.transpose();  // 25 x 25, rank 9
  const RangeEigen re = RangeEigenDecomposition(g, 1e-10);
  ASSERT_EQ(re.eigenvalues.size(), 9);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> full(g);
  for (int j = 0; j < 9; ++j) {
    EXPECT_NEAR(re.eigenvalues(j), full.eigenvalues()(24 - j), 1e-8 * full.eigenvalues()(24));
  }
  EXPECT_LT((re.vectors.transpose() * re.vectors - Eigen::MatrixXd::Identity(9, 9))
                .cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((re.vectors * re.eigenvalues.asDiagonal() * re.vectors.transpose() - g)
                .cwiseAbs().maxCoeff(), 1e-8 * g.cwiseAbs().maxCoeff());
}

TEST(LinalgTest, RangeEigenDropsSmallEigenvaluesByRatio) {
  // Eigenvalues 100, 10, 1, 0.01 on orthonormal vectors: ratio 0.05 keeps the first two.
  Rng rng(4);
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(testing::RandomMatrix(12, 4, rng));
  const Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(12, 4);
  const Eigen::Vector4d lambda(100, 10, 1, 0.01);
  const Eigen::MatrixXd g = q * lambda.asDiagonal() * q.transpose();
  const RangeEigen re = RangeEigenDecomposition(g, 0.05);
  ASSERT_EQ(re.eigenvalues.size(), 2);
  EXPECT_NEAR(re.eigenvalues(0), 100, 1e-8);
  EXPECT_NEAR(re.eigenvalues(1), 10, 1e-8);
  // max_keep keeps the leading ones of those the ratio keeps, never more than the ratio does.
  const RangeEigen one = RangeEigenDecomposition(g, 1e-6, 1);
  ASSERT_EQ(one.eigenvalues.size(), 1);
  EXPECT_NEAR(one.eigenvalues(0), 100, 1e-8);
  EXPECT_LT((one.vectors.col(0) * one.vectors.col(0).dot(q.col(0)) - q.col(0)).norm(), 1e-8);
  EXPECT_EQ(RangeEigenDecomposition(g, 1e-6, 3).eigenvalues.size(), 3);
  EXPECT_EQ(RangeEigenDecomposition(g, 0.05, 3).eigenvalues.size(), 2);
  EXPECT_EQ(RangeEigenDecomposition(g, 1e-6, 0).eigenvalues.size(), 4);
}

}  // namespace
}  // namespace reps
