// The project's specified random number generator: xoshiro256** seeded through SplitMix64,
// uniform doubles from the top 53 bits, normals by Box–Muller with the project's own
// deterministic log/cos/sin (det_math.h). The same seed gives the same bits on every
// IEEE-754 platform and compiler, which is what makes a feature map reproducible from
// (seed, layout) alone. Not thread-safe: one Rng per thread; Fork() derives independent streams.
#ifndef REPS_CLIENT_RUNTIME_RNG_H_
#define REPS_CLIENT_RUNTIME_RNG_H_

#include <cstdint>

namespace reps {

// SplitMix64 (Steele, Lea, Flood 2014): used to expand a 64-bit seed into generator state.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next();

 private:
  uint64_t state_;
};

class Rng {
 public:
  explicit Rng(uint64_t seed);

  // Next raw 64-bit output of xoshiro256** (Blackman and Vigna 2018).
  uint64_t NextU64();
  // Uniform on [0, 1): (NextU64() >> 11) * 2^-53.
  double Uniform();
  // Uniform on [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n) for n >= 1 (Lemire's multiply-shift with rejection).
  uint64_t UniformInt(uint64_t n);
  // Standard normal. Box–Muller on (u1 in (0, 1], u2 in [0, 1)) produces pairs; the second
  // value of a pair is returned by the next call.
  double Normal();
  // Normal with the given mean and standard deviation.
  double Normal(double mean, double stddev) { return mean + stddev * Normal(); }

  // An independent generator for sub-stream `stream` (e.g. a roll-out index): seeded from
  // this generator's seed and the stream id, not from its current position.
  Rng Fork(uint64_t stream) const;

  uint64_t seed() const { return seed_; }

 private:
  uint64_t seed_;
  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// A seed for a run that asked for none: 64 bits from std::random_device (the kernel's
// entropy), never 0. Print it, so that the run can be repeated with it.
uint64_t FreshSeed();

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_RNG_H_
