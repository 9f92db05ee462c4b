// Random Fourier features (Rahimi and Recht 2007; paper Sec. 2.7) for a Gaussian kernel on
// transformed inputs: periodic dims become (cos x, sin x) (the periodic kernel of Sec. 2.7),
// every dim is divided by its bandwidth, and z(x) = sqrt(2/L) cos(Omega x~ + b) with
// Omega ~ N(0, I) and b ~ U(0, 2 pi) drawn from the project's specified generator (rng.h), so
// (layout, bandwidths, L, seed) determine Omega and b bit for bit on every platform.
// z(x)^T z(y) approximates exp(-|x~ - y~|^2 / 2). Immutable after Create(); thread-safe to share.
#ifndef REPS_CLIENT_RUNTIME_FEATURE_MAP_H_
#define REPS_CLIENT_RUNTIME_FEATURE_MAP_H_

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace reps {

// How Omega and b are drawn.
// - kIid: the paper's (Rahimi and Recht): every row of Omega an independent N(0, I) draw, every
//   phase an independent U(0, 2 pi) draw. The policy's map, which workers rebuild from the
//   spec, is always kIid.
// - kHaltonPaired: randomised quasi-Monte Carlo frequencies in sine/cosine pairs, for the
//   learner's own maps (V's and the embedding's) when the transformed input has few dims.
//   Frequency k (k = 0 .. ceil(L/2) - 1) is point k + 1 of the Halton sequence in
//   2 ceil(D~/2) dims (bases the first primes), shifted modulo 1 by one uniform draw per dim
//   (Cranley and Patterson), mapped to N(0, I) pair by pair with Box-Muller; features 2k and
//   2k + 1 share it, with phases b_k and b_k + pi/2, so their products sum to
//   (2/L) cos(w^T(x - y)) with no phase noise. Unbiased like kIid (each frequency is
//   marginally N(0, I)), with a smaller kernel error at the same L in low dims (Avron et al.
//   2016, JMLR 17(120); Sutherland and Schneider 2015). At most kMaxHaltonDims transformed
//   dims: Box-Muller pairs neighbouring large primes, whose first few hundred Halton points lie
//   near lines, and at L = 500 the Gram error measured 0.2-1.0 of iid's at 8 dims, 0.6-1.1 at
//   16 and 1.3-2.2 at 24-32 (2026-12-23, a review's check).
enum class FeatureDraw { kIid = 0, kHaltonPaired = 1 };
constexpr int kMaxHaltonDims = 12;

struct FeatureMapSpec {
  std::vector<bool> periodic;      // per input dim: angle in radians, kernel on (cos, sin)
  std::vector<double> bandwidths;  // per input dim, > 0 and finite
  int num_features = 0;            // L >= 0; L = 0 gives the empty map (constant policies)
  uint64_t seed = 0;
  FeatureDraw draw = FeatureDraw::kIid;
};

class FeatureMap {
 public:
  // Validates the spec (names the offending field and value) and draws Omega and b.
  static absl::StatusOr<FeatureMap> Create(FeatureMapSpec spec);

  // The same random draws with other bandwidths (hyper-parameter searches use this).
  absl::StatusOr<FeatureMap> WithBandwidths(std::vector<double> bandwidths) const;

  int input_dim() const { return static_cast<int>(spec_.periodic.size()); }
  // Dimension of the transformed input: input_dim() plus one per periodic dim.
  int transformed_dim() const { return static_cast<int>(omega_.cols()); }
  int num_features() const { return spec_.num_features; }
  const FeatureMapSpec& spec() const { return spec_; }

  // Stable 64-bit hash (FNV-1a) of layout, bandwidths, L, seed and (unless kIid) the draw;
  // identifies the map.
  uint64_t fingerprint() const { return fingerprint_; }

  // Omega: L x transformed_dim() standard-normal draws, before bandwidth scaling.
  const Eigen::MatrixXd& omega() const { return omega_; }
  // b: L phases in [0, 2 pi).
  const Eigen::VectorXd& phase() const { return phase_; }
  // For each transformed dim, the input dim it comes from.
  const std::vector<int>& transformed_source() const { return source_; }

  // Writes the unscaled transformed input of x (length input_dim()) into u (transformed_dim()).
  void TransformInput(const double* x, double* u) const;
  // Rows are samples: n x input_dim() -> n x transformed_dim(), unscaled.
  Eigen::MatrixXd TransformInputs(const Eigen::Ref<const Eigen::MatrixXd>& x) const;

  // z(x) for one input, summed in a fixed order (bit-reproducible): the worker's path.
  void Features(const double* x, double* z) const;
  Eigen::VectorXd Features(const Eigen::Ref<const Eigen::VectorXd>& x) const;
  // Rows are samples: n x input_dim() -> n x L, through a matrix product (the learner's
  // path; equal to Features() up to rounding, since the product's summation order differs).
  Eigen::MatrixXd FeaturesBatch(const Eigen::Ref<const Eigen::MatrixXd>& x) const;

  // Scale of every feature: sqrt(2 / L).
  double amplitude() const { return amplitude_; }

 // An empty map with no inputs and no features (a placeholder; use Create()).
  FeatureMap() = default;

 private:
  void Rescale();

  FeatureMapSpec spec_;
  Eigen::MatrixXd omega_;         // L x D~, N(0, 1)
  Eigen::MatrixXd scaled_omega_;  // L x D~, column j divided by the bandwidth of its source
  Eigen::VectorXd phase_;
  std::vector<int> source_;
  double amplitude_ = 0.0;
  uint64_t fingerprint_ = 0;
};

// Dims of the transformed input of a layout: one per non-periodic dim, two per periodic dim.
int TransformedDim(const std::vector<bool>& periodic);

// OK if a kHaltonPaired map fits `transformed_dims` (at most kMaxHaltonDims); else
// INVALID_ARGUMENT: `field` followed by "kHaltonPaired needs at most ..., got N".
absl::Status CheckHaltonDims(int transformed_dims, const std::string& field);

// Validates a bandwidth vector against a layout: one positive finite value per dim.
absl::Status ValidateBandwidths(const std::vector<double>& bandwidths, int input_dim,
                                const char* field);

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_FEATURE_MAP_H_
