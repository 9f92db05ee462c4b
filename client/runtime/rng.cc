// Compiled with -ffp-contract=off (see client/CMakeLists.txt).
#include "client/runtime/rng.h"

#include <cmath>
#include <random>

#include "client/runtime/det_math.h"

namespace reps {
namespace {

inline uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

constexpr double kTwoPi = 6.28318530717958647692e+00;
constexpr double kTwoPow53Inv = 1.0 / 9007199254740992.0;  // 2^-53

}  // namespace

uint64_t SplitMix64::Next() {
  uint64_t z = (state_ += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

Rng::Rng(uint64_t seed) : seed_(seed) {
  SplitMix64 sm(seed);
  for (uint64_t& s : s_) s = sm.Next();
}

uint64_t Rng::NextU64() {
  const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = Rotl(s_[3], 45);
  return result;
}

double Rng::Uniform() { return static_cast<double>(NextU64() >> 11) * kTwoPow53Inv; }

uint64_t Rng::UniformInt(uint64_t n) {
  if (n <= 1) return 0;
  // Lemire (2019): 128-bit multiply, reject the biased low region.
  unsigned __int128 m = static_cast<unsigned __int128>(NextU64()) * n;
  uint64_t low = static_cast<uint64_t>(m);
  if (low < n) {
    const uint64_t threshold = (0 - n) % n;
    while (low < threshold) {
      m = static_cast<unsigned __int128>(NextU64()) * n;
      low = static_cast<uint64_t>(m);
    }
  }
  return static_cast<uint64_t>(m >> 64);
}

double Rng::Normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  // u1 in (0, 1] so the logarithm is finite; u2 in [0, 1).
  const double u1 = static_cast<double>((NextU64() >> 11) + 1) * kTwoPow53Inv;
  const double u2 = Uniform();
  const double radius = std::sqrt(-2.0 * DetLog(u1));  // sqrt is correctly rounded (IEEE)
  const double angle = kTwoPi * u2;
  spare_ = radius * DetSin(angle);
  has_spare_ = true;
  return radius * DetCos(angle);
}

Rng Rng::Fork(uint64_t stream) const {
  SplitMix64 sm(seed_ ^ (0xD1B54A32D192ED03ULL * (stream + 1)));
  return Rng(sm.Next());
}

uint64_t FreshSeed() {
  std::random_device device;
  uint64_t seed = 0;
  while (seed == 0) seed = (static_cast<uint64_t>(device()) << 32) ^ device();
  return seed;
}

}  // namespace reps
