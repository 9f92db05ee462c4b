// The two representations an NP-REPS iteration can use, behind one interface: random Fourier
// features (Sec. 2.7, what the service ships) and exact kernels (Sec. 2.2-2.5). Each builds
// the Bellman-error design of Eq. 12/14 for a set of transitions, fits the generalising policy
// (Eq. 15 or Eq. 16-17), and evaluates the three cross-validation objectives of Sec. 2.6.
// Implementations are stateless apart from their settings; thread-compatible.
#ifndef REPS_SERVER_LEARNER_PATHS_H_
#define REPS_SERVER_LEARNER_PATHS_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/policy.h"
#include "server/learner/dual.h"
#include "server/learner/learner.h"
#include "server/learner/sparse_policy.h"
#include "server/learner/window.h"

namespace reps {

struct PathSettings {
  std::vector<bool> periodic;  // per state dim
  std::vector<int> groups;     // per state dim, bandwidth group ids 0..G-1
  ActionBounds bounds;
  double gamma = 0.98;
  double epsilon = 0.5;
  double alpha_l2 = 0.0;
  double value_basis_ratio = 1e-3;  // eigenvalue ratio of the V basis (PCA: pca_min_ratio)
  int value_basis_components = 0;   // at most this many V basis components; 0: no cap
  ValueCvCriterion value_cv = ValueCvCriterion::kSampledTdError;
  TransitionModel transition_model = TransitionModel::kEmbedding;  // LearnerOptions'
  int value_cv_folds = 2;  // LearnerOptions::value_cv_folds (capped at the roll-out count)
  int value_cv_scored_folds = 0;  // LearnerOptions::value_cv_scored_folds (0: all)
  bool value_cv_by_transition = false;  // LearnerOptions::value_cv_by_transition
  bool censored_policy_cv = false;  // LearnerOptions::censored_policy_cv
  bool policy_cv_weighted_noise = false;  // LearnerOptions::policy_cv_weighted_noise
  int policy_cv_folds = 0;  // LearnerOptions::policy_cv_folds (0: the path's own)
  int num_features_value = 500;
  int num_features_embedding = 500;
  int num_features_policy = 500;
  uint64_t seed_value = 1, seed_embedding = 2, seed_policy = 3;
  FeatureDraw draw_value = FeatureDraw::kIid;      // LearnerOptions::value_feature_draw
  FeatureDraw draw_embedding = FeatureDraw::kIid;  // LearnerOptions::embedding_feature_draw
  // The feature path only: inducing inputs for Nystrom features (nystrom.h) in place of V's
  // random features (states, m x state dims) and of the embedding's psi(s, a) (state-actions,
  // m x (state + action dims)); empty: random Fourier features (LearnerMethod::kNystromDual).
  Eigen::MatrixXd value_inducing;
  Eigen::MatrixXd embedding_inducing;
  // MakeSparsePolicyPath only: the sparse GP policy's inducing inputs (m x state dims).
  Eigen::MatrixXd policy_inducing;
  DualSolverOptions dual;

  int state_dim() const { return static_cast<int>(periodic.size()); }
  int action_dim() const { return bounds.dim(); }
};

// The value basis y(s) the dual works in (features projected on their numerical range, or
// kernel functions centred at the sampled states) and the design built from it.
struct Design {
  Eigen::MatrixXd design;        // n x m: delta = r + design * alpha
  Eigen::VectorXd initial_mean;  // m: mean of y over the initial states
  // y at arbitrary states (q x state dims -> q x m), for held-out TD errors.
  std::function<Eigen::MatrixXd(const Eigen::MatrixXd&)> basis;
  // The embedding's prediction E[y(s') | s, a] at arbitrary state-actions (q x state dims,
  // q x action dims -> q x m): the expected next value the design uses, at held-out samples.
  // Empty with TransitionModel::kSamples (no model of unseen (s, a)).
  std::function<Eigen::MatrixXd(const Eigen::MatrixXd&, const Eigen::MatrixXd&)> predict_next;
};

// Work an objective can reuse between evaluations that differ only in some hyper-parameters
// (a search varies one at a time): each path keeps its own kind of entry here. One cache per
// search over one data set; not thread-safe.
class CvCache {
 public:
  virtual ~CvCache() = default;
};

struct FittedPolicy {
  std::shared_ptr<const Policy> policy;
  std::optional<GaussianPolicy> feature_policy;  // set on the feature path
};

class LearnerPath {
 public:
  virtual ~LearnerPath() = default;

  virtual absl::StatusOr<Design> BuildDesign(const TransitionData& data,
                                             const HyperParameters& h) const = 0;
  virtual absl::StatusOr<FittedPolicy> FitPolicy(const TransitionData& data,
                                                 const Eigen::VectorXd& weights,
                                                 const HyperParameters& h) const = 0;

