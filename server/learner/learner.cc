#include "server/learner/learner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <iterator>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"
#include "server/learner/kernels.h"
#include "server/learner/nystrom.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"
#include "server/learner/search.h"
#include "server/learner/sparse_policy.h"
#include "server/learner/window.h"

namespace reps {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

absl::Status CheckPositiveVector(const std::vector<double>& v, std::size_t expected,
                                 const char* field) {
  if (v.empty()) return absl::OkStatus();  // initialise from the data
  if (v.size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": expected ", expected, " values, got ", v.size()));
  }
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (!(v[i] > 0.0) || !std::isfinite(v[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] must be positive and finite, got ", v[i]));
    }
  }
  return absl::OkStatus();
}

// Seeds of the three feature maps, derived from the experiment seed; fixed across updates so
// that a worker's frequency matrix stays valid while only the bandwidths change.
uint64_t DerivedSeed(uint64_t seed, uint64_t purpose) {
  SplitMix64 sm(seed ^ (0x9E3779B97F4A7C15ULL * purpose));
  return sm.Next();
}

// m distinct indices of 0 .. n-1 drawn uniformly (a partial Fisher-Yates shuffle), in draw
// order; all n when m >= n.
std::vector<int> RandomSubset(int n, int m, Rng& rng) {
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  m = std::min(m, n);
  for (int i = 0; i < m; ++i) {
    const int j = i + static_cast<int>(rng.UniformInt(static_cast<uint64_t>(n - i)));
    std::swap(order[i], order[j]);
  }
  order.resize(m);
  return order;
}

// The methods with exact kernels throughout (the kernel path, no feature maps).
bool UsesKernelPath(LearnerMethod m) {
  return m == LearnerMethod::kExact || m == LearnerMethod::kSubsample;
}

// The sparse GP policy a method fits, if any.
std::optional<SparsePolicyKind> SparsePolicyOf(LearnerMethod m) {
  switch (m) {
    case LearnerMethod::kSpgp:
      return SparsePolicyKind::kSpgp;
    case LearnerMethod::kPlv:
      return SparsePolicyKind::kPlv;
    case LearnerMethod::kSparseRegression:
      return SparsePolicyKind::kRegression;
    default:
      return std::nullopt;
  }
}

// The methods whose dual works on Nystrom features at window points drawn each update.
bool DrawsWindowInducingInputs(LearnerMethod m) {
  return m == LearnerMethod::kNystromDual || FitsSparseGpPolicy(m);
}

std::unique_ptr<LearnerPath> MakePath(LearnerMethod method, const PathSettings& settings) {
  if (const std::optional<SparsePolicyKind> kind = SparsePolicyOf(method)) {
    return MakeSparsePolicyPath(settings, *kind);
  }
  return UsesKernelPath(method) ? MakeKernelPath(settings) : MakeFeaturePath(settings);
}

double MeanSquare(const Eigen::MatrixXd& m) { return m.squaredNorm() / std::max<Eigen::Index>(1, m.size()); }

}  // namespace

bool FitsSparseGpPolicy(LearnerMethod m) { return SparsePolicyOf(m).has_value(); }

const char* LearnerMethodName(LearnerMethod m) {
  switch (m) {
    case LearnerMethod::kFeatures:
      return "rff";
    case LearnerMethod::kExact:
      return "exact";
    case LearnerMethod::kFeaturesExactDual:
      return "rff-exact-dual";
    case LearnerMethod::kSubsample:
      return "subsample";
    case LearnerMethod::kNystromDual:
      return "nystrom-dual";
    case LearnerMethod::kRbfGrid:
      return "rbf-grid";
    case LearnerMethod::kSpgp:
    case LearnerMethod::kPlv:
    case LearnerMethod::kSparseRegression:
      return SparsePolicyKindName(*SparsePolicyOf(m));
  }
  return "?";
}

absl::StatusOr<LearnerMethod> ParseLearnerMethod(std::string_view name) {
  std::vector<std::string> names;
  for (LearnerMethod m : kAllLearnerMethods) {
    if (name == LearnerMethodName(m)) return m;
    names.push_back(LearnerMethodName(m));
  }
  return absl::InvalidArgumentError(absl::StrCat("method '", std::string(name),
                                                 "' is not valid; valid: ",
                                                 absl::StrJoin(names, ", ")));
}

absl::Status CheckExactTransitions(const LearnerOptions& o, double transitions,
                                   std::string_view what) {
  const double n = std::round(o.method == LearnerMethod::kSubsample
                                  ? std::min<double>(transitions, o.subsample_transitions)
                                  : transitions);  // compared and printed
  if (!BuildsExactKernels(o.method) || o.max_exact_transitions <= 0 ||
      !(n > o.max_exact_transitions)) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrFormat(
      "%s: %.0f transitions, more than max_exact_transitions = %d: method = %s builds %.0f x %.0f "
      "kernel matrices (%.2g GB each) and factorises them, O(n^3) per update; use fewer "
      "roll-outs per window, the random-feature method (rff), or raise max_exact_transitions "
      "(0: no cap)",
      what, n, o.max_exact_transitions, LearnerMethodName(o.method), n, n, 8.0 * n * n / 1e9));
}

