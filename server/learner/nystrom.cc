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

absl::StatusOr<Eigen::MatrixXd> RegularGrid(const std::vector<double>& low,
                                            const std::vector<double>& high,
                                            const std::vector<bool>& periodic, int points,
                                            int max_centres) {
  const std::size_t dims = periodic.size();
  if (low.size() != dims || high.size() != dims) {
    return absl::InvalidArgumentError(absl::StrCat("grid: ", low.size(), " lower and ",
                                                   high.size(), " upper ends for ", dims, " dims"));
  }
  if (points < 2) return absl::InvalidArgumentError(absl::StrCat("grid: points is ", points));
  // The values of each dim, and the number of combinations (checked before it can overflow).
  std::vector<std::vector<double>> values(dims);
  double count = 1;
  for (std::size_t d = 0; d < dims; ++d) {
    if (periodic[d]) {
      for (int k = 0; k < points; ++k) values[d].push_back(-M_PI + 2.0 * M_PI * k / points);
    } else {
      if (!(std::isfinite(low[d]) && std::isfinite(high[d]) && low[d] <= high[d])) {
        return absl::InvalidArgumentError(
            absl::StrCat("grid: the range of dim ", d, " is [", low[d], ", ", high[d],
                         "]; need finite low <= high"));
      }
      if (low[d] == high[d]) {
        values[d].push_back(low[d]);
      } else {
        for (int k = 0; k < points; ++k) {
          values[d].push_back(low[d] + (high[d] - low[d]) * k / (points - 1));
        }
      }
    }
    count *= static_cast<double>(values[d].size());
  }
  if (count > max_centres) {
    return absl::InvalidArgumentError(absl::StrCat("grid: ", count, " centres (", points,
                                                   " per dim over ", dims,
                                                   " dims), more than ", max_centres));
  }
  const int n = static_cast<int>(count);
  Eigen::MatrixXd grid(n, static_cast<Eigen::Index>(dims));
  for (int i = 0; i < n; ++i) {
    int rest = i;  // mixed-radix digits of i, the last dim's the least significant
    for (std::size_t d = dims; d-- > 0;) {
      const int size = static_cast<int>(values[d].size());
      grid(i, static_cast<Eigen::Index>(d)) = values[d][rest % size];
      rest /= size;
    }
  }
  return grid;
}

}  // namespace reps
