// Deterministic elementary functions for the parts of the project whose output is specified
// bit for bit: the random Fourier feature generator (Box–Muller) and feature evaluation.
// They use only IEEE-754 +, -, *, /, floor and exact scaling, in a fixed order, and are
// compiled with -ffp-contract=off, so every conforming platform and compiler gives the same
// bits (std::fmod, used for large arguments, is exact by IEEE 754). Accuracy: a few ulp for
// |x| < 2^20 (cos/sin) and x > 0 (log); cos/sin within about 1e-15 of the exact value for
// 2^20 <= |x| < 2^52, and in [-1, 1] for every finite x; thread-safe, no state.
#ifndef REPS_CLIENT_RUNTIME_DET_MATH_H_
#define REPS_CLIENT_RUNTIME_DET_MATH_H_

#include <cstddef>

namespace reps {

// Natural logarithm of x > 0 (returns -inf for 0, NaN for negative or NaN input).
double DetLog(double x);

// cos(x) and sin(x); NaN for NaN and +-inf (as std::cos).
double DetCos(double x);
double DetSin(double x);

// x[i] = scale * cos(x[i]) for i < n; a branch-free loop the compiler can vectorise.
// Bit-identical to scale * DetCos(x[i]) element by element.
void DetScaledCosInPlace(double* x, std::size_t n, double scale);

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_DET_MATH_H_
