#include "client/runtime/rng.h"

#include <cmath>
#include <cstdint>
#include <set>
#include <vector>

#include "gtest/gtest.h"

namespace reps {
namespace {

TEST(RngTest, SplitMix64MatchesPublishedSequence) {
  // Reference sequence of SplitMix64 for seed 1234567 (as in Java's SplittableRandom).
  SplitMix64 sm(1234567);
  EXPECT_EQ(sm.Next(), 6457827717110365317ULL);
  EXPECT_EQ(sm.Next(), 3203168211198807973ULL);
  EXPECT_EQ(sm.Next(), 9817491932198370423ULL);
  EXPECT_EQ(sm.Next(), 4593380528125082431ULL);
  EXPECT_EQ(sm.Next(), 16408922859458223821ULL);
}

TEST(RngTest, XoshiroMatchesIndependentReference) {
  // Values from an independent Python implementation of SplitMix64 seeding + xoshiro256**.
  Rng rng(42);
  EXPECT_EQ(rng.NextU64(), 1546998764402558742ULL);
  EXPECT_EQ(rng.NextU64(), 6990951692964543102ULL);
  EXPECT_EQ(rng.NextU64(), 12544586762248559009ULL);
  EXPECT_EQ(rng.NextU64(), 17057574109182124193ULL);
  EXPECT_EQ(rng.NextU64(), 18295552978065317476ULL);
}

TEST(RngTest, UniformIsInUnitIntervalWithRightMoments) {
  Rng rng(7);
  double sum = 0, sum2 = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double u = rng.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    sum += u;
    sum2 += u * u;
  }
  EXPECT_NEAR(sum / n, 0.5, 0.005);
  EXPECT_NEAR(sum2 / n - (sum / n) * (sum / n), 1.0 / 12.0, 0.002);
}

TEST(RngTest, NormalHasStandardMomentsAndTails) {
  Rng rng(11);
  const int n = 400000;
  double sum = 0, sum2 = 0, sum4 = 0;
  int beyond2 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = rng.Normal();
    ASSERT_TRUE(std::isfinite(z));
    sum += z;
    sum2 += z * z;
    sum4 += z * z * z * z;
    if (std::abs(z) > 2.0) ++beyond2;
  }
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(sum2 / n, 1.0, 0.01);
  EXPECT_NEAR(sum4 / n, 3.0, 0.05);
  EXPECT_NEAR(static_cast<double>(beyond2) / n, 0.0455, 0.002);  // P(|Z| > 2)
}

TEST(RngTest, UniformIntIsUnbiasedAndInRange) {
  Rng rng(3);
  std::vector<int> counts(7, 0);
  for (int i = 0; i < 70000; ++i) {
    const uint64_t k = rng.UniformInt(7);
    ASSERT_LT(k, 7u);
    ++counts[k];
  }
  for (int c : counts) EXPECT_NEAR(c, 10000, 400);
  EXPECT_EQ(rng.UniformInt(1), 0u);
}

TEST(RngTest, SameSeedSameStreamAndForksDiffer) {
  Rng a(99), b(99);
  for (int i = 0; i < 100; ++i) ASSERT_EQ(a.Normal(), b.Normal());
  Rng f1 = a.Fork(1), f2 = a.Fork(2), f1b = b.Fork(1);
  EXPECT_NE(f1.NextU64(), f2.NextU64());
  Rng f1c = Rng(99).Fork(1);
  EXPECT_EQ(f1b.NextU64(), f1c.NextU64());  // a fork depends on seed and stream only
}

// A run without a seed gets a fresh one: never 0 (0 asks for a fresh seed) and not the same
// twice (before, every reps-sim run and replica used seed 1 and replayed the same noise).
TEST(RngTest, FreshSeedsAreNonZeroAndDiffer) {
  std::set<uint64_t> seen;
  for (int i = 0; i < 20; ++i) {
    const uint64_t seed = FreshSeed();
    EXPECT_NE(seed, 0u);
    seen.insert(seed);
  }
  EXPECT_EQ(seen.size(), 20u);
}

}  // namespace
}  // namespace reps
