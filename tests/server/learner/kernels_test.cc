#include "server/learner/kernels.h"

#include <cmath>
#include <vector>

#include "client/runtime/feature_map.h"
#include "gtest/gtest.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

Eigen::MatrixXd RandomStates(int n, Rng& rng) {
  Eigen::MatrixXd x(n, 3);
  for (int i = 0; i < n; ++i) {
    x.row(i) << rng.Uniform(-M_PI, M_PI), rng.Uniform(-4, 4), rng.Uniform(-2, 2);
  }
  return x;
}

TEST(KernelsTest, GramMatchesPairwiseDefinition) {
  Rng rng(1);
  const KernelSpec spec{{true, false, false}, {0.8, 2.0, 0.5}, 1.7};
  const Eigen::MatrixXd x = RandomStates(12, rng), y = RandomStates(9, rng);
  const Eigen::MatrixXd k = GaussianGram(spec, x, y);
  for (int i = 0; i < 12; ++i) {
    for (int j = 0; j < 9; ++j) {
      EXPECT_NEAR(k(i, j), GaussianKernel(spec, x.row(i).transpose(), y.row(j).transpose()),
                  1e-12);
    }
  }
}

TEST(KernelsTest, PeriodicKernelIsThePaperFormula) {
  // Sec. 2.7: k_p(x, y) = exp(-2 sin^2((x - y) / 2) / sigma^2).
  const KernelSpec spec{{true}, {0.6}, 1.0};
  for (double dx : {0.0, 0.3, 1.0, 2.5, M_PI, 4.0}) {
    const double s = std::sin(0.5 * dx);
    EXPECT_NEAR(GaussianKernel(spec, Eigen::VectorXd::Constant(1, 0.2),
                               Eigen::VectorXd::Constant(1, 0.2 + dx)),
                std::exp(-2 * s * s / (0.6 * 0.6)), 1e-14);
  }
  // Periodic: shifting by 2 pi changes nothing.
  EXPECT_NEAR(GaussianKernel(spec, Eigen::VectorXd::Constant(1, 0.1),
                             Eigen::VectorXd::Constant(1, 1.1 + 2 * M_PI)),
              GaussianKernel(spec, Eigen::VectorXd::Constant(1, 0.1),
                             Eigen::VectorXd::Constant(1, 1.1)), 1e-12);
}

TEST(KernelsTest, ProductKernelIsHadamardProductOfGrams) {
  Rng rng(2);
  const Eigen::MatrixXd s = RandomStates(10, rng);
  const KernelSpec ks{{true, false}, {0.8, 2.0}, 1.0};
  const KernelSpec ka{{false}, {0.5}, 1.0};
  const KernelSpec joint{{true, false, false}, {0.8, 2.0, 0.5}, 1.0};
  const Eigen::MatrixXd prod =
      GaussianGram(ks, s.leftCols(2), s.leftCols(2)).cwiseProduct(
          GaussianGram(ka, s.rightCols(1), s.rightCols(1)));
  EXPECT_LT((prod - GaussianGram(joint, s, s)).cwiseAbs().maxCoeff(), 1e-12);
}

// Mean absolute error between the random-feature Gram z(x_i)^T z(x_j) and the exact kernel.
double FeatureGramError(const std::vector<bool>& periodic, const std::vector<double>& bw, int num,
                        const Eigen::MatrixXd& x) {
  auto map = FeatureMap::Create({periodic, bw, num, 77});
  EXPECT_TRUE(map.ok());
  const Eigen::MatrixXd z = map->FeaturesBatch(x);
  const Eigen::MatrixXd exact = GaussianGram({periodic, bw, 1.0}, x, x);
  return (z * z.transpose() - exact).cwiseAbs().mean();
}

TEST(KernelsTest, FourierFeatureGramApproachesGaussianAndPeriodicKernels) {
  Rng rng(3);
  const Eigen::MatrixXd x = RandomStates(60, rng);
  for (const auto& periodic : {std::vector<bool>{false, false, false},
                               std::vector<bool>{true, false, false}}) {
    const std::vector<double> bw = {0.9, 1.5, 0.7};
    const double e100 = FeatureGramError(periodic, bw, 100, x);
    const double e1000 = FeatureGramError(periodic, bw, 1000, x);
    const double e10000 = FeatureGramError(periodic, bw, 10000, x);
    // Monte-Carlo error ~ 1/sqrt(L): each tenfold L divides it by about 3.16.
    EXPECT_GT(e100 / e1000, 2.0) << periodic[0];
    EXPECT_LT(e100 / e1000, 5.0) << periodic[0];
    EXPECT_GT(e1000 / e10000, 2.0) << periodic[0];
    EXPECT_LT(e1000 / e10000, 5.0) << periodic[0];
    EXPECT_LT(e10000, 0.02);
  }
}

TEST(KernelsTest, LinearAndIndicatorGrams) {
  Eigen::MatrixXd x(3, 2);
  x << 1, 2, 3, 4, 1, 2;
  const Eigen::MatrixXd lin = LinearGram(x, x);
  EXPECT_EQ(lin(0, 1), 1 * 3 + 2 * 4);
  const Eigen::MatrixXd ind = IndicatorGram(x, x);
  EXPECT_EQ(ind(0, 0), 1.0);
  EXPECT_EQ(ind(0, 1), 0.0);
  EXPECT_EQ(ind(0, 2), 1.0);
}

TEST(KernelsTest, MedianBandwidthIsTheMedianDistance) {
  Eigen::MatrixXd x(5, 1);
  x << 0, 1, 2, 3, 4;  // pairwise distances: 1 x4, 2 x3, 3 x2, 4 x1 -> median of 10 is 2
  EXPECT_DOUBLE_EQ(MedianBandwidth(x, {0}, {false}), 2.0);
  EXPECT_DOUBLE_EQ(MedianBandwidth(Eigen::MatrixXd::Ones(4, 1), {0}, {false}), 1.0);
}

// A discrete dim where most pairs are equal: the median over the pairs that differ (a flag of
// 0 or 1000 gets 1000, where the plain median, 0, fell back to 1); a spread far below 1e-12 is
// still a spread.
TEST(KernelsTest, MedianBandwidthOfMostlyEqualRowsUsesThePairsThatDiffer) {
  Eigen::MatrixXd flag = Eigen::MatrixXd::Zero(10, 1);
  flag(3, 0) = 1000.0;  // 9 of 45 pairs differ, all by 1000
  EXPECT_DOUBLE_EQ(MedianBandwidth(flag, {0}, {false}), 1000.0);
  Eigen::MatrixXd levels(10, 1);
  // 28 of 45 pairs equal; those that differ: 8 by 2, 1 by 3, 8 by 5, so their median is 3.
  levels << 0, 0, 0, 0, 0, 0, 0, 0, 2, 5;
  EXPECT_DOUBLE_EQ(MedianBandwidth(levels, {0}, {false}), 3.0);
  Eigen::MatrixXd tiny(5, 1);
  tiny << 0, 1e-15, 2e-15, 3e-15, 4e-15;
  EXPECT_NEAR(MedianBandwidth(tiny, {0}, {false}), 2e-15, 1e-28);
}

}  // namespace
}  // namespace reps
