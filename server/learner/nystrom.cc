#include "server/learner/nystrom.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace reps {

absl::StatusOr<NystromMap> NystromMap::Create(KernelSpec spec, Eigen::MatrixXd inducing) {
  if (inducing.rows() < 1) return absl::InvalidArgumentError("Nystrom map: no inducing inputs");
  if (spec.periodic.size() != spec.bandwidths.size() ||
      static_cast<Eigen::Index>(spec.periodic.size()) != inducing.cols()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "Nystrom map: ", spec.periodic.size(), " periodic flags and ", spec.bandwidths.size(),
        " bandwidths for inducing inputs of ", inducing.cols(), " dims"));
  }
  for (std::size_t d = 0; d < spec.bandwidths.size(); ++d) {
    const double b = spec.bandwidths[d];
    if (!(std::isfinite(b) && b > 0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("Nystrom map: bandwidth of dim ", d, " is ", b, "; need > 0"));
    }
  }
  if (!inducing.allFinite()) {
    return absl::InvalidArgumentError("Nystrom map: inducing inputs must be finite");
  }
  Eigen::MatrixXd k = GaussianGram(spec, inducing, inducing);
  k.diagonal().array() += kRelativeJitter * spec.variance;
  auto llt = std::make_shared<Eigen::LLT<Eigen::MatrixXd>>(k);
  if (llt->info() != Eigen::Success) {
    return absl::InternalError(absl::StrCat("Nystrom map: Cholesky of K_ZZ + jitter failed (m = ",
                                            inducing.rows(), ")"));
  }
  NystromMap m;
  m.spec_ = std::move(spec);
  m.inducing_ = std::move(inducing);
  m.llt_ = std::move(llt);
  return m;
}

Eigen::MatrixXd NystromMap::FeaturesBatch(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
  // (L^{-1} K_Zx)^T: one triangular solve with n right-hand sides.
  Eigen::MatrixXd kzx = GaussianGram(spec_, inducing_, x);  // m x n
  llt_->matrixL().solveInPlace(kzx);
  return kzx.transpose();
}

}  // namespace reps
