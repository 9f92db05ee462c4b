// Compiled with -ffp-contract=off (see client/CMakeLists.txt): Features() is bit-reproducible.
#include "client/runtime/feature_map.h"

#include <cmath>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/runtime/det_math.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"

namespace reps {
namespace {

constexpr double kTwoPi = 6.28318530717958647692e+00;
constexpr double kPi = 3.14159265358979323846e+00;
constexpr int kMaxFeatures = 1 << 20;
constexpr int kMaxInputDim = 1 << 16;

class Fnv1a {
 public:
  void Bytes(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) {
      hash_ ^= p[i];
      hash_ *= 0x100000001B3ULL;
    }
  }
  // Integers and doubles are hashed as little-endian 64-bit words, independent of the host.
  void U64(uint64_t v) {
    unsigned char b[8];
    for (int i = 0; i < 8; ++i) b[i] = static_cast<unsigned char>(v >> (8 * i));
    Bytes(b, 8);
  }
  void F64(double v) {
    uint64_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    U64(bits);
  }
  uint64_t hash() const { return hash_; }

 private:
  uint64_t hash_ = 0xCBF29CE484222325ULL;
};

constexpr int kPrimes[kMaxHaltonDims] = {2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37};

// The radical inverse of i in base p: digits of i mirrored about the radix point, in [0, 1).
double RadicalInverse(uint64_t i, int p) {
  const double inv = 1.0 / p;
  double f = 1.0, r = 0.0;
  while (i > 0) {
    f *= inv;
    r += f * static_cast<double>(i % p);
    i /= p;
  }
  return r;
}

// kIid: Omega row by row (feature l, then transformed dim j), then b, all from one generator.
void DrawIid(Rng& rng, Eigen::MatrixXd& omega, Eigen::VectorXd& phase) {
  for (Eigen::Index l = 0; l < omega.rows(); ++l) {
    for (Eigen::Index j = 0; j < omega.cols(); ++j) omega(l, j) = rng.Normal();
  }
  for (Eigen::Index l = 0; l < phase.size(); ++l) phase(l) = kTwoPi * rng.Uniform();
}

// kHaltonPaired (see FeatureDraw): from the generator, the 2 ceil(D~/2) shifts, then the
// ceil(L/2) pair phases.
void DrawHaltonPaired(Rng& rng, Eigen::MatrixXd& omega, Eigen::VectorXd& phase) {
  const int num = static_cast<int>(omega.rows());
  const int tdim = static_cast<int>(omega.cols());
  const int pairs = (tdim + 1) / 2;
  const int freqs = (num + 1) / 2;
  std::vector<double> shift(2 * pairs);
  for (double& s : shift) s = rng.Uniform();
  for (int k = 0; k < freqs; ++k) {
    const double b = kTwoPi * rng.Uniform();
    for (int p = 0; p < pairs; ++p) {
      double u[2];
      for (int c = 0; c < 2; ++c) {
        u[c] = RadicalInverse(static_cast<uint64_t>(k) + 1, kPrimes[2 * p + c]) + shift[2 * p + c];
        if (u[c] >= 1.0) u[c] -= 1.0;
      }
      // Box-Muller with 1 - u in (0, 1] under the logarithm.
      const double radius = std::sqrt(-2.0 * DetLog(1.0 - u[0]));
      const double angle = kTwoPi * u[1];
      for (int c = 0; c < 2 && 2 * p + c < tdim; ++c) {
        const double w = radius * (c == 0 ? DetCos(angle) : DetSin(angle));
        omega(2 * k, 2 * p + c) = w;
        if (2 * k + 1 < num) omega(2 * k + 1, 2 * p + c) = w;
      }
    }
    phase(2 * k) = b;
    if (2 * k + 1 < num) {
      // cos(z + b + pi/2) = -sin(z + b): the pair's products sum to (2/L) cos(w^T (x - y)).
      const double b2 = b + 0.5 * kPi;
      phase(2 * k + 1) = b2 >= kTwoPi ? b2 - kTwoPi : b2;
    }
  }
}

uint64_t Fingerprint(const FeatureMapSpec& spec) {
  Fnv1a h;
  const char tag[] = "reps.rff.v1";
  h.Bytes(tag, sizeof tag - 1);
  h.U64(spec.periodic.size());
  for (std::size_t d = 0; d < spec.periodic.size(); ++d) {
    h.U64(spec.periodic[d] ? 1 : 0);
    h.F64(spec.bandwidths[d]);
  }
  h.U64(static_cast<uint64_t>(spec.num_features));
  h.U64(spec.seed);
  // kIid maps keep the fingerprints they had before FeatureDraw existed.
  if (spec.draw != FeatureDraw::kIid) h.U64(static_cast<uint64_t>(spec.draw));
  return h.hash();
}

}  // namespace

int TransformedDim(const std::vector<bool>& periodic) {
  int dims = 0;
  for (bool p : periodic) dims += p ? 2 : 1;
  return dims;
}

absl::Status CheckHaltonDims(int transformed_dims, const std::string& field) {
  if (transformed_dims <= kMaxHaltonDims) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      field, "kHaltonPaired needs at most ", kMaxHaltonDims,
      " transformed input dims (one per non-periodic dim, two per periodic dim), got ",
      transformed_dims));
}

