#include "client/runtime/feature_map.h"

#include <cmath>
#include <cstdio>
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

// Mean absolute error of the feature Gram against the exact kernel over the pairs of distinct
// points (the diagonal is exact for paired features, so it would flatter them).
double MeanGramError(const FeatureMap& map, const Eigen::MatrixXd& x) {
  const Eigen::MatrixXd z = map.FeaturesBatch(x);
  const Eigen::MatrixXd gram = z * z.transpose();
  double err = 0;
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    for (Eigen::Index j = 0; j < x.rows(); ++j) {
      if (i == j) continue;
      err += std::abs(gram(i, j) - ExactKernel(map.spec().periodic, map.spec().bandwidths,
                                               x.row(i).transpose(), x.row(j).transpose()));
    }
  }
  return err / static_cast<double>(x.rows() * (x.rows() - 1));
}

FeatureMap MakeDrawnMap(FeatureDraw draw, int num, uint64_t seed, std::vector<bool> periodic,
                        std::vector<double> bw) {
  auto map = FeatureMap::Create({std::move(periodic), std::move(bw), num, seed, draw});
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

TEST(FeatureMapTest, HaltonPairedDrawIsTheSpecifiedConstruction) {
  // Rebuilt by hand from the specification in feature_map.h with <cmath>: shifts, then per
  // frequency a phase; Halton point k + 1 in bases 2, 3 (and 5, 7), Box-Muller, shared by the
  // pair, the second phase pi/2 later.
  const std::vector<bool> periodic = {true, false};  // 3 transformed dims: 2 Box-Muller pairs
  const int num = 7;                                 // odd: the last frequency has one feature
  const FeatureMap map =
      MakeDrawnMap(FeatureDraw::kHaltonPaired, num, 77, periodic, {0.7, 2.0});
  auto radical = [](int i, int p) {
    double f = 1, r = 0;
    for (; i > 0; i /= p) r += (f /= p) * (i % p);
    return r;
  };
  Rng rng(77);
  double shift[4];
  for (double& s : shift) s = rng.Uniform();
  const int primes[4] = {2, 3, 5, 7};
  for (int k = 0; k < 4; ++k) {
    const double b = 2 * M_PI * rng.Uniform();
    double w[4];
    for (int p = 0; p < 2; ++p) {
      const double u0 = std::fmod(radical(k + 1, primes[2 * p]) + shift[2 * p], 1.0);
      const double u1 = std::fmod(radical(k + 1, primes[2 * p + 1]) + shift[2 * p + 1], 1.0);
      w[2 * p] = std::sqrt(-2 * std::log(1 - u0)) * std::cos(2 * M_PI * u1);
      w[2 * p + 1] = std::sqrt(-2 * std::log(1 - u0)) * std::sin(2 * M_PI * u1);
    }
    for (int row : {2 * k, 2 * k + 1}) {
      if (row >= num) continue;
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(map.omega()(row, j), w[j], 1e-12) << row << j;
    }
    EXPECT_NEAR(map.phase()(2 * k), b, 1e-12);
    if (2 * k + 1 < num) {
      EXPECT_NEAR(map.phase()(2 * k + 1), std::fmod(b + M_PI / 2, 2 * M_PI), 1e-12);
    }
  }
}

TEST(FeatureMapTest, HaltonPairedApproximatesTheKernelBetterThanIid) {
  // The pendulum's layouts (V: angle and velocity; the embedding adds the action), random
  // points, five seeds each: the same L, a clearly smaller Gram error, and a faster than
  // Monte Carlo convergence.
  Rng rng(23);
  for (const std::vector<bool>& periodic :
       {std::vector<bool>{true, false}, std::vector<bool>{true, false, false}}) {
    const std::vector<double> bw(periodic.size(), 0.8);
    Eigen::MatrixXd x(40, periodic.size());
    for (int i = 0; i < 40; ++i) {
      for (std::size_t d = 0; d < periodic.size(); ++d) x(i, d) = rng.Uniform(-3, 3);
    }
    double iid = 0, halton = 0, halton_large = 0;
    for (uint64_t seed = 1; seed <= 5; ++seed) {
      iid += MeanGramError(MakeDrawnMap(FeatureDraw::kIid, 500, seed, periodic, bw), x);
      halton +=
          MeanGramError(MakeDrawnMap(FeatureDraw::kHaltonPaired, 500, seed, periodic, bw), x);
      halton_large +=
          MeanGramError(MakeDrawnMap(FeatureDraw::kHaltonPaired, 5000, seed, periodic, bw), x);
    }
    std::printf("%zu input dims: mean |gram error| at L=500: iid %.5f, halton %.5f; "
                "halton L=5000 %.5f\n",
                periodic.size(), iid / 5, halton / 5, halton_large / 5);
    // Measured: 0.55 and 0.72 of iid's error; tenfold L divides it by 4.6-4.8 (iid's Monte
    // Carlo rate would be sqrt(10) = 3.2).
    EXPECT_LT(halton, 0.8 * iid);
    EXPECT_LT(halton_large, 0.3 * halton);
  }
}

TEST(FeatureMapTest, HaltonPairedIsUnbiased) {
  // Over many map seeds the mean of z(x)^T z(y) is the kernel, for an odd L (the last
  // frequency with one feature) as for an even one: within 4 standard errors of the mean.
  const std::vector<bool> periodic = {true, false};
  const std::vector<double> bw = {0.7, 2.0};
  const Eigen::Vector2d x(0.3, -1.0), y(1.4, 0.5);
  const double exact = ExactKernel(periodic, bw, x, y);
  for (int num : {8, 9}) {
    const int seeds = 4000;
    double sum = 0, sum2 = 0;
    for (int s = 0; s < seeds; ++s) {
      const FeatureMap map = MakeDrawnMap(FeatureDraw::kHaltonPaired, num, 1000 + s, periodic, bw);
      const double k = map.Features(x).dot(map.Features(y));
      sum += k;
      sum2 += k * k;
    }
    const double mean = sum / seeds;
    const double se = std::sqrt((sum2 / seeds - mean * mean) / seeds);
    EXPECT_NEAR(mean, exact, 4 * se) << "L = " << num << ", s.e. " << se;
    EXPECT_LT(se, 0.01);
  }
}

TEST(FeatureMapTest, HaltonPairedLimitsAndFingerprint) {
  const FeatureMap iid = MakeDrawnMap(FeatureDraw::kIid, 50, 1, {true, false}, {0.7, 2.0});
  const FeatureMap halton =
      MakeDrawnMap(FeatureDraw::kHaltonPaired, 50, 1, {true, false}, {0.7, 2.0});
  EXPECT_EQ(iid.fingerprint(), MakeMap(50, 1).fingerprint());  // kIid's hash is unchanged
  EXPECT_NE(iid.fingerprint(), halton.fingerprint());
  // 13 transformed dims: one more than the Halton bases (6 periodic dims count twice).
  std::vector<bool> periodic(7, true);
  periodic[6] = false;
  auto wide = FeatureMap::Create(
      {periodic, std::vector<double>(7, 1.0), 10, 1, FeatureDraw::kHaltonPaired});
  EXPECT_EQ(wide.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(wide.status().message(), HasSubstr("at most 12 transformed input dims"));
  EXPECT_THAT(wide.status().message(), HasSubstr("got 13"));
  EXPECT_TRUE(FeatureMap::Create({std::vector<bool>(12, false), std::vector<double>(12, 1.0), 10,
                                  1, FeatureDraw::kHaltonPaired})
                  .ok());
  auto bad = FeatureMap::Create({{false}, {1.0}, 10, 1, static_cast<FeatureDraw>(7)});
  EXPECT_THAT(bad.status().message(), HasSubstr("FeatureMapSpec.draw"));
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
