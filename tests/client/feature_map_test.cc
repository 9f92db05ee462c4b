#include "client/runtime/feature_map.h"

#include <cmath>
#include <cstring>
#include <vector>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

FeatureMap MakeMap(int num, uint64_t seed = 5, std::vector<bool> periodic = {true, false},
                   std::vector<double> bw = {0.7, 2.0}) {
  auto map = FeatureMap::Create({std::move(periodic), std::move(bw), num, seed});
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

// The kernel the features approximate, written out directly: exp(-|x~ - y~|^2 / 2) with
// periodic dims mapped to (cos, sin) and every dim divided by its bandwidth.
double ExactKernel(const std::vector<bool>& periodic, const std::vector<double>& bw,
                   const Eigen::VectorXd& x, const Eigen::VectorXd& y) {
  double d2 = 0;
  for (std::size_t d = 0; d < periodic.size(); ++d) {
    if (periodic[d]) {
      const double dc = (std::cos(x(d)) - std::cos(y(d))) / bw[d];
      const double ds = (std::sin(x(d)) - std::sin(y(d))) / bw[d];
      d2 += dc * dc + ds * ds;
    } else {
      const double dd = (x(d) - y(d)) / bw[d];
      d2 += dd * dd;
    }
  }
  return std::exp(-0.5 * d2);
}

uint64_t Bits(double v) {
  uint64_t b;
  std::memcpy(&b, &v, 8);
  return b;
}

TEST(FeatureMapTest, DrawsAreTheSpecifiedSequence) {
  // Omega row by row, then the phases, from Rng(seed).Normal() / Uniform().
  const FeatureMap map = MakeMap(4, 123);
  Rng rng(123);
  for (int l = 0; l < 4; ++l) {
    for (int j = 0; j < map.transformed_dim(); ++j) EXPECT_EQ(map.omega()(l, j), rng.Normal());
  }
  for (int l = 0; l < 4; ++l) EXPECT_EQ(map.phase()(l), 6.28318530717958647692 * rng.Uniform());
}

TEST(FeatureMapTest, GoldenBitsForSeed2026) {
  // Pinned output of the specified generator: any platform or compiler must reproduce these.
  // The three draws were cross-checked bit for bit against an independent Python
  // implementation of the same specification (SplitMix64 + xoshiro256** + Box-Muller with the
  // det_math polynomials); the fingerprint is pinned so that a change of the hash is noticed.
  const FeatureMap map = MakeMap(3, 2026);
  EXPECT_EQ(Bits(map.omega()(0, 0)), 13820517105946773759ULL);
  EXPECT_EQ(Bits(map.omega()(2, 2)), 4586163207468236958ULL);
  EXPECT_EQ(Bits(map.phase()(1)), 4611705157760565604ULL);
  EXPECT_EQ(map.fingerprint(), 14144933309561889880ULL);
}

TEST(FeatureMapTest, SameSpecGivesBitIdenticalFeatures) {
  const FeatureMap a = MakeMap(200, 9), b = MakeMap(200, 9);
  const Eigen::Vector2d x(0.3, -1.2);
  const Eigen::VectorXd za = a.Features(x), zb = b.Features(x);
  for (int l = 0; l < 200; ++l) ASSERT_EQ(Bits(za(l)), Bits(zb(l)));
  EXPECT_EQ(a.fingerprint(), b.fingerprint());
}

TEST(FeatureMapTest, BatchMatchesSingleToRounding) {
  const FeatureMap map = MakeMap(300);
  Rng rng(1);
  Eigen::MatrixXd x(50, 2);
  for (int i = 0; i < 50; ++i) x.row(i) << rng.Uniform(-4, 4), rng.Uniform(-8, 8);
  const Eigen::MatrixXd z = map.FeaturesBatch(x);
  ASSERT_EQ(z.rows(), 50);
  ASSERT_EQ(z.cols(), 300);
  for (int i = 0; i < 50; ++i) {
    const Eigen::VectorXd zi = map.Features(x.row(i).transpose());
    EXPECT_LT((z.row(i).transpose() - zi).cwiseAbs().maxCoeff(), 1e-12) << i;
  }
}

TEST(FeatureMapTest, PeriodicDimIsPeriodic) {
  const FeatureMap map = MakeMap(100);
  const Eigen::VectorXd z1 = map.Features(Eigen::Vector2d(0.4, 1.0));
  const Eigen::VectorXd z2 = map.Features(Eigen::Vector2d(0.4 + 2 * M_PI, 1.0));
  EXPECT_LT((z1 - z2).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(FeatureMapTest, InnerProductApproachesKernelLikeInverseSqrtL) {
  // Mean absolute Gram error over random pairs for L = 100, 1000, 10000: falls ~ 1/sqrt(L).
  const std::vector<bool> periodic = {true, false};
  const std::vector<double> bw = {0.7, 2.0};
  Rng rng(17);
  Eigen::MatrixXd x(40, 2);
  for (int i = 0; i < 40; ++i) x.row(i) << rng.Uniform(-M_PI, M_PI), rng.Uniform(-3, 3);
  std::vector<double> errors;
  for (int num : {100, 1000, 10000}) {
    const FeatureMap map = MakeMap(num, 31, periodic, bw);
    const Eigen::MatrixXd z = map.FeaturesBatch(x);
    const Eigen::MatrixXd gram = z * z.transpose();
    double err = 0;
    for (int i = 0; i < 40; ++i) {
      for (int j = 0; j < 40; ++j) {
        err += std::abs(gram(i, j) -
                        ExactKernel(periodic, bw, x.row(i).transpose(), x.row(j).transpose()));
      }
    }
    errors.push_back(err / 1600.0);
  }
  // Each tenfold increase of L should shrink the error by about sqrt(10) = 3.16.
  EXPECT_GT(errors[0] / errors[1], 2.0);
  EXPECT_LT(errors[0] / errors[1], 5.0);
  EXPECT_GT(errors[1] / errors[2], 2.0);
  EXPECT_LT(errors[1] / errors[2], 5.0);
  EXPECT_LT(errors[2], 0.02);
}

TEST(FeatureMapTest, FingerprintIdentifiesLayoutBandwidthsSizeAndSeed) {
  const FeatureMap base = MakeMap(50, 1);
  EXPECT_NE(base.fingerprint(), MakeMap(51, 1).fingerprint());
  EXPECT_NE(base.fingerprint(), MakeMap(50, 2).fingerprint());
  EXPECT_NE(base.fingerprint(), MakeMap(50, 1, {false, false}).fingerprint());
  EXPECT_NE(base.fingerprint(), MakeMap(50, 1, {true, false}, {0.7, 2.1}).fingerprint());
  auto rescaled = base.WithBandwidths({0.7, 2.0});
  ASSERT_TRUE(rescaled.ok());
  EXPECT_EQ(rescaled->fingerprint(), base.fingerprint());
}

TEST(FeatureMapTest, WithBandwidthsKeepsDrawsAndChangesScale) {
  auto lin = FeatureMap::Create({{false, false}, {1.0, 1.0}, 64, 3});
  ASSERT_TRUE(lin.ok());
  auto wide = lin->WithBandwidths({2.0, 2.0});
  ASSERT_TRUE(wide.ok());
  EXPECT_EQ(wide->omega(), lin->omega());
  EXPECT_EQ(wide->phase(), lin->phase());
  // Doubling every bandwidth equals halving the input.
  EXPECT_LT((wide->Features(Eigen::Vector2d(1.0, -2.0)) -
             lin->Features(Eigen::Vector2d(0.5, -1.0))).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_FALSE(lin->WithBandwidths({1.0}).ok());
}

TEST(FeatureMapTest, RejectsBadSpecs) {
  auto no_dims = FeatureMap::Create({{}, {}, 10, 1});
  EXPECT_THAT(no_dims.status().message(), HasSubstr("input dimension"));
  auto mismatch = FeatureMap::Create({{false, true}, {1.0}, 10, 1});
  EXPECT_THAT(mismatch.status().message(), HasSubstr("expected 2 bandwidths"));
  auto negative = FeatureMap::Create({{false}, {-1.0}, 10, 1});
  EXPECT_THAT(negative.status().message(), HasSubstr("bandwidths[0] must be positive"));
  auto nan = FeatureMap::Create({{false}, {std::nan("")}, 10, 1});
  EXPECT_FALSE(nan.ok());
  auto num = FeatureMap::Create({{false}, {1.0}, -3, 1});
  EXPECT_THAT(num.status().message(), HasSubstr("num_features"));
  EXPECT_EQ(num.status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace reps
