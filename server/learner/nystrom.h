// Nystrom features of an exact kernel at m inducing inputs Z (the sparsifications of Sec. 2.7):
// phi(x) = L^{-1} k(Z, x) with L L^T = K_ZZ + jitter I, so that
// phi(x)^T phi(y) = k_Z(x)^T (K_ZZ + jitter I)^{-1} k_Z(y), the effective kernel of the PLV
// approach (Seeger et al. 2003), regularised "where necessary" as the paper does. Unlike random
// Fourier features the basis is where the data is: at the inducing inputs the effective kernel
// is (up to the jitter) the exact one. Immutable; thread-safe.
#ifndef REPS_SERVER_LEARNER_NYSTROM_H_
#define REPS_SERVER_LEARNER_NYSTROM_H_

#include <memory>
#include <vector>

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "server/learner/feature_stats.h"
#include "server/learner/kernels.h"

namespace reps {

class NystromMap {
 public:
  // The jitter added to K_ZZ's diagonal, relative to the kernel's variance: near-duplicate
  // inducing inputs would otherwise make L^{-1} blow up.
  static constexpr double kRelativeJitter = 1e-6;

  // inducing: m x input dims (m >= 1), in the kernel's input layout (periodic dims as angles).
  // InvalidArgument for a bad spec or layout, Internal if the Cholesky fails.
  static absl::StatusOr<NystromMap> Create(KernelSpec spec, Eigen::MatrixXd inducing);

  int num_features() const { return static_cast<int>(inducing_.rows()); }
  // n x m: phi(x_i)^T as rows. FeatureFunction::Of(map) wraps it for BlockFeatures.
  Eigen::MatrixXd FeaturesBatch(const Eigen::Ref<const Eigen::MatrixXd>& x) const;

 private:
  NystromMap() = default;
  KernelSpec spec_;
  Eigen::MatrixXd inducing_;
  std::shared_ptr<const Eigen::LLT<Eigen::MatrixXd>> llt_;
};

// Inducing inputs on a regular grid (Sec. 3.2's fixed basis functions, LearnerMethod::kRbfGrid),
// in the kernel's input layout: per dim `points` values, a periodic dim's (an angle) at
// -pi + 2 pi k / points (the circle without a duplicate), another's evenly from low to high,
// both included (one value where low == high: a constant dim needs no more); every combination,
// the first dim varying slowest. low/high are ignored for periodic dims. InvalidArgument for
// points < 2, sizes that differ, a non-finite or inverted range, or more than max_centres
// combinations (naming the count).
absl::StatusOr<Eigen::MatrixXd> RegularGrid(const std::vector<double>& low,
                                            const std::vector<double>& high,
                                            const std::vector<bool>& periodic, int points,
                                            int max_centres);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_NYSTROM_H_