  // Sec. 2.6 objectives; lower is better, +infinity where a fit fails. `cache` (optional,
  // from NewCache(), owned by the caller) must only be shared by calls on the same data (and
  // weights): it lets an evaluation reuse what does not depend on the parameter that changed.
  // Two-fold CV (by roll-out) of the embedding's prediction error of the V basis at s'.
  virtual double EmbeddingCvError(const TransitionData& data, const HyperParameters& h,
                                  CvCache* cache = nullptr) const = 0;
  // Two-fold CV of the dual's V on held-out roll-outs (settings().value_cv): the mean squared
  // TD error per held-out transition, or the held-out dual value.
  double TdCvError(const TransitionData& data, const HyperParameters& h) const;
  // Negative weighted predictive log-likelihood of the actions, one fold per roll-out.
  virtual double PolicyCvLoss(const TransitionData& data, const Eigen::VectorXd& weights,
                              const HyperParameters& h, CvCache* cache = nullptr) const = 0;
  virtual std::unique_ptr<CvCache> NewCache() const { return nullptr; }

  const PathSettings& settings() const { return settings_; }

 protected:
  explicit LearnerPath(PathSettings settings) : settings_(std::move(settings)) {}
  // The held-out policy loss of one fold (rows of `data`, whose draws `raw` the caller has
  // gathered) under its predictive means and the policy's variances (sigma_f^2 + l, l =
  // `noise_variance`): WeightedGaussianLoss of the draws, with censored_policy_cv the censored
  // one, with policy_cv_weighted_noise WeightedNoiseGaussianLoss.
  // The policy CV's folds, each the rows of its roll-outs in order: with policy_cv_folds = k
  // >= 2, roll-out r in fold r mod k (k capped at the roll-out count), else `own` folds (0:
  // one per roll-out).
  std::vector<std::vector<int>> PolicyFolds(const TransitionData& data, int own) const;
  double HeldOutPolicyLoss(const TransitionData& data, const std::vector<int>& rows,
                           const Eigen::MatrixXd& raw, const Eigen::MatrixXd& means,
                           const Eigen::VectorXd& variances, const Eigen::VectorXd& weights,
                           double noise_variance) const;
  PathSettings settings_;
};

std::unique_ptr<LearnerPath> MakeFeaturePath(PathSettings settings);
std::unique_ptr<LearnerPath> MakeKernelPath(PathSettings settings);
// The sparse GP policies of Sec. 2.7 (sparse_policy.h, LearnerMethod kPlv, kSpgp,
// kSparseRegression) on the feature path: the design and the embedding's CV are the feature
// path's (with settings.value_inducing / embedding_inducing, Nystrom features: the effective
// kernel k_m^T K_mm^{-1} k_m of these sparsifications, as Sec. 3.3 uses K_nm as the dual's
// features), the policy is a SparseGpPolicy at settings.policy_inducing, and its CV is Sec. 3.7's
// two folds by roll-out (a sparse fit has no cheap leave-one-roll-out downdate; settings.
// policy_cv_folds >= 2 sets another count), the window's weights as normalised: the policy
// fitted on one fold, at the same inducing inputs, scored on the other by the held-out
// likelihood of the other paths. FitPolicy's result has no feature_policy.
std::unique_ptr<LearnerPath> MakeSparsePolicyPath(PathSettings settings, SparsePolicyKind kind);

// The bandwidths (per group) of the state part of the embedding's input psi(s, a): its own
// when set, else V's.
const std::vector<double>& EmbeddingStateBandwidths(const HyperParameters& h);

// Per-group values expanded to per-dim values through the group ids.
std::vector<double> ExpandGroups(const std::vector<double>& per_group,
                                 const std::vector<int>& groups);

// Weighted Gaussian log-likelihood loss of actions under predictive means and variances:
// sum_i w_i [0.5 log(2 pi v_i) + 0.5 |a_i - m_i|^2 / v_i] per action dim.
double WeightedGaussianLoss(const Eigen::MatrixXd& actions, const Eigen::MatrixXd& means,
                            const Eigen::VectorXd& variances, const Eigen::VectorXd& weights);

// The weighted GP's held-out loss (LearnerOptions::policy_cv_weighted_noise): step i is a draw
// with noise variance `noise_variance` / w_i on top of its epistemic part (variances(i) -
// noise_variance), scored unweighted: sum_i 0.5 d log(2 pi v_i) + 0.5 |a_i - m_i|^2 / v_i with
// v_i = variances(i) + noise_variance (1 / w_i - 1).
double WeightedNoiseGaussianLoss(const Eigen::MatrixXd& actions, const Eigen::MatrixXd& means,
                                 const Eigen::VectorXd& variances, const Eigen::VectorXd& weights,
                                 double noise_variance);

// The same loss with the system's clipping as censoring: where the draw was clipped (raw !=
// applied, per action dim), the term is -log P(draw beyond the bound it was clipped to) =
// -log Phi((m - high) / sqrt(v)) or -log Phi((low - m) / sqrt(v)), the likelihood of the
// applied action under the policy as the system executes it; elsewhere the Gaussian term of
// the draw.
double WeightedCensoredGaussianLoss(const Eigen::MatrixXd& raw, const Eigen::MatrixXd& applied,
                                    const ActionBounds& bounds, const Eigen::MatrixXd& means,
                                    const Eigen::VectorXd& variances,
                                    const Eigen::VectorXd& weights);

// log Phi(x), the standard normal CDF, accurate far into the lower tail.
double LogNormalCdf(double x);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_PATHS_H_