const char* TransitionModelName(TransitionModel m) {
  switch (m) {
    case TransitionModel::kEmbedding:
      return "embedding";
    case TransitionModel::kSamples:
      return "samples";
  }
  return "?";
}

const char* ValueCvCriterionName(ValueCvCriterion c) {
  switch (c) {
    case ValueCvCriterion::kSampledTdError:
      return "td";
    case ValueCvCriterion::kPredictedTdError:
      return "td-predicted";
    case ValueCvCriterion::kHeldOutDual:
      return "dual";
    case ValueCvCriterion::kMonteCarloReturn:
      return "returns";
    case ValueCvCriterion::kLstdTdError:
      return "lstd";
    case ValueCvCriterion::kAbsoluteTdError:
      return "td-abs";
  }
  return "?";
}

double LearnerOptions::LargestHalfActionRange() const {
  double half = 0.0;
  for (int a = 0; a < action_dim(); ++a) {
    half = std::max(half, 0.5 * (action_bounds.high(a) - action_bounds.low(a)));
  }
  return half;
}

double LearnerOptions::NarrowActionRangeFactor() const {
  const double half = LargestHalfActionRange();
  return std::clamp(half * half, 1e-300, 1.0);  // h^2 underflows below h = 1e-154
}

double LearnerOptions::PolicyNoiseFloor() const {
  if (min_policy_noise_variance > 0.0) return min_policy_noise_variance;
  return 1e-4 * NarrowActionRangeFactor();
}

int LearnerOptions::num_groups() const {
  if (bandwidth_groups.empty()) return state_dim;
  return *std::max_element(bandwidth_groups.begin(), bandwidth_groups.end()) + 1;
}

