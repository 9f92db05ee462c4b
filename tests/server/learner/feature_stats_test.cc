#include "server/learner/feature_stats.h"

#include <vector>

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

// Held features give the streamed results bit for bit (the learner's results must not depend
// on whether a window's features fit the budget), for few input dimensions (rank-one feature
// updates) and many (a matrix product inside FeaturesBatch), at the learner's feature counts.
TEST(FeatureStatsTest, HeldFeaturesGiveTheStreamedResultsBitForBit) {
  for (int dims : {3, 40}) {
    auto map = FeatureMap::Create({std::vector<bool>(dims, false),
                                   std::vector<double>(dims, 1.3), 500, 9});
    ASSERT_TRUE(map.ok());
    Rng rng(static_cast<uint64_t>(dims));
    const Eigen::MatrixXd x = testing::RandomMatrix(1100, dims, rng);
    const Eigen::MatrixXd t = testing::RandomMatrix(1100, 207, rng);
    const Eigen::VectorXd w = testing::RandomMatrix(1100, 1, rng).cwiseAbs();
    const Eigen::MatrixXd p = testing::RandomMatrix(500, 291, rng);
    const BlockFeatures held(*map, x, /*hold=*/true);
    const BlockFeatures streamed(*map, x, /*hold=*/false);
    ASSERT_TRUE(held.held());
    ASSERT_FALSE(streamed.held());
    for (const Eigen::VectorXd& weights : {Eigen::VectorXd(), w}) {
      const FeatureStats a = held.Stats(weights, t), b = streamed.Stats(weights, t);
      EXPECT_TRUE(a.gram == b.gram) << dims;
      EXPECT_TRUE(a.cross == b.cross) << dims;
      EXPECT_TRUE(a.sum == b.sum) << dims;
    }
    EXPECT_TRUE(held.Cross(t) == streamed.Stats(Eigen::VectorXd(), t).cross) << dims;
    EXPECT_TRUE(held.Project(p) == streamed.Project(p)) << dims;
    EXPECT_TRUE(held.Project(p) == ProjectFeatures(*map, x, p)) << dims;
  }
}

TEST(FeatureStatsTest, FeaturesAboveTheBudgetAreStreamed) {
  auto map = FeatureMap::Create({{false}, {1.0}, 4, 1});
  ASSERT_TRUE(map.ok());
  const Eigen::MatrixXd x =
      Eigen::MatrixXd::Zero(BlockFeatures::kMaxHeldFeatureValues / 4 + 1, 1);
  EXPECT_FALSE(BlockFeatures(*map, x, /*hold=*/true).held());
  const Eigen::MatrixXd few = x.topRows(10);
  EXPECT_TRUE(BlockFeatures(*map, few, /*hold=*/true).held());
}

}  // namespace
}  // namespace reps
