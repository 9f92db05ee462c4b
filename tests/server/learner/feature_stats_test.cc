#include "server/learner/feature_stats.h"

#include "gtest/gtest.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

TEST(FeatureStatsTest, StreamedStatisticsEqualDenseProducts) {
  auto map = FeatureMap::Create({{true, false}, {0.7, 2.0}, 40, 3});
  ASSERT_TRUE(map.ok());
  Rng rng(1);
  // 700 rows: several blocks of 256 plus a partial one.
  const Eigen::MatrixXd x = testing::RandomMatrix(700, 2, rng);
  const Eigen::MatrixXd t = testing::RandomMatrix(700, 3, rng);
  const Eigen::VectorXd w = testing::RandomMatrix(700, 1, rng).cwiseAbs();
  const Eigen::MatrixXd z = map->FeaturesBatch(x);
  const FeatureStats plain = AccumulateFeatureStats(*map, x, Eigen::VectorXd(), t);
  EXPECT_LT((plain.gram - z.transpose() * z).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((plain.cross - z.transpose() * t).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((plain.sum - z.colwise().sum().transpose()).cwiseAbs().maxCoeff(), 1e-12);
  const FeatureStats weighted = AccumulateFeatureStats(*map, x, w, t);
  EXPECT_LT((weighted.gram - z.transpose() * w.asDiagonal() * z).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((weighted.cross - z.transpose() * w.asDiagonal() * t).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((weighted.sum - z.transpose() * w).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(AccumulateFeatureStats(*map, x).cross.size(), 0);
  const Eigen::MatrixXd p = testing::RandomMatrix(40, 5, rng);
  EXPECT_LT((ProjectFeatures(*map, x, p) - z * p).cwiseAbs().maxCoeff(), 1e-12);
}

}  // namespace
}  // namespace reps