absl::Status LearnerOptions::Validate() const {
  if (state_dim < 1) {
    return absl::InvalidArgumentError(absl::StrCat("state_dim must be >= 1, got ", state_dim));
  }
  if (static_cast<int>(periodic.size()) != state_dim) {
    return absl::InvalidArgumentError(absl::StrCat("periodic: expected ", state_dim,
                                                   " flags (one per state dim), got ",
                                                   periodic.size()));
  }
  if (!bandwidth_groups.empty()) {
    if (static_cast<int>(bandwidth_groups.size()) != state_dim) {
      return absl::InvalidArgumentError(absl::StrCat("bandwidth_groups: expected ", state_dim,
                                                     " ids (one per state dim), got ",
                                                     bandwidth_groups.size()));
    }
    std::set<int> ids(bandwidth_groups.begin(), bandwidth_groups.end());
    const int g = *ids.rbegin() + 1;
    if (*ids.begin() < 0 || static_cast<int>(ids.size()) != g) {
      return absl::InvalidArgumentError(
          absl::StrCat("bandwidth_groups: ids must be 0..G-1 with every id used; got ",
                       ids.size(), " distinct ids with largest ", g - 1));
    }
  }
  RETURN_IF_ERROR(action_bounds.Validate("action_bounds"));
  if (!(gamma > 0.0 && gamma <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("gamma must be in (0, 1], got ", gamma));
  }
  if (!(epsilon > 0.0) || !std::isfinite(epsilon)) {
    return absl::InvalidArgumentError(
        absl::StrCat("epsilon (the KL bound) must be positive and finite, got ", epsilon));
  }
  if (!(alpha_l2 >= 0.0) || !std::isfinite(alpha_l2)) {
    return absl::InvalidArgumentError(absl::StrCat("alpha_l2 must be >= 0, got ", alpha_l2));
  }
  if (value_cv_folds < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("value_cv_folds must be >= 2, got ", value_cv_folds));
  }
  if (value_cv_scored_folds < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "value_cv_scored_folds must be >= 0 (0: all folds), got ", value_cv_scored_folds));
  }
  if (value_bandwidths_from_policy && !(optimize_policy && optimize_policy_bandwidths)) {
    return absl::InvalidArgumentError(
        "value_bandwidths_from_policy needs the policy's bandwidths searched "
        "(optimize_policy and optimize_policy_bandwidths)");
  }
  if (transition_model == TransitionModel::kSamples &&
      (value_cv == ValueCvCriterion::kPredictedTdError ||
       value_cv == ValueCvCriterion::kHeldOutDual)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "value_cv = ", ValueCvCriterionName(value_cv),
        " needs the embedding's prediction at held-out (s, a), which transition_model = "
        "samples does not have; use td, td-abs, returns or lstd"));
  }
  if (method == LearnerMethod::kSubsample && value_cv == ValueCvCriterion::kMonteCarloReturn) {
    return absl::InvalidArgumentError(
        "method = subsample keeps scattered transitions of each roll-out, whose rewards do not sum "
        "to the return value_cv = returns scores; use another criterion");
  }
  if (method == LearnerMethod::kSubsample && max_exact_transitions > 0 &&
      subsample_transitions > max_exact_transitions) {
    return absl::InvalidArgumentError(absl::StrCat(
        "subsample_transitions is ", subsample_transitions, " (reps-experiment: --features), more "
        "than max_exact_transitions = ", max_exact_transitions,
        ": method = subsample builds exact kernels on that many; lower it or raise the cap (0: no "
        "cap)"));
  }
  if ((DrawsWindowInducingInputs(method) || method == LearnerMethod::kRbfGrid) &&
      (value_feature_draw != FeatureDraw::kIid || embedding_feature_draw != FeatureDraw::kIid)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "method = ", LearnerMethodName(method),
        " has no random frequencies for V and the embedding "
        "(value_feature_draw / embedding_feature_draw must stay iid)"));
  }
  if (method == LearnerMethod::kRbfGrid) {
    if (!(grid_points >= 2 && grid_points <= 100)) {
      return absl::InvalidArgumentError(
          absl::StrCat("grid_points must be in [2, 100], got ", grid_points));
    }
    // The embedding's grid is the larger: grid_points^(state + action dims) centres.
    const int dims = state_dim + action_dim();
    const double centres = std::pow(static_cast<double>(grid_points), dims);
    if (centres > kMaxGridCentres) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "method = rbf-grid with grid_points = %d over %d state and %d action dims needs %.3g "
          "centres for the embedding's grid, more than %d: a fixed grid is for low-dimensional "
          "states (the paper's pendulum: 10 x 10 x 10); lower grid_points or use another method",
          grid_points, state_dim, action_dim(), centres, kMaxGridCentres));
    }
  }
  if (value_cv_by_transition && value_cv == ValueCvCriterion::kMonteCarloReturn) {
    return absl::InvalidArgumentError(
        "value_cv_by_transition needs whole roll-outs in each fold for value_cv = returns "
        "(the Monte-Carlo return to the reset); use folds by roll-out or another criterion");
  }
  if (update_value_basis_ratio != 0.0 &&
      !(update_value_basis_ratio > 0.0 && update_value_basis_ratio < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "update_value_basis_ratio must be 0 (off) or in (0, 1), got ", update_value_basis_ratio));
  }
  if (!(value_basis_ratio > 0.0 && value_basis_ratio < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("value_basis_ratio must be in (0, 1), got ", value_basis_ratio));
  }
  if (value_basis_components < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "value_basis_components must be >= 0 (0: no cap), got ", value_basis_components));
  }
  if (!(pca_min_ratio > 0.0 && pca_min_ratio < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pca_min_ratio must be in (0, 1), got ", pca_min_ratio));
  }
  if (std::find(std::begin(kAllLearnerMethods), std::end(kAllLearnerMethods), method) ==
      std::end(kAllLearnerMethods)) {
    std::vector<std::string> known;
    for (LearnerMethod m : kAllLearnerMethods) {
      known.push_back(absl::StrCat(static_cast<int>(m), ": ", LearnerMethodName(m)));
    }
    return absl::InvalidArgumentError(absl::StrCat(
        "method ", static_cast<int>(method), " is unknown (", absl::StrJoin(known, ", "), ")"));
  }
  if (method == LearnerMethod::kSubsample &&
      !(subsample_transitions >= 2 && subsample_transitions <= 100000)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "subsample_transitions must be in [2, 100000], got ", subsample_transitions));
  }
  if (max_exact_transitions < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_exact_transitions must be >= 0 (0: no cap), got ", max_exact_transitions));
  }
  if (method == LearnerMethod::kFeaturesExactDual && pca) {
    return absl::InvalidArgumentError(
        "method = rff-exact-dual needs pca off (its update would replace the PCA cut by "
        "update_value_basis_ratio's; not implemented)");
  }
  if (!UsesKernelPath(method)) {
    for (auto [value, name] : {std::pair{num_features_value, "num_features_value"},
                               std::pair{num_features_embedding, "num_features_embedding"},
                               std::pair{num_features_policy, "num_features_policy"}}) {
      if (value < 1 || value > 100000) {
        return absl::InvalidArgumentError(
            absl::StrCat(name, " must be in [1, 100000], got ", value));
      }
    }
    // V's map sees the state, the embedding's the state and the action.
    const int value_dims = TransformedDim(periodic);
    for (auto [draw, dims, name] :
         {std::tuple{value_feature_draw, value_dims, "value_feature_draw"},
          std::tuple{embedding_feature_draw, value_dims + action_dim(),
                     "embedding_feature_draw"}}) {
      if (draw != FeatureDraw::kIid && draw != FeatureDraw::kHaltonPaired) {
        return absl::InvalidArgumentError(
            absl::StrCat(name, " is ", static_cast<int>(draw), "; unknown (0: iid, 1: halton)"));
      }
      if (draw == FeatureDraw::kHaltonPaired) {
        RETURN_IF_ERROR(CheckHaltonDims(dims, absl::StrCat(name, " = halton: ")));
      }
    }
  }
  RETURN_IF_ERROR(CheckPositiveVector(hyper.value_bandwidths, num_groups(),
                                      "hyper.value_bandwidths"));
  RETURN_IF_ERROR(CheckPositiveVector(hyper.embedding_state_bandwidths, num_groups(),
                                      "hyper.embedding_state_bandwidths"));
  RETURN_IF_ERROR(CheckPositiveVector(hyper.policy_bandwidths, num_groups(),
                                      "hyper.policy_bandwidths"));
  RETURN_IF_ERROR(CheckPositiveVector(hyper.action_bandwidths, action_dim(),
                                      "hyper.action_bandwidths"));
  RETURN_IF_ERROR(CheckVariance(hyper.policy_ridge_factor, "hyper.policy_ridge_factor"));
  for (auto [value, name] : {std::pair{hyper.embedding_regularizer, "hyper.embedding_regularizer"},
                             std::pair{hyper.policy_prior_variance, "hyper.policy_prior_variance"},
                             std::pair{hyper.policy_noise_variance, "hyper.policy_noise_variance"}}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(absl::StrCat(name, " must be finite, got ", value));
    }
  }
  if (search_sweeps < 1 || search_sweeps > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("search_sweeps must be in [1, 10], got ", search_sweeps));
  }
  if (!(search_range > 1.0) || !std::isfinite(search_range)) {
    return absl::InvalidArgumentError(
        absl::StrCat("search_range must be > 1, got ", search_range));
  }
  if (!std::isfinite(max_action_bandwidth_half_ranges) || max_action_bandwidth_half_ranges < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_action_bandwidth_half_ranges must be finite and >= 0, got ",
        max_action_bandwidth_half_ranges));
  }
  if (!std::isfinite(max_policy_prior_half_ranges) || max_policy_prior_half_ranges < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_policy_prior_half_ranges must be finite and >= 0, got ",
                     max_policy_prior_half_ranges));
  }
  if (!std::isfinite(max_periodic_bandwidth) || max_periodic_bandwidth < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_periodic_bandwidth must be finite and >= 0, got ", max_periodic_bandwidth));
  }
  if (!(search_step_limit > 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("search_step_limit must be > 1, got ", search_step_limit));
  }
  if (policy_cv_folds < 0 || policy_cv_folds == 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "policy_cv_folds must be 0 (the method's own folds) or >= 2, got ", policy_cv_folds));
  }
  if (censored_policy_cv && policy_cv_weighted_noise) {
    return absl::InvalidArgumentError(
        "censored_policy_cv and policy_cv_weighted_noise are two different held-out policy "
        "losses; choose one");
  }
  if (!(min_policy_noise_variance >= 0.0) || !std::isfinite(min_policy_noise_variance)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "min_policy_noise_variance must be >= 0 (0: 1e-4 x min(1, half action range^2)), got ",
        min_policy_noise_variance));
  }
  return dual.Validate();
}

