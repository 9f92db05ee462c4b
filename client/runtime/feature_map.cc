// Compiled with -ffp-contract=off (see client/CMakeLists.txt): Features() is bit-reproducible.
#include "client/runtime/feature_map.h"

#include <cmath>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/runtime/det_math.h"
#include "client/runtime/rng.h"

namespace reps {
namespace {

constexpr double kTwoPi = 6.28318530717958647692e+00;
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
  return h.hash();
}

}  // namespace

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
  FeatureMap map;
  map.spec_ = std::move(spec);
  for (int d = 0; d < dim; ++d) {
    map.source_.push_back(d);
    if (map.spec_.periodic[d]) map.source_.push_back(d);
  }
  const int num = map.spec_.num_features;
  const int tdim = static_cast<int>(map.source_.size());
  // The specified draw order: Omega row by row (feature l, then transformed dim j), then b.
  Rng rng(map.spec_.seed);
  map.omega_.resize(num, tdim);
  for (int l = 0; l < num; ++l) {
    for (int j = 0; j < tdim; ++j) map.omega_(l, j) = rng.Normal();
  }
  map.phase_.resize(num);
  for (int l = 0; l < num; ++l) map.phase_(l) = kTwoPi * rng.Uniform();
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
