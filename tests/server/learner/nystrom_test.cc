#include "server/learner/nystrom.h"

#include <cmath>
#include <vector>

#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/learner/feature_stats.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

const KernelSpec kSpec{{true, false}, {0.7, 2.0}, 1.0};

// The slow reference: k_Z(x)^T (K_ZZ + jitter I)^{-1} k_Z(y) from single kernel evaluations
// and a pivoted LU solve.
double EffectiveKernel(const Eigen::MatrixXd& z, const Eigen::VectorXd& x,
                       const Eigen::VectorXd& y) {
  const Eigen::Index m = z.rows();
  Eigen::MatrixXd k(m, m);
  Eigen::VectorXd kx(m), ky(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    for (Eigen::Index j = 0; j < m; ++j) {
      k(i, j) = GaussianKernel(kSpec, z.row(i).transpose(), z.row(j).transpose());
    }
    k(i, i) += NystromMap::kRelativeJitter;
    kx(i) = GaussianKernel(kSpec, z.row(i).transpose(), x);
    ky(i) = GaussianKernel(kSpec, z.row(i).transpose(), y);
  }
  return kx.dot(k.fullPivLu().solve(ky));
}

TEST(NystromTest, FeatureProductsAreTheEffectiveKernel) {
  Rng rng(4);
  const Eigen::MatrixXd z = testing::RandomMatrix(25, 2, rng) * 2.0;
  const Eigen::MatrixXd x = testing::RandomMatrix(30, 2, rng) * 2.0;
  absl::StatusOr<NystromMap> map = NystromMap::Create(kSpec, z);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->num_features(), 25);
  const Eigen::MatrixXd phi = map->FeaturesBatch(x);
  ASSERT_EQ(phi.rows(), 30);
  ASSERT_EQ(phi.cols(), 25);
  for (int i = 0; i < 30; i += 7) {
    for (int j = 0; j < 30; j += 5) {
      EXPECT_NEAR(phi.row(i).dot(phi.row(j)),
                  EffectiveKernel(z, x.row(i).transpose(), x.row(j).transpose()), 1e-9)
          << i << ", " << j;
    }
  }
  // At the inducing inputs the effective kernel is the exact one, up to the jitter.
  const Eigen::MatrixXd at = map->FeaturesBatch(z);
  EXPECT_LT((at * at.transpose() - GaussianGram(kSpec, z, z)).cwiseAbs().maxCoeff(), 1e-5);
  // Away from them it is smaller (a projection): k_eff(x, x) <= k(x, x) = 1.
  EXPECT_LE(phi.rowwise().squaredNorm().maxCoeff(), 1.0 + 1e-9);
  // The FeatureFunction view computes the same numbers, and block statistics work on it.
  const FeatureFunction f = FeatureFunction::Of(*map);
  EXPECT_EQ(f.num_features(), 25);
  EXPECT_EQ(f.FeaturesBatch(x), phi);
  const FeatureStats stats = BlockFeatures(f, x, /*hold=*/false).Stats();
  EXPECT_LT((stats.gram - phi.transpose() * phi).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(NystromTest, RefusesWhatItCannotBuild) {
  EXPECT_THAT(NystromMap::Create(kSpec, Eigen::MatrixXd(0, 2)).status().message(),
              HasSubstr("no inducing inputs"));
  EXPECT_THAT(NystromMap::Create(kSpec, Eigen::MatrixXd::Zero(3, 3)).status().message(),
              HasSubstr("2 periodic flags and 2 bandwidths for inducing inputs of 3 dims"));
  EXPECT_THAT(NystromMap::Create({{false}, {0.0}, 1.0}, Eigen::MatrixXd::Zero(3, 1))
                  .status()
                  .message(),
              HasSubstr("bandwidth of dim 0 is 0; need > 0"));
  // Duplicate inducing inputs are fine: the jitter keeps K_ZZ positive definite.
  EXPECT_TRUE(NystromMap::Create(kSpec, Eigen::MatrixXd::Ones(4, 2)).ok());
}

// The slow reference: three nested loops over hand-written values, the first dim slowest.
TEST(RegularGridTest, ListsEveryCombinationOnceInOrder) {
  const std::vector<double> angle = {-M_PI, -M_PI / 2, 0.0, M_PI / 2};  // the circle, 4 points
  const std::vector<double> speed = {-3.0, -1.0, 1.0, 3.0};             // both ends included
  const std::vector<double> torque = {2.0, 4.0, 6.0, 8.0};
  auto grid = RegularGrid({123.0, -3.0, 2.0}, {456.0, 3.0, 8.0}, {true, false, false}, 4, 64);
  ASSERT_TRUE(grid.ok()) << grid.status();
  ASSERT_EQ(grid->rows(), 64);
  ASSERT_EQ(grid->cols(), 3);
  int row = 0;
  for (double a : angle) {
    for (double s : speed) {
      for (double t : torque) {
        EXPECT_NEAR((*grid)(row, 0), a, 1e-12) << row;
        EXPECT_NEAR((*grid)(row, 1), s, 1e-12) << row;
        EXPECT_NEAR((*grid)(row, 2), t, 1e-12) << row;
        ++row;
      }
    }
  }
  // A constant dim has one value, so the grid has no duplicate centres.
  auto flat = RegularGrid({0.0, 5.0}, {1.0, 5.0}, {false, false}, 3, 100);
  ASSERT_TRUE(flat.ok()) << flat.status();
  EXPECT_EQ(*flat, (Eigen::MatrixXd(3, 2) << 0.0, 5.0, 0.5, 5.0, 1.0, 5.0).finished());
}

TEST(RegularGridTest, RefusesWhatItCannotBuild) {
  EXPECT_THAT(RegularGrid({0}, {1}, {false}, 1, 100).status().message(),
              HasSubstr("points is 1"));
  EXPECT_THAT(RegularGrid({0}, {1, 2}, {false}, 3, 100).status().message(),
              HasSubstr("1 lower and 2 upper ends for 1 dims"));
  EXPECT_THAT(RegularGrid({0, 2}, {1, 1}, {false, false}, 3, 100).status().message(),
              HasSubstr("the range of dim 1 is [2, 1]"));
  EXPECT_THAT(RegularGrid({0, NAN}, {1, 1}, {false, false}, 3, 100).status().message(),
              HasSubstr("the range of dim 1 is [nan, 1]"));
  EXPECT_THAT(RegularGrid(std::vector<double>(5, 0.0), std::vector<double>(5, 1.0),
                          std::vector<bool>(5, false), 10, 20000)
                  .status()
                  .message(),
              HasSubstr("100000 centres (10 per dim over 5 dims), more than 20000"));
  EXPECT_THAT(RegularGrid({0, 2}, {1, 1}, {false, false}, 3, 100).status().message(),
              HasSubstr("need finite low <= high"));
  // Too many to count in an int is refused, not wrapped round.
  EXPECT_FALSE(RegularGrid(std::vector<double>(601, 0.0), std::vector<double>(601, 1.0),
                           std::vector<bool>(601, false), 10, 20000)
                   .ok());
}

TEST(FeatureStatsTest, AFeatureFunctionOfAMapGivesItsStatisticsBitForBit) {
  auto map = FeatureMap::Create({{true, false}, {0.7, 2.0}, 40, 3});
  ASSERT_TRUE(map.ok());
  Rng rng(2);
  const Eigen::MatrixXd x = testing::RandomMatrix(600, 2, rng);
  const Eigen::VectorXd w = testing::RandomMatrix(600, 1, rng).cwiseAbs();
  const FeatureStats direct = BlockFeatures(*map, x, /*hold=*/true).Stats(w);
  const FeatureStats owned = BlockFeatures(FeatureFunction::Of(*map), x, /*hold=*/true).Stats(w);
  EXPECT_EQ(direct.gram, owned.gram);
  EXPECT_EQ(direct.sum, owned.sum);
}

}  // namespace
}  // namespace reps
