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

// Beyond 2^20 the three-part pi/2 is no longer exact; glibc's cos/sin (a full reduction) is
// the reference. Before the large-argument reduction DetCos(1e15) was off by 0.05 and
// DetCos(1e20) was -5.5e35, so a feature of one huge observation poisoned a whole update.
TEST(DetMathTest, CosAndSinMatchLibmForLargeArguments) {
  int checked = 0;
  for (double x = 1048576.0; x < 4.5e15; x *= 1.0137) {
    for (double v : {x, -x, x + 0.3, std::nextafter(x, 0.0)}) {
      EXPECT_NEAR(DetCos(v), std::cos(v), 1e-15) << "x=" << v;
      EXPECT_NEAR(DetSin(v), std::sin(v), 1e-15) << "x=" << v;
      ++checked;
    }
  }
  EXPECT_GT(checked, 4000);
}

TEST(DetMathTest, CosAndSinStayBoundedForEveryFiniteArgument) {
  for (double x = 4.5e15; std::isfinite(x); x *= 1.37) {
    for (double v : {x, -x}) {
      const double c = DetCos(v), s = DetSin(v);
      EXPECT_LE(std::abs(c), 1.0) << "x=" << v;
      EXPECT_LE(std::abs(s), 1.0) << "x=" << v;
      EXPECT_NEAR(c * c + s * s, 1.0, 1e-15) << "x=" << v;
    }
  }
  const double big = std::numeric_limits<double>::max();
  EXPECT_LE(std::abs(DetCos(big)), 1.0);
  const double inf = std::numeric_limits<double>::infinity();
  for (double v : {inf, -inf, std::numeric_limits<double>::quiet_NaN()}) {
    EXPECT_TRUE(std::isnan(DetCos(v))) << v;
    EXPECT_TRUE(std::isnan(DetSin(v))) << v;
  }
}

TEST(DetMathTest, ScaledCosLoopIsBitIdenticalToScalar) {
  std::vector<double> x(1001);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = -50.0 + 0.1 * static_cast<double>(i) + 1e-3;
  std::vector<double> y = x;
  DetScaledCosInPlace(y.data(), y.size(), 0.25);
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(y[i], 0.25 * DetCos(x[i])) << i;
  // The same with large arguments among small ones (the loop's general branch).
  x[17] = 3e7;
  x[500] = -1e20;
  x[999] = 1e300;
  y = x;
  DetScaledCosInPlace(y.data(), y.size(), 0.25);
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(y[i], 0.25 * DetCos(x[i])) << i;
  EXPECT_NEAR(y[17], 0.25 * std::cos(3e7), 1e-15);
}

}  // namespace
}  // namespace reps
