// Sufficient statistics of random Fourier features computed block by block: Grams, weighted
// Grams, cross products with targets and projections. Streamed (the default), the n x L feature
// matrix of a window is never held in memory: memory O(L^2 + L * targets), cost linear in n with
// a cache-sized working set, which keeps large windows (20000 transitions) linear in time.
// BlockFeatures may instead hold the features when they are needed more than once and fit a
// budget; it computes them in the same row blocks, so every result is bit-identical either way.
#ifndef REPS_SERVER_LEARNER_FEATURE_STATS_H_
#define REPS_SERVER_LEARNER_FEATURE_STATS_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "client/runtime/feature_map.h"

namespace reps {

// What BlockFeatures evaluates: rows of inputs -> rows of features. A random Fourier FeatureMap
// (the paper's Sec. 2.7 features) or any other map of that shape, such as the Nystrom features
// of nystrom.h. Cheap to copy; thread-safe to call.
class FeatureFunction {
 public:
  using Batch = std::function<Eigen::MatrixXd(const Eigen::Ref<const Eigen::MatrixXd>&)>;
  FeatureFunction(Batch batch, int num_features)
      : batch_(std::move(batch)), num_features_(num_features) {}
  // Owns `map` (anything with a const FeaturesBatch(x) and num_features(): FeatureMap,
  // NystromMap), shared by the copies.
  template <typename Map>
  static FeatureFunction Of(Map map) {
    auto owned = std::make_shared<const Map>(std::move(map));
    const int num = owned->num_features();
    return FeatureFunction(
        [owned](const Eigen::Ref<const Eigen::MatrixXd>& x) { return owned->FeaturesBatch(x); },
        num);
  }
  // Refers to `map`, which must outlive every copy.
  static FeatureFunction Referring(const FeatureMap& map);

  Eigen::MatrixXd FeaturesBatch(const Eigen::Ref<const Eigen::MatrixXd>& x) const {
    return batch_(x);
  }
  int num_features() const { return num_features_; }

 private:
  Batch batch_;
  int num_features_ = 0;
};

struct FeatureStats {
  Eigen::MatrixXd gram;   // Z^T diag(w) Z (L x L, both triangles)
  Eigen::MatrixXd cross;  // Z^T diag(w) T (L x targets columns), empty without targets
  Eigen::VectorXd sum;    // Z^T w (L)
};

// The features z(x_i) of the rows of `inputs`, block by block. Holds them (n x L doubles) when
// `hold` and n x L <= kMaxHeldFeatureValues; otherwise recomputes them on every use. Keeps
// references to `map` and `inputs`, which must outlive it. Thread-compatible.
class BlockFeatures {
 public:
  // 2^25 doubles = 256 MiB: n = 20000 with L = 1000 fits, so every window of the paper's
  // experiments does.
  static constexpr int64_t kMaxHeldFeatureValues = int64_t{1} << 25;

  BlockFeatures(const FeatureMap& map, const Eigen::MatrixXd& inputs, bool hold)
      : BlockFeatures(FeatureFunction::Referring(map), inputs, hold) {}
  BlockFeatures(FeatureFunction map, const Eigen::MatrixXd& inputs, bool hold);
  // It keeps references: no temporaries.
  BlockFeatures(FeatureMap&&, const Eigen::MatrixXd&, bool) = delete;
  BlockFeatures(const FeatureMap&, Eigen::MatrixXd&&, bool) = delete;
  BlockFeatures(FeatureFunction, Eigen::MatrixXd&&, bool) = delete;

  bool held() const { return !held_.empty() || inputs_.rows() == 0; }
  // Statistics with per-row weights (empty: all 1) and optional targets (rows aligned with the
  // inputs; 0 columns: none).
  FeatureStats Stats(const Eigen::VectorXd& weights = Eigen::VectorXd(),
                     const Eigen::MatrixXd& targets = Eigen::MatrixXd()) const;
  // Z^T T alone (the `cross` of Stats(empty, T)).
  Eigen::MatrixXd Cross(const Eigen::MatrixXd& targets) const;
  // Z P (n x P.cols()).
  Eigen::MatrixXd Project(const Eigen::MatrixXd& projection) const;

 private:
  // f(begin, z): z the features of rows [begin, begin + z.rows()).
  template <typename F>
  void ForEachBlock(F&& f) const;

  const FeatureFunction map_;
  const Eigen::MatrixXd& inputs_;
  std::vector<Eigen::MatrixXd> held_;  // the features of each row block, when held
};

// BlockFeatures(map, inputs, /*hold=*/false).Stats(weights, targets).
FeatureStats AccumulateFeatureStats(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                    const Eigen::VectorXd& weights = Eigen::VectorXd(),
                                    const Eigen::MatrixXd& targets = Eigen::MatrixXd());

// BlockFeatures(map, inputs, /*hold=*/false).Project(projection).
Eigen::MatrixXd ProjectFeatures(const FeatureMap& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection);
Eigen::MatrixXd ProjectFeatures(const FeatureFunction& map, const Eigen::MatrixXd& inputs,
                                const Eigen::MatrixXd& projection);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_FEATURE_STATS_H_
