// Sufficient statistics of random Fourier features computed block by block, so that the n x L
// feature matrix of a window is never held in memory: Grams, weighted Grams, cross products
// with targets and projections. Memory O(L^2 + L * targets); cost linear in n with a cache-
// sized working set, which keeps large windows (20000 transitions) linear in time.
#ifndef REPS_SERVER_LEARNER_FEATURE_STATS_H_
#define REPS_SERVER_LEARNER_FEATURE_STATS_H_

#include "Eigen/Core"
#include "client/runtime/feature_map.h"

namespace reps {

struct FeatureStats {
  Eigen::MatrixXd gram;   // Z^T diag(w) Z (L x L, both triangles)
  Eigen::MatrixXd cross;  // Z^T diag(w) T (L x targets columns), empty without targets
  Eigen::VectorXd sum;    // Z^T w (L)
};

// Statistics of the features z(x_i) of the rows of `inputs`, with per-row weights (empty:
// all 1) and optional targets (rows aligned with the inputs; 0 columns: none).
FeatureStats AccumulateFeatureStats(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                    const Eigen::VectorXd& weights = Eigen::VectorXd(),
                                    const Eigen::MatrixXd& targets = Eigen::MatrixXd());

// Z P for the rows of `inputs` (n x P.cols()), block by block.
Eigen::MatrixXd ProjectFeatures(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_FEATURE_STATS_H_