absl::StatusOr<Learner> Learner::Create(LearnerOptions options) {
  RETURN_IF_ERROR(options.Validate());
  if (options.bandwidth_groups.empty()) {
    for (int d = 0; d < options.state_dim; ++d) options.bandwidth_groups.push_back(d);
  }
  return Learner(std::move(options));
}

// Everything an update's searches and fits share: the window as transitions, the path, the
// hyper-parameters they start from, and this window's median distances.
struct Learner::Prepared {
  TransitionData data;
  std::unique_ptr<LearnerPath> path;
  PathSettings settings;
  HyperParameters h;
  std::vector<double> median_state;  // per bandwidth group
};

// The bounds of one update's searched values (Sec. 2.6): each value's global range around its
// scale (LearnerOptions::search_range), intersected with the per-update step limit around its
// warm-started value.
class Learner::SearchBounds {
 public:
  SearchBounds(const LearnerOptions& o, bool warm, const std::vector<double>& state_scale)
      : o_(o), warm_(warm), state_scale_(state_scale), periodic_group_(o.num_groups(), true) {
    for (int d = 0; d < o.state_dim; ++d) {
      if (!o.periodic[d]) periodic_group_[o.bandwidth_groups[d]] = false;
    }
  }

  SearchParameter Param(double* value, double lower, double upper) const {
    // The two can only miss each other when the range moved with the window
    // (value_range_from_window): then the range alone bounds this update.
    if (warm_ && *value / o_.search_step_limit <= upper &&
        *value * o_.search_step_limit >= lower) {
      lower = std::max(lower, *value / o_.search_step_limit);
      upper = std::min(upper, *value * o_.search_step_limit);
    }
    *value = std::clamp(*value, lower, upper);
    return SearchParameter{value, lower, upper};
  }

  std::vector<SearchParameter> Bandwidths(std::vector<double>& values,
                                          const std::vector<double>& scale) const {
    std::vector<SearchParameter> params;
    for (std::size_t i = 0; i < values.size(); ++i) {
      params.push_back(Param(&values[i], scale[i] / o_.search_range, scale[i] * o_.search_range));
    }
    return params;
  }

  // Lowers a searched value's upper bound to `cap` (its lower bound moved below the cap if the
  // range would be empty) and brings the value inside: the optional caps.
  void CapUpper(double cap, SearchParameter* p) const {
    p->upper = std::min(p->upper, cap);
    if (p->lower >= p->upper) p->lower = p->upper / o_.search_step_limit;
    *p->value = std::clamp(*p->value, p->lower, p->upper);
  }

  // State bandwidths per group around `scale` (default: the first window's medians), the
  // groups whose dims are all periodic capped at max_periodic_bandwidth.
  std::vector<SearchParameter> States(std::vector<double>& values,
                                      const std::vector<double>* scale = nullptr) const {
    std::vector<SearchParameter> params = Bandwidths(values, scale ? *scale : state_scale_);
    if (o_.max_periodic_bandwidth > 0.0) {
      for (std::size_t g = 0; g < periodic_group_.size(); ++g) {
        if (periodic_group_[g]) CapUpper(o_.max_periodic_bandwidth, &params[g]);
      }
    }
    return params;
  }