absl::Status ValidateBandwidths(const std::vector<double>& bandwidths, int input_dim,
                                const char* field) {
  if (static_cast<int>(bandwidths.size()) != input_dim) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": expected ", input_dim,
                                                   " bandwidths (one per input dim), got ",
                                                   bandwidths.size()));
  }
  for (int d = 0; d < input_dim; ++d) {
    const double b = bandwidths[d];
    if (!(b > 0.0) || !std::isfinite(b)) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", d, "] must be positive and finite, got ", b));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<FeatureMap> FeatureMap::Create(FeatureMapSpec spec) {
  const int dim = static_cast<int>(spec.periodic.size());
  if (dim < 1 || dim > kMaxInputDim) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureMapSpec.periodic: input dimension must be in [1, ", kMaxInputDim, "], got ", dim));
  }
  if (absl::Status s = ValidateBandwidths(spec.bandwidths, dim, "FeatureMapSpec.bandwidths");
      !s.ok()) {
    return s;
  }
  if (spec.num_features < 0 || spec.num_features > kMaxFeatures) {
    return absl::InvalidArgumentError(absl::StrCat("FeatureMapSpec.num_features must be in [0, ",
                                                   kMaxFeatures, "], got ", spec.num_features));
  }
  if (spec.draw != FeatureDraw::kIid && spec.draw != FeatureDraw::kHaltonPaired) {
    return absl::InvalidArgumentError(absl::StrCat("FeatureMapSpec.draw: unknown value ",
                                                   static_cast<int>(spec.draw)));
  }
  FeatureMap map;
  map.spec_ = std::move(spec);
  for (int d = 0; d < dim; ++d) {
    map.source_.push_back(d);
    if (map.spec_.periodic[d]) map.source_.push_back(d);
  }
  const int num = map.spec_.num_features;
  const int tdim = static_cast<int>(map.source_.size());
  if (map.spec_.draw == FeatureDraw::kHaltonPaired) {
    RETURN_IF_ERROR(CheckHaltonDims(tdim, "FeatureMapSpec.draw: "));
  }
  Rng rng(map.spec_.seed);
  map.omega_.resize(num, tdim);
  map.phase_.resize(num);
  if (map.spec_.draw == FeatureDraw::kIid) {
    DrawIid(rng, map.omega_, map.phase_);
  } else {
    DrawHaltonPaired(rng, map.omega_, map.phase_);
  }
  map.amplitude_ = num > 0 ? std::sqrt(2.0 / static_cast<double>(num)) : 0.0;
  map.Rescale();
  return map;
}

absl::StatusOr<FeatureMap> FeatureMap::WithBandwidths(std::vector<double> bandwidths) const {
  if (absl::Status s = ValidateBandwidths(bandwidths, input_dim(), "bandwidths"); !s.ok()) {
    return s;
  }
  FeatureMap map = *this;
  map.spec_.bandwidths = std::move(bandwidths);
  map.Rescale();
  return map;
}

void FeatureMap::Rescale() {
  scaled_omega_.resize(omega_.rows(), omega_.cols());
  for (Eigen::Index j = 0; j < omega_.cols(); ++j) {
    const double bw = spec_.bandwidths[source_[j]];
    for (Eigen::Index l = 0; l < omega_.rows(); ++l) scaled_omega_(l, j) = omega_(l, j) / bw;
  }
  fingerprint_ = Fingerprint(spec_);
}

void FeatureMap::TransformInput(const double* x, double* u) const {
  int j = 0;
  for (int d = 0; d < input_dim(); ++d) {
    if (spec_.periodic[d]) {
      u[j++] = DetCos(x[d]);
      u[j++] = DetSin(x[d]);
    } else {
      u[j++] = x[d];
    }
  }
}

Eigen::MatrixXd FeatureMap::TransformInputs(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  Eigen::MatrixXd u(x.rows(), transformed_dim());
  int j = 0;
  for (int d = 0; d < input_dim(); ++d) {
    if (spec_.periodic[d]) {
      for (Eigen::Index i = 0; i < x.rows(); ++i) {
        u(i, j) = DetCos(x(i, d));
        u(i, j + 1) = DetSin(x(i, d));
      }
      j += 2;
    } else {
      u.col(j++) = x.col(d);
    }
  }
  return u;
}

void FeatureMap::Features(const double* x, double* z) const {
  const int num = num_features();
  if (num == 0) return;
  const int tdim = transformed_dim();
  // Small fixed buffer for the common case; the transformed input is at most 2 x input_dim.
  double stack_u[64];
  std::vector<double> heap_u;
  double* u = stack_u;
  if (tdim > 64) {
    heap_u.resize(tdim);
    u = heap_u.data();
  }
  TransformInput(x, u);
  std::memcpy(z, phase_.data(), sizeof(double) * num);
  // y = b + sum_j Omega_s[:, j] u_j, accumulated in the order j = 0, 1, ...
  for (int j = 0; j < tdim; ++j) {
    const double uj = u[j];
    const double* col = scaled_omega_.data() + static_cast<std::size_t>(j) * num;
    for (int l = 0; l < num; ++l) z[l] = z[l] + col[l] * uj;
  }
  DetScaledCosInPlace(z, num, amplitude_);
}

Eigen::VectorXd FeatureMap::Features(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  Eigen::VectorXd z(num_features());
  Features(x.data(), z.data());
  return z;
}

Eigen::MatrixXd FeatureMap::FeaturesBatch(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  const int num = num_features();
  Eigen::MatrixXd z(x.rows(), num);
  if (num == 0 || x.rows() == 0) return z;
  const Eigen::MatrixXd u = TransformInputs(x);
  z.rowwise() = phase_.transpose();
  if (transformed_dim() <= 16) {
    // Few input dims: rank-one updates beat a packed matrix product by a wide margin.
    for (int j = 0; j < transformed_dim(); ++j) {
      z.noalias() += u.col(j) * scaled_omega_.col(j).transpose();
    }
  } else {
    z.noalias() += u * scaled_omega_.transpose();
  }
  DetScaledCosInPlace(z.data(), static_cast<std::size_t>(z.size()), amplitude_);
  return z;
}

}  // namespace reps
