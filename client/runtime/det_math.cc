// Compiled with -ffp-contract=off (see client/CMakeLists.txt): no fused multiply-add, so the
// operation order written here is the operation order executed, on every platform.
#include "client/runtime/det_math.h"

#include <cmath>
#include <limits>

namespace reps {
namespace {

constexpr double kTwoOverPi = 6.36619772367581382433e-01;
// pi/2 split into parts of 33 significant bits, so q * kPio2_k is exact for |q| < 2^20.
constexpr double kPio2_1 = 1.57079632673412561417e+00;
constexpr double kPio2_2 = 6.07710050630396597660e-11;
constexpr double kPio2_3 = 2.02226624871116645580e-21;

constexpr double kLn2Hi = 6.93147180369123816490e-01;
constexpr double kLn2Lo = 1.90821492927058770002e-10;
constexpr double kSqrtHalf = 7.07106781186547524401e-01;

// Taylor polynomials on |r| <= pi/4 (+ rounding); truncation error below 1e-19.
inline double SinPoly(double r) {
  const double r2 = r * r;
  double p = 1.0 / 355687428096000.0;  // 1/17!
  p = -1.0 / 1307674368000.0 + r2 * p;  // 1/15!
  p = 1.0 / 6227020800.0 + r2 * p;      // 1/13!
  p = -1.0 / 39916800.0 + r2 * p;       // 1/11!
  p = 1.0 / 362880.0 + r2 * p;          // 1/9!
  p = -1.0 / 5040.0 + r2 * p;           // 1/7!
  p = 1.0 / 120.0 + r2 * p;             // 1/5!
  p = -1.0 / 6.0 + r2 * p;              // 1/3!
  return r + (r * r2) * p;
}

inline double CosPoly(double r) {
  const double r2 = r * r;
  double p = -1.0 / 6402373705728000.0;  // 1/18!
  p = 1.0 / 20922789888000.0 + r2 * p;   // 1/16!
  p = -1.0 / 87178291200.0 + r2 * p;     // 1/14!
  p = 1.0 / 479001600.0 + r2 * p;        // 1/12!
  p = -1.0 / 3628800.0 + r2 * p;         // 1/10!
  p = 1.0 / 40320.0 + r2 * p;            // 1/8!
  p = -1.0 / 720.0 + r2 * p;             // 1/6!
  p = 1.0 / 24.0 + r2 * p;               // 1/4!
  p = -0.5 + r2 * p;                     // 1/2!
  return 1.0 + r2 * p;
}

// 2*pi as the double nearest it plus the rest: kTwoPiHi + kTwoPiLo = 2*pi to about 1e-32.
constexpr double kTwoPiHi = 6.28318530717958647693e+00;
constexpr double kTwoPiLo = 2.44929359829470635445e-16;
// Reduce's three-part pi/2 is exact for |x| below this; larger arguments are brought below it
// first (PreReduce).
constexpr double kSmallArgument = 1048576.0;  // 2^20

// For |x| >= kSmallArgument: x - k*2*pi for the integer k that std::fmod removes. fmod is exact
// (IEEE 754), so only k*kTwoPiLo is rounded: the result is within about 1e-15 of the true
// reduction while |x| < 2^52, where k is exact. From 2^52 on, where neighbouring doubles are at
// least 1 apart and the phase carries no information, the kTwoPiLo correction is dropped: the
// result is still a deterministic angle in (-2*pi, 2*pi), so cos and sin stay in [-1, 1]. NaN
// and +-inf give NaN.
double PreReduce(double x) {
  const double r = std::fmod(x, kTwoPiHi);
  if (!(std::abs(x) < 4503599627370496.0)) return r;  // 2^52, or NaN
  const double k = std::round((x - r) / kTwoPiHi);
  return r - k * kTwoPiLo;
}

// Reduces x (|x| < 2^20) to r in about [-pi/4, pi/4] with x = r + q*pi/2; returns q mod 4 as
// (odd, half): j = odd + 2*half. All values are small integers held exactly in doubles.
struct Reduced {
  double r;
  double odd;
  double half;
};

inline Reduced ReduceSmall(double x) {
  const double q = std::floor(x * kTwoOverPi + 0.5);
  double r = x - q * kPio2_1;
  r = r - q * kPio2_2;
  r = r - q * kPio2_3;
  const double j = q - 4.0 * std::floor(q * 0.25);
  const double half = std::floor(j * 0.5);
  const double odd = j - 2.0 * half;
  return {r, odd, half};
}

// Reduces any x; only |x| >= 2^20 (rare: a feature's phase is w^T x + b) takes the branch.
inline Reduced Reduce(double x) {
  return ReduceSmall(std::abs(x) < kSmallArgument ? x : PreReduce(x));
}

// cos(r + j*pi/2) for j = odd + 2*half: j=0 c, j=1 -s, j=2 -c, j=3 s.
// Selection by multiplying with exact 0/1 values keeps the loop branch-free.
inline double CosFromReduced(const Reduced& z) {
  const double s = SinPoly(z.r);
  const double c = CosPoly(z.r);
  const double base = (1.0 - z.odd) * c + z.odd * s;
  const double flip = z.odd + z.half - 2.0 * z.odd * z.half;  // 1 for j in {1, 2}
  return (1.0 - 2.0 * flip) * base;
}

}  // namespace

double DetLog(double x) {
  if (std::isnan(x) || x < 0.0) return std::numeric_limits<double>::quiet_NaN();
  if (x == 0.0) return -std::numeric_limits<double>::infinity();
  if (std::isinf(x)) return x;
  int e = 0;
  double m = std::frexp(x, &e);  // x = m * 2^e, m in [0.5, 1), exact
  if (m < kSqrtHalf) {
    m = m * 2.0;  // exact
    e -= 1;
  }
  // log(m) = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.1716.
  const double s = (m - 1.0) / (m + 1.0);
  const double s2 = s * s;
  double p = 1.0 / 23.0;
  for (int k = 21; k >= 1; k -= 2) p = 1.0 / static_cast<double>(k) + s2 * p;
  const double log_m = 2.0 * s * p;
  const double de = static_cast<double>(e);
  return de * kLn2Hi + (log_m + de * kLn2Lo);
}

double DetCos(double x) { return CosFromReduced(Reduce(x)); }

double DetSin(double x) {
  // sin(r + j*pi/2): j=0 s, j=1 c, j=2 -s, j=3 -c.
  const Reduced z = Reduce(x);
  const double s = SinPoly(z.r);
  const double c = CosPoly(z.r);
  const double base = (1.0 - z.odd) * s + z.odd * c;
  return (1.0 - 2.0 * z.half) * base;
}

void DetScaledCosInPlace(double* x, std::size_t n, double scale) {
  // The common case, every |x| < 2^20, runs a loop without Reduce's rare branch so that it
  // vectorises; the check is one cheap pass. A NaN also takes the general loop.
  bool small = true;
  for (std::size_t i = 0; i < n; ++i) small &= std::abs(x[i]) < kSmallArgument;
  if (small) {
    for (std::size_t i = 0; i < n; ++i) x[i] = scale * CosFromReduced(ReduceSmall(x[i]));
  } else {
    for (std::size_t i = 0; i < n; ++i) x[i] = scale * CosFromReduced(Reduce(x[i]));
  }
}

}  // namespace reps