 private:
  const LearnerOptions& o_;
  const bool warm_;
  const std::vector<double>& state_scale_;
  std::vector<bool> periodic_group_;
};

absl::StatusOr<Learner::Prepared> Learner::Prepare(
    const std::vector<Rollout>& window,
    const std::function<absl::Status(const TransitionData&)>& check) {
  const LearnerOptions& o = options_;
  Prepared p;
  ASSIGN_OR_RETURN(p.data, FlattenWindow(window, o.state_dim, o.action_dim()));
  TransitionData& data = p.data;
  RETURN_IF_ERROR(CheckExactTransitions(o, data.size(), "window"));
  if (o.method == LearnerMethod::kSubsample && data.size() > o.subsample_transitions) {
    // A uniform subset without replacement, anew each update.
    Rng rng(DerivedSeed(o.seed, 1000 + static_cast<uint64_t>(updates_)));
    data = data.CompactSubset(RandomSubset(data.size(), o.subsample_transitions, rng));
  }
  if (!o.fit_policy_to_draws) data.policy_actions = data.actions;
  // The caller's checks come before anything that changes the learner (the first window's
  // scales, rbf-grid's grid): a refused window leaves it as it was.
  RETURN_IF_ERROR(check(data));
  PathSettings& ps = p.settings;
  ps.periodic = o.periodic;
  ps.groups = o.bandwidth_groups;
  ps.bounds = o.action_bounds;
  ps.gamma = o.gamma;
  ps.epsilon = o.epsilon;
  ps.alpha_l2 = o.alpha_l2;
  ps.value_basis_ratio = o.pca ? o.pca_min_ratio : o.value_basis_ratio;
  ps.value_basis_components = o.value_basis_components;
  ps.value_cv = o.value_cv;
  ps.transition_model = o.transition_model;
  ps.value_cv_folds = o.value_cv_folds;
  ps.value_cv_scored_folds = o.value_cv_scored_folds;
  ps.value_cv_by_transition = o.value_cv_by_transition;
  ps.censored_policy_cv = o.censored_policy_cv && o.fit_policy_to_draws;
  ps.policy_cv_weighted_noise = o.policy_cv_weighted_noise;
  ps.policy_cv_folds = o.policy_cv_folds;
  ps.num_features_value = o.num_features_value;
  ps.num_features_embedding = o.num_features_embedding;
  ps.num_features_policy = o.num_features_policy;
  ps.seed_value = DerivedSeed(o.seed, 1);
  ps.seed_embedding = DerivedSeed(o.seed, 2);
  ps.seed_policy = DerivedSeed(o.seed, 3);
  ps.draw_value = o.value_feature_draw;
  ps.draw_embedding = o.embedding_feature_draw;
  ps.dual = o.dual;
  if (DrawsWindowInducingInputs(o.method)) {
    // Inducing inputs drawn from this window, anew each update.
    Rng rng(DerivedSeed(o.seed, 2000 + static_cast<uint64_t>(updates_)));
    ps.value_inducing = TransitionData::Rows(
        data.all_states,
        RandomSubset(static_cast<int>(data.all_states.rows()), o.num_features_value, rng));
    ps.embedding_inducing = TransitionData::Rows(
        data.StateActions(), RandomSubset(data.size(), o.num_features_embedding, rng));
  }
  if (FitsSparseGpPolicy(o.method)) {
    // The policy's inducing inputs: states of this window's transitions, anew each update.
    Rng rng(DerivedSeed(o.seed, 3000 + static_cast<uint64_t>(updates_)));
    ps.policy_inducing = TransitionData::Rows(
        data.states, RandomSubset(data.size(), o.num_features_policy, rng));
  }
  if (o.method == LearnerMethod::kRbfGrid) {
    if (value_grid_.size() == 0 || embedding_grid_.size() == 0) {
      // Fixed at the first update: the circle for angles, this window's range for other state
      // dims, the bounds for actions. Both or neither.
      std::vector<double> low(o.state_dim), high(o.state_dim);
      for (int d = 0; d < o.state_dim; ++d) {
        low[d] = data.all_states.col(d).minCoeff();
        high[d] = data.all_states.col(d).maxCoeff();
      }
      absl::StatusOr<Eigen::MatrixXd> value_grid = RegularGrid(
          low, high, o.periodic, o.grid_points, LearnerOptions::kMaxGridCentres);
      std::vector<bool> periodic = o.periodic;
      for (int a = 0; a < o.action_dim(); ++a) {
        low.push_back(o.action_bounds.low[a]);
        high.push_back(o.action_bounds.high[a]);
        periodic.push_back(false);
      }
      absl::StatusOr<Eigen::MatrixXd> embedding_grid = RegularGrid(
          low, high, periodic, o.grid_points, LearnerOptions::kMaxGridCentres);
      for (const auto* grid : {&value_grid, &embedding_grid}) {
        if (!grid->ok()) {
          return absl::InvalidArgumentError(absl::StrCat(
              "method = rbf-grid, the grid over the first window's states (",
              grid == &value_grid ? "V's" : "the embedding's", "): ", grid->status().message()));
        }
      }
      value_grid_ = *std::move(value_grid);
      embedding_grid_ = *std::move(embedding_grid);
    }
    ps.value_inducing = value_grid_;
    ps.embedding_inducing = embedding_grid_;
  }
  p.path = MakePath(o.method, ps);

  // Hyper-parameters: fixed values from the options; searched ones start from the previous
  // update's choice, else from the options, else from the data (median heuristic, moments).
  p.h = o.hyper;
  HyperParameters& h = p.h;
  if (last_hyper_) {
    if (o.optimize_value_bandwidths) h.value_bandwidths = last_hyper_->value_bandwidths;
    if (o.value_bandwidths_from_policy) h.value_bandwidths = last_hyper_->policy_bandwidths;
    if (o.optimize_embedding) {
      h.embedding_state_bandwidths = last_hyper_->embedding_state_bandwidths;
      h.action_bandwidths = last_hyper_->action_bandwidths;
      h.embedding_regularizer = last_hyper_->embedding_regularizer;
    }
    if (o.optimize_policy) {
      h.policy_bandwidths = last_hyper_->policy_bandwidths;
      h.policy_prior_variance = last_hyper_->policy_prior_variance;
      h.policy_noise_variance = last_hyper_->policy_noise_variance;
      h.policy_ridge_factor = last_hyper_->policy_ridge_factor;
    }
  }
  const int groups = o.num_groups();
  std::vector<double>& median_state = p.median_state;
  median_state.resize(groups);
  for (int g = 0; g < groups; ++g) {
    std::vector<int> dims;
    for (int d = 0; d < o.state_dim; ++d) {
      if (o.bandwidth_groups[d] == g) dims.push_back(d);
    }
    median_state[g] = MedianBandwidth(data.all_states, dims, o.periodic);
  }
  std::vector<double> median_action(o.action_dim());
  for (int a = 0; a < o.action_dim(); ++a) {
    median_action[a] = MedianBandwidth(data.actions, {a}, std::vector<bool>(o.action_dim(), false));
  }
  const double action_scale =
      std::max(MeanSquare(data.policy_actions), 1e-8 * o.NarrowActionRangeFactor());
  if (state_scale_.empty()) {
    state_scale_ = median_state;
    action_scale_ = median_action;
    action_power_ = action_scale;
  }
  if (h.value_bandwidths.empty()) h.value_bandwidths = median_state;
  if (h.policy_bandwidths.empty()) h.policy_bandwidths = h.value_bandwidths;
  if (!o.separate_embedding_state_bandwidths) {
    h.embedding_state_bandwidths.clear();  // tied to V's
  } else if (h.embedding_state_bandwidths.empty()) {
    h.embedding_state_bandwidths = h.value_bandwidths;
  }
  if (h.action_bandwidths.empty()) h.action_bandwidths = median_action;
  if (h.embedding_regularizer <= 0) h.embedding_regularizer = 0.1;
  if (h.policy_prior_variance <= 0) h.policy_prior_variance = action_scale;
  if (h.policy_noise_variance <= 0) h.policy_noise_variance = action_scale;
  h.policy_noise_variance = std::max(h.policy_noise_variance, o.PolicyNoiseFloor());

  return p;
}

