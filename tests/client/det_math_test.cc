#include "client/runtime/det_math.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "gtest/gtest.h"

namespace reps {
namespace {

// Distance in units in the last place between two finite doubles of the same sign.
int64_t UlpDistance(double a, double b) {
  int64_t ia, ib;
  std::memcpy(&ia, &a, 8);
  std::memcpy(&ib, &b, 8);
  if (ia < 0) ia = std::numeric_limits<int64_t>::min() - ia;
  if (ib < 0) ib = std::numeric_limits<int64_t>::min() - ib;
  return ia > ib ? ia - ib : ib - ia;
}

TEST(DetMathTest, LogMatchesLibmWithinTwoUlp) {
  std::vector<double> xs = {1e-300, 1e-20, 1e-5, 0.1, 0.5, 0.70710678, 0.9999999, 1.0,
                            1.0000001, 2.0, 3.14159, 1e5, 1e300};
  for (int i = 1; i <= 2000; ++i) xs.push_back(static_cast<double>(i) / 2001.0);
  for (double x : xs) {
    const double expected = std::log(x);
    const double got = DetLog(x);
    if (std::abs(expected) < 1e-6) {
      EXPECT_NEAR(got, expected, 1e-22 + 4e-16 * std::abs(expected)) << "x=" << x;
    } else {
      EXPECT_LE(UlpDistance(got, expected), 2) << "x=" << x;
    }
  }
  EXPECT_EQ(DetLog(1.0), 0.0);
}

TEST(DetMathTest, LogHandlesEdgeCases) {
  EXPECT_TRUE(std::isinf(DetLog(0.0)) && DetLog(0.0) < 0);
  EXPECT_TRUE(std::isnan(DetLog(-1.0)));
  EXPECT_TRUE(std::isnan(DetLog(std::numeric_limits<double>::quiet_NaN())));
  EXPECT_NEAR(DetLog(std::numeric_limits<double>::denorm_min()), -744.44007192138126, 1e-12);
}

TEST(DetMathTest, CosAndSinMatchLibm) {
  for (int i = -20000; i <= 20000; ++i) {
    const double x = i * 0.0137;  // covers about [-274, 274]
    EXPECT_NEAR(DetCos(x), std::cos(x), 2e-16 * (1.0 + std::abs(x))) << "x=" << x;
    EXPECT_NEAR(DetSin(x), std::sin(x), 2e-16 * (1.0 + std::abs(x))) << "x=" << x;
  }
  EXPECT_EQ(DetCos(0.0), 1.0);
  EXPECT_EQ(DetSin(0.0), 0.0);
}

TEST(DetMathTest, ScaledCosLoopIsBitIdenticalToScalar) {
  std::vector<double> x(1001);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = -50.0 + 0.1 * static_cast<double>(i) + 1e-3;
  std::vector<double> y = x;
  DetScaledCosInPlace(y.data(), y.size(), 0.25);
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(y[i], 0.25 * DetCos(x[i])) << i;
}

}  // namespace
}  // namespace reps