absl::Status Learner::SearchAndFitPolicy(const LearnerPath& path, const TransitionData& data,
                                         const SearchBounds& bounds,
                                         const Eigen::VectorXd& weights, HyperParameters* h,
                                         UpdateResult* result) const {
  const LearnerOptions& o = options_;
  UpdateDiagnostics& diag = result->diagnostics;
  // Sec. 2.6 (3): policy bandwidths, prior and noise by the weighted predictive likelihood,
  // one fold per roll-out (the sparse GP policies: two; policy_cv_folds sets another count).
  auto t0 = Clock::now();
  if (o.optimize_policy) {
    std::vector<SearchParameter> params;
    if (o.optimize_policy_bandwidths) params = bounds.States(h->policy_bandwidths);
    const double r2 = o.search_range * o.search_range;
    params.push_back(
        bounds.Param(&h->policy_prior_variance, action_power_ / r2, action_power_ * r2));
    if (o.max_policy_prior_half_ranges > 0.0) {
      const double half = o.LargestHalfActionRange();
      const double cap = o.max_policy_prior_half_ranges * o.max_policy_prior_half_ranges;
      bounds.CapUpper(cap * half * half, &params.back());
    }
    const double floor = o.PolicyNoiseFloor();
    params.push_back(bounds.Param(&h->policy_noise_variance, floor,
                                  std::max(action_power_ * r2, 2 * floor)));
    // The regression-based sparse GP's l_2 (Sec. 2.7's "additional regularization parameter"),
    // as a multiple of l / prior variance. The CV prefers well below 1 (pendulum: medians
    // 0.03-0.07, a fifth of the updates at 3^-4 when that was the floor), so the range reaches
    // further down than up.
    if (o.method == LearnerMethod::kSparseRegression) {
      params.push_back(bounds.Param(&h->policy_ridge_factor, 1.0 / (r2 * r2 * r2 * r2), r2 * r2));
    }
    SearchOptions so;
    so.sweeps = o.search_sweeps;
    const std::unique_ptr<CvCache> cache = path.NewCache();
    diag.search_evaluations += CoordinateSearch(
        [&] { return path.PolicyCvLoss(data, weights, *h, cache.get()); }, params, so);
  }
  diag.seconds.search_policy = Seconds(t0);
  t0 = Clock::now();
  ASSIGN_OR_RETURN(FittedPolicy fitted, path.FitPolicy(data, weights, *h));
  if (o.policy_noise_in_sample && o.optimize_policy) {  // a hand-set noise stays
    const double noise = std::max(
        WeightedResidualVariance(*fitted.policy, data.states, data.policy_actions,
                                 NormalizePolicyWeights(weights)),
        o.PolicyNoiseFloor());
    const double factor = noise / h->policy_noise_variance;
    h->policy_noise_variance = noise;
    h->policy_prior_variance *= factor;  // the same ratio, so the same mean
    ASSIGN_OR_RETURN(fitted, path.FitPolicy(data, weights, *h));
  }
  diag.seconds.policy = Seconds(t0);
  result->policy = std::move(fitted.policy);
  result->feature_policy = std::move(fitted.feature_policy);
  return absl::OkStatus();
}

absl::StatusOr<UpdateResult> Learner::Update(const std::vector<Rollout>& window) {
  const auto start = Clock::now();
  const LearnerOptions& o = options_;
  const bool embedding_search =
      o.optimize_embedding && o.transition_model == TransitionModel::kEmbedding;
  const bool searching = embedding_search || o.optimize_value_bandwidths || o.optimize_policy;
  ASSIGN_OR_RETURN(Prepared p, Prepare(window, [&](const TransitionData& d) {
                     if (searching && d.num_rollouts < 2) {
                       return absl::InvalidArgumentError(absl::StrCat(
                           "window: ", d.num_rollouts,
                           " roll-out; the cross-validation searches of Sec. 2.6 "
                           "(optimize_embedding, optimize_value_bandwidths, optimize_policy) "
                           "need at least two"));
                     }
                     return absl::OkStatus();
                   }));
  const TransitionData& data = p.data;
  const LearnerPath* path = p.path.get();
  HyperParameters& h = p.h;
  const std::vector<double>& median_state = p.median_state;

  UpdateResult result;
  UpdateDiagnostics& diag = result.diagnostics;
  diag.num_rollouts = data.num_rollouts;
  diag.num_transitions = data.size();
  diag.mean_reward = data.rewards.mean();

  SearchOptions so;
  so.sweeps = o.search_sweeps;
  const SearchBounds bounds(o, last_hyper_.has_value(), state_scale_);

  // Sec. 2.6 (1): l_C and the action bandwidths by two-fold CV of the embedding error.
  auto t0 = Clock::now();
  // (The sample-based model has no embedding to tune.)
  if (embedding_search) {
    std::vector<SearchParameter> params = bounds.Bandwidths(h.action_bandwidths, action_scale_);
    if (o.max_action_bandwidth_half_ranges > 0.0) {
      for (int a = 0; a < o.action_dim(); ++a) {
        bounds.CapUpper(o.max_action_bandwidth_half_ranges * 0.5 *
                            (o.action_bounds.high(a) - o.action_bounds.low(a)),
                        &params[a]);
      }
    }
    if (o.separate_embedding_state_bandwidths) {
      const std::vector<SearchParameter> state = bounds.States(h.embedding_state_bandwidths);
      params.insert(params.end(), state.begin(), state.end());
    }
    params.push_back(bounds.Param(&h.embedding_regularizer, 1e-6, 1e3));
    const std::unique_ptr<CvCache> cache = path->NewCache();
    diag.search_evaluations += CoordinateSearch(
        [&] { return path->EmbeddingCvError(data, h, cache.get()); }, params, so);
  }
  diag.seconds.search_embedding = Seconds(t0);
  // Sec. 2.6 (2): the state bandwidths of V by two-fold (value_cv_folds) CV of the mean
  // squared TD error.
  t0 = Clock::now();
  const bool search_value =
      o.optimize_value_bandwidths && !(o.value_bandwidths_from_policy && last_hyper_);
  // value_range_from_window: V's range around this window's medians, not the first window's.
  const std::vector<double>* value_scale = o.value_range_from_window ? &median_state : nullptr;
  if (search_value && !o.value_bandwidth_common_scale) {
    diag.search_evaluations += CoordinateSearch(
        [&] { return path->TdCvError(data, h); },
        bounds.States(h.value_bandwidths, value_scale), so);
  } else if (search_value) {
    // One factor on the (range-clamped) start values, within every group's range.
    const std::vector<SearchParameter> groups_params =
        bounds.States(h.value_bandwidths, value_scale);
    const std::vector<double> base = h.value_bandwidths;
    double scale = 1.0, lower = 0.0, upper = std::numeric_limits<double>::infinity();
    for (std::size_t g = 0; g < base.size(); ++g) {
      lower = std::max(lower, groups_params[g].lower / base[g]);
      upper = std::min(upper, groups_params[g].upper / base[g]);
    }
    auto apply = [&] {
      for (std::size_t g = 0; g < base.size(); ++g) h.value_bandwidths[g] = base[g] * scale;
    };
    if (lower < upper) {
      diag.search_evaluations += CoordinateSearch(
          [&] {
            apply();
            return path->TdCvError(data, h);
          },
          {SearchParameter{&scale, lower, upper}}, so);
      apply();
    }
  }
  diag.seconds.search_value = Seconds(t0);

  // The iteration itself: design (features + embedding), dual, weights.
  t0 = Clock::now();
  // update_value_basis_ratio: the same path with a finer V basis for the update's own dual.
  std::unique_ptr<LearnerPath> update_path;
  // kFeaturesExactDual: the exact kernels' path for it, with that basis when set (pca refused).
  PathSettings us = p.settings;
  if (o.update_value_basis_ratio > 0.0) us.value_basis_ratio = o.update_value_basis_ratio;
  if (o.method == LearnerMethod::kFeaturesExactDual) {
    update_path = MakeKernelPath(us);
  } else if (o.update_value_basis_ratio > 0.0 && !o.pca) {
    update_path = MakePath(o.method, us);
  }
  ASSIGN_OR_RETURN(Design design,
                   (update_path ? update_path.get() : path)->BuildDesign(data, h));
  diag.seconds.embedding = Seconds(t0);
  diag.dual_dimension = static_cast<int>(design.design.cols());
  t0 = Clock::now();
  diag.dual = MinimizeDual(data.rewards, design.design, o.epsilon, o.alpha_l2, o.dual, last_eta_);
  if (!diag.dual.feasible && update_path) {
    // The finer basis asks more of the weights than the KL bound allows: the search's cut.
    ASSIGN_OR_RETURN(design, path->BuildDesign(data, h));
    diag.update_basis_fallback = true;
    diag.dual_dimension = static_cast<int>(design.design.cols());
    diag.dual = MinimizeDual(data.rewards, design.design, o.epsilon, o.alpha_l2, o.dual, last_eta_);
  }
  diag.seconds.dual = Seconds(t0);
  if (diag.dual.feasible) last_eta_ = diag.dual.eta;

  if (diag.dual.feasible) {
    result.weights = SoftmaxWeights(diag.dual.delta, diag.dual.eta) * static_cast<double>(data.size());
    RETURN_IF_ERROR(SearchAndFitPolicy(*path, data, bounds, result.weights, &h, &result));
  }
  diag.seconds.hyperparameters =
      diag.seconds.search_embedding + diag.seconds.search_value + diag.seconds.search_policy;
  if (o.transition_model == TransitionModel::kSamples) {
    // No embedding: report none rather than values nothing used.
    h.embedding_state_bandwidths.clear();
    h.action_bandwidths.clear();
    h.embedding_regularizer = 0.0;
  }
  diag.hyper = h;
  last_hyper_ = h;
  ++updates_;
  diag.seconds.total = Seconds(start);
  return result;
}

absl::StatusOr<UpdateResult> Learner::FitPolicy(const std::vector<Rollout>& window,
                                                const Eigen::VectorXd& weights) {
  const auto start = Clock::now();
  const LearnerOptions& o = options_;
  if (o.method == LearnerMethod::kSubsample) {
    return absl::InvalidArgumentError(
        "FitPolicy: method = subsample fits on a subset of the window, so per-transition "
        "weights of the window do not apply");
  }
  // The weights are scaled by their largest before they are summed, so that the sum cannot
  // overflow (checked below: all finite and >= 0, so this is the largest magnitude).
  const double largest = weights.size() > 0 ? weights.maxCoeff() : 0.0;
  ASSIGN_OR_RETURN(Prepared p, Prepare(window, [&](const TransitionData& d) {
                     if (o.optimize_policy && d.num_rollouts < 2) {
                       return absl::InvalidArgumentError(absl::StrCat(
                           "window: ", d.num_rollouts,
                           " roll-out; the policy's cross-validation search (optimize_policy) "
                           "needs at least two"));
                     }
                     if (weights.size() != d.size()) {
                       return absl::InvalidArgumentError(
                           absl::StrCat("weights: ", weights.size(), " values for a window of ",
                                        d.size(), " transitions"));
                     }
                     return CheckPolicyWeights(weights, "weights:");
                   }));
  UpdateResult result;
  const Eigen::VectorXd scaled = weights / largest;
  result.weights = scaled * (static_cast<double>(scaled.size()) / scaled.sum());
  UpdateDiagnostics& diag = result.diagnostics;
  diag.num_rollouts = p.data.num_rollouts;
  diag.num_transitions = p.data.size();
  diag.mean_reward = p.data.rewards.mean();
  // The previous FitPolicy's policy values are this one's warm start (Update's are not).
  if (last_fit_hyper_ && o.optimize_policy) {
    p.h.policy_bandwidths = last_fit_hyper_->policy_bandwidths;
    p.h.policy_prior_variance = last_fit_hyper_->policy_prior_variance;
    p.h.policy_noise_variance = last_fit_hyper_->policy_noise_variance;
    p.h.policy_ridge_factor = last_fit_hyper_->policy_ridge_factor;
  }
  // Warm (the step limit applies) after an earlier FitPolicy, or, as in Update, after an
  // update whose values it starts from.
  const bool warm = last_fit_hyper_.has_value() || (last_hyper_.has_value() && o.optimize_policy);
  const SearchBounds bounds(o, warm, state_scale_);
  RETURN_IF_ERROR(SearchAndFitPolicy(*p.path, p.data, bounds, result.weights, &p.h, &result));
  diag.seconds.hyperparameters = diag.seconds.search_policy;
  diag.hyper = p.h;
  last_fit_hyper_ = p.h;
  diag.seconds.total = Seconds(start);
  return result;
}

}  // namespace reps
