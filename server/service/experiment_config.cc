#include "server/service/experiment_config.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <tuple>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/rpc/convert.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/rollout.h"
#include "client/runtime/status_macros.h"
#include "google/protobuf/io/tokenizer.h"
#include "google/protobuf/text_format.h"

namespace reps {
namespace {

absl::Status Invalid(const std::string& message) { return absl::InvalidArgumentError(message); }

bool Finite(double x) { return std::isfinite(x); }

// The learner's method for a config's (METHOD_UNSPECIFIED filled in or not: the features).
LearnerMethod ToLearnerMethod(v1::Method m) {
  return m == v1::METHOD_EXACT                ? LearnerMethod::kExact
         : m == v1::METHOD_FEATURES_EXACT_DUAL ? LearnerMethod::kFeaturesExactDual
                                               : LearnerMethod::kFeatures;
}

class TextErrors : public google::protobuf::io::ErrorCollector {
 public:
  explicit TextErrors(std::string source) : source_(std::move(source)) {}
  void AddError(int line, google::protobuf::io::ColumnNumber column,
                const std::string& message) override {
    errors_.push_back(absl::StrCat(source_, ":", line + 1, ":", column + 1, ": ", message));
  }
  void AddWarning(int line, google::protobuf::io::ColumnNumber column,
                  const std::string& message) override {
    AddError(line, column, message);
  }
  std::string Joined() const { return absl::StrJoin(errors_, "; "); }

 private:
  std::string source_;
  std::vector<std::string> errors_;
};

absl::Status ValidateLayout(const v1::ExperimentConfig& c) {
  const v1::ObservationLayout& o = c.observation();
  if (o.dim() < 1 || o.dim() > static_cast<uint32_t>(kMaxObservationDim)) {
    return Invalid(absl::StrCat("observation.dim is ", o.dim(), "; expected 1..",
                                kMaxObservationDim));
  }
  std::set<uint32_t> seen;
  for (int i = 0; i < o.periodic_dims_size(); ++i) {
    const uint32_t d = o.periodic_dims(i);
    if (d >= o.dim()) {
      return Invalid(absl::StrCat("observation.periodic_dims[", i, "] is ", d,
                                  "; expected an index < observation.dim = ", o.dim()));
    }
    if (!seen.insert(d).second) {
      return Invalid(absl::StrCat("observation.periodic_dims[", i, "] repeats dim ", d));
    }
  }
  if (o.bandwidth_group_size() > 0 && o.group_sizes_size() > 0) {
    return Invalid(
        "observation: give bandwidth_group (per dim) or group_sizes (runs), not both");
  }
  int groups = static_cast<int>(o.dim());
  if (o.bandwidth_group_size() > 0) {
    if (o.bandwidth_group_size() != static_cast<int>(o.dim())) {
      return Invalid(absl::StrCat("observation.bandwidth_group has ", o.bandwidth_group_size(),
                                  " entries; expected one per dim (observation.dim = ", o.dim(),
                                  ")"));
    }
    uint32_t max_id = 0;
    std::set<uint32_t> ids;
    for (uint32_t g : o.bandwidth_group()) {
      ids.insert(g);
      max_id = std::max(max_id, g);
    }
    if (ids.size() != max_id + 1) {
      return Invalid(absl::StrCat("observation.bandwidth_group uses ", ids.size(),
                                  " distinct ids but the largest is ", max_id,
                                  "; ids must be exactly 0..G-1"));
    }
    groups = static_cast<int>(ids.size());
  } else if (o.group_sizes_size() > 0) {
    uint64_t total = 0;
    for (int i = 0; i < o.group_sizes_size(); ++i) {
      if (o.group_sizes(i) < 1) {
        return Invalid(absl::StrCat("observation.group_sizes[", i, "] is 0; expected >= 1"));
      }
      total += o.group_sizes(i);
    }
    if (total != o.dim()) {
      return Invalid(absl::StrCat("observation.group_sizes sum to ", total,
                                  "; expected observation.dim = ", o.dim()));
    }
    groups = o.group_sizes_size();
  }
  if (o.group_names_size() > 0 && o.group_names_size() != groups) {
    return Invalid(absl::StrCat("observation.group_names has ", o.group_names_size(),
                                " entries; expected one per bandwidth group (", groups, ")"));
  }
  return absl::OkStatus();
}

absl::Status ValidateBoundsProto(const v1::ActionBounds& b) {
  if (b.low_size() < 1 || b.low_size() > kMaxActionDim) {
    return Invalid(absl::StrCat("action_bounds.low has ", b.low_size(),
                                " entries; expected 1..", kMaxActionDim, " (one per action dim)"));
  }
  if (b.high_size() != b.low_size()) {
    return Invalid(absl::StrCat("action_bounds.high has ", b.high_size(),
                                " entries; expected ", b.low_size(), " (as many as low)"));
  }
  for (int i = 0; i < b.low_size(); ++i) {
    if (!Finite(b.low(i)) || !Finite(b.high(i)) || !(b.low(i) < b.high(i))) {
      return Invalid(absl::StrCat("action_bounds[", i, "] is [", b.low(i), ", ", b.high(i),
                                  "]; expected finite low < high"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidatePositiveList(const google::protobuf::RepeatedField<double>& v, int expected,
                                  const char* field, const char* per) {
  if (v.size() != 0 && v.size() != expected) {
    return Invalid(absl::StrCat(field, " has ", v.size(), " entries; expected 0 or ", expected,
                                " (one per ", per, ")"));
  }
  for (int i = 0; i < v.size(); ++i) {
    if (!Finite(v[i])) {
      return Invalid(absl::StrCat(field, "[", i, "] is ", v[i], "; expected a finite value"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateHyper(const v1::ExperimentConfig& c) {
  const v1::HyperParameterSettings& h = c.hyper();
  const int groups = NumBandwidthGroups(c);
  const int actions = c.action_bounds().low_size();
  RETURN_IF_ERROR(
      ValidatePositiveList(h.value_bandwidths(), groups, "hyper.value_bandwidths", "bandwidth group"));
  RETURN_IF_ERROR(
      ValidatePositiveList(h.action_bandwidths(), actions, "hyper.action_bandwidths", "action dim"));
  RETURN_IF_ERROR(ValidatePositiveList(h.policy_bandwidths(), groups, "hyper.policy_bandwidths",
                                       "bandwidth group"));
  const std::pair<const char*, double> scalars[] = {
      {"hyper.embedding_regularizer", h.embedding_regularizer()},
      {"hyper.policy_prior_variance", h.policy_prior_variance()},
      {"hyper.policy_noise_variance", h.policy_noise_variance()}};
  for (const auto& [field, value] : scalars) {
    if (!Finite(value)) return Invalid(absl::StrCat(field, " is ", value, "; expected finite"));
  }
  // A search that is switched off needs its values: the median heuristic then still applies to
  // unset entries, which is allowed, but fixed bandwidths must be positive where given.
  if (!h.optimize_value_bandwidths()) {
    for (int i = 0; i < h.value_bandwidths_size(); ++i) {
      if (!(h.value_bandwidths(i) > 0)) {
        return Invalid(absl::StrCat("hyper.value_bandwidths[", i, "] is ", h.value_bandwidths(i),
                                    "; a fixed bandwidth (optimize_value_bandwidths: false) must "
                                    "be > 0"));
      }
    }
  }
  if (h.search_sweeps() < 1 || h.search_sweeps() > 10) {  // the learner's range (before, 1..100)
    return Invalid(absl::StrCat("hyper.search_sweeps is ", h.search_sweeps(), "; expected 1..10"));
  }
  if (h.value_cv_folds() < 2 || h.value_cv_folds() > 100) {
    return Invalid(absl::StrCat("hyper.value_cv_folds is ", h.value_cv_folds(),
                                "; expected 2..100 (0: the learner's default)"));
  }
  if (h.value_cv_scored_folds() > 100) {
    return Invalid(absl::StrCat("hyper.value_cv_scored_folds is ", h.value_cv_scored_folds(),
                                "; expected 0..100 (0: all folds)"));
  }
  if (h.has_search_range() && !(h.search_range() > 1.0 && h.search_range() <= 1000.0)) {
    return Invalid(absl::StrCat("hyper.search_range is ", h.search_range(),
                                "; expected > 1 and <= 1000 (unset: the learner's default)"));
  }
  return absl::OkStatus();
}

}  // namespace

v1::ExperimentConfig WithDefaults(v1::ExperimentConfig c) {
  if (c.method() == v1::METHOD_UNSPECIFIED) c.set_method(v1::METHOD_FOURIER_FEATURES);
  if (c.transition_model() == v1::TRANSITION_MODEL_UNSPECIFIED) {
    c.set_transition_model(v1::TRANSITION_MODEL_EMBEDDING);
  }
  v1::FeatureCounts* f = c.mutable_features();
  if (f->value() == 0) f->set_value(kDefaultNumFeatures);
  if (f->embedding() == 0) f->set_embedding(kDefaultNumFeatures);
  if (f->policy() == 0) f->set_policy(kDefaultNumFeatures);
  if (f->value_draw() == v1::FEATURE_DRAW_UNSPECIFIED) f->set_value_draw(v1::FEATURE_DRAW_IID);
  if (f->embedding_draw() == v1::FEATURE_DRAW_UNSPECIFIED) {
    f->set_embedding_draw(v1::FEATURE_DRAW_IID);
  }
  v1::HyperParameterSettings* h = c.mutable_hyper();
  if (!h->has_optimize_embedding()) h->set_optimize_embedding(true);
  if (!h->has_optimize_value_bandwidths()) h->set_optimize_value_bandwidths(true);
  if (!h->has_optimize_policy()) h->set_optimize_policy(true);
  const LearnerOptions learner_defaults;
  if (h->search_sweeps() == 0) h->set_search_sweeps(static_cast<uint32_t>(learner_defaults.search_sweeps));
  if (h->value_cv_folds() == 0) {
    h->set_value_cv_folds(static_cast<uint32_t>(learner_defaults.value_cv_folds));
  }
  if (!h->has_value_cv_scored_folds()) {
    h->set_value_cv_scored_folds(static_cast<uint32_t>(learner_defaults.value_cv_scored_folds));
  }
  if (!h->has_search_range()) h->set_search_range(learner_defaults.search_range);
  if (!h->has_policy_noise_in_sample()) {
    h->set_policy_noise_in_sample(learner_defaults.policy_noise_in_sample);
  }
  if (!h->has_value_range_from_window()) {
    h->set_value_range_from_window(learner_defaults.value_range_from_window);
  }
  if (c.pca().min_ratio() == 0) c.mutable_pca()->set_min_ratio(learner_defaults.pca_min_ratio);
  if (c.value_basis_ratio() == 0) c.set_value_basis_ratio(learner_defaults.value_basis_ratio);
  if (!c.has_update_value_basis_ratio()) {
    c.set_update_value_basis_ratio(learner_defaults.update_value_basis_ratio);
  }
  if (!c.has_max_policy_prior_half_ranges()) {
    c.set_max_policy_prior_half_ranges(learner_defaults.max_policy_prior_half_ranges);
  }
  if (!c.has_max_exact_transitions()) {
    c.set_max_exact_transitions(static_cast<uint32_t>(learner_defaults.max_exact_transitions));
  }
  if (c.window_rollouts() == 0) c.set_window_rollouts(kDefaultWindowRollouts);
  if (c.rollouts_per_update() == 0) c.set_rollouts_per_update(kDefaultRolloutsPerUpdate);
  if (c.initial_rollouts() == 0) c.set_initial_rollouts(kDefaultInitialRollouts);
  if (c.max_rollout_steps() == 0) c.set_max_rollout_steps(kDefaultMaxRolloutSteps);
  return c;
}

absl::Status ValidateExperimentConfig(const v1::ExperimentConfig& raw) {
  const v1::ExperimentConfig c = WithDefaults(raw);
  RETURN_IF_ERROR(ValidateExperimentName(c.name(), "name"));
  if (c.description().size() > 4096) {
    return Invalid(absl::StrCat("description has ", c.description().size(),
                                " characters; expected at most 4096"));
  }
  RETURN_IF_ERROR(ValidateLayout(c));
  RETURN_IF_ERROR(ValidateBoundsProto(c.action_bounds()));
  if (!(c.gamma() > 0.0 && c.gamma() <= 1.0)) {
    return Invalid(absl::StrCat("gamma is ", c.gamma(), "; expected a value in (0, 1]"));
  }
  if (!(c.epsilon() > 0.0) || !Finite(c.epsilon())) {
    return Invalid(absl::StrCat("epsilon is ", c.epsilon(), "; expected a finite value > 0"));
  }
  if (!(c.l2() >= 0.0) || !Finite(c.l2())) {
    return Invalid(absl::StrCat("l2 is ", c.l2(), "; expected a finite value >= 0"));
  }
  if (!v1::Method_IsValid(c.method())) {
    return Invalid(absl::StrCat("method is ", static_cast<int>(c.method()), "; unknown"));
  }
  if (!v1::TransitionModel_IsValid(c.transition_model())) {
    return Invalid(absl::StrCat("transition_model is ", static_cast<int>(c.transition_model()),
                                "; unknown (1: embedding, 2: samples)"));
  }
  const std::pair<const char*, uint32_t> counts[] = {{"features.value", c.features().value()},
                                                     {"features.embedding", c.features().embedding()},
                                                     {"features.policy", c.features().policy()}};
  for (const auto& [field, n] : counts) {
    if (n < 1 || n > static_cast<uint32_t>(kMaxNumFeatures)) {
      return Invalid(absl::StrCat(field, " is ", n, "; expected 1..", kMaxNumFeatures));
    }
  }
  // V's map sees the observation, the embedding's also the action; two dims per periodic one.
  const int value_dims =
      static_cast<int>(c.observation().dim()) + c.observation().periodic_dims_size();
  const std::tuple<const char*, v1::FeatureDraw, int> draws[] = {
      {"features.value_draw", c.features().value_draw(), value_dims},
      {"features.embedding_draw", c.features().embedding_draw(),
       value_dims + c.action_bounds().low_size()}};
  for (const auto& [field, draw, dims] : draws) {
    if (!v1::FeatureDraw_IsValid(draw)) {
      return Invalid(absl::StrCat(field, " is ", static_cast<int>(draw),
                                  "; unknown (1: iid, 2: halton paired)"));
    }
    if (draw == v1::FEATURE_DRAW_HALTON_PAIRED && dims > kMaxHaltonDims) {
      return Invalid(absl::StrCat(field, " is FEATURE_DRAW_HALTON_PAIRED, which needs at most ",
                                  kMaxHaltonDims, " transformed input dims; this map has ", dims,
                                  " (one per non-periodic dim, two per periodic dim)"));
    }
  }
  RETURN_IF_ERROR(ValidateHyper(c));
  if (c.method() == v1::METHOD_FEATURES_EXACT_DUAL && c.pca().enabled()) {
    return Invalid(
        "method is METHOD_FEATURES_EXACT_DUAL, which needs pca.enabled false (not implemented "
        "with the PCA projection)");
  }
  if (!(c.pca().min_ratio() > 0.0 && c.pca().min_ratio() < 1.0)) {  // the learner's (0, 1)
    return Invalid(absl::StrCat("pca.min_ratio is ", c.pca().min_ratio(),
                                "; expected a value in (0, 1) (0: the default, 0.05)"));
  }

  if (!(c.value_basis_ratio() > 0.0 && c.value_basis_ratio() < 1.0)) {
    return Invalid(absl::StrCat("value_basis_ratio is ", c.value_basis_ratio(),
                                "; expected a value in (0, 1)"));
  }
  if (c.update_value_basis_ratio() != 0.0 &&
      !(c.update_value_basis_ratio() > 0.0 && c.update_value_basis_ratio() < 1.0)) {
    return Invalid(absl::StrCat("update_value_basis_ratio is ", c.update_value_basis_ratio(),
                                "; expected 0 (off) or a value in (0, 1)"));
  }
  if (!(c.max_policy_prior_half_ranges() >= 0.0) || !Finite(c.max_policy_prior_half_ranges())) {
    return Invalid(absl::StrCat("max_policy_prior_half_ranges is ",
                                c.max_policy_prior_half_ranges(),
                                "; expected 0 (no cap) or a finite value > 0"));
  }
  if (c.window_rollouts() < 2 || c.window_rollouts() > static_cast<uint32_t>(kMaxWindowRollouts)) {
    return Invalid(absl::StrCat("window_rollouts is ", c.window_rollouts(), "; expected 2..",
                                kMaxWindowRollouts));
  }
  if (c.rollouts_per_update() < 1 || c.rollouts_per_update() > c.window_rollouts()) {
    return Invalid(absl::StrCat("rollouts_per_update is ", c.rollouts_per_update(),
                                "; expected 1..window_rollouts (", c.window_rollouts(), ")"));
  }
  if (c.initial_rollouts() < 2 || c.initial_rollouts() > static_cast<uint32_t>(kMaxWindowRollouts)) {
    return Invalid(absl::StrCat("initial_rollouts is ", c.initial_rollouts(), "; expected 2..",
                                kMaxWindowRollouts, " (cross-validation needs two roll-outs)"));
  }
  if (!(c.exploration_std() > 0.0) || !Finite(c.exploration_std())) {
    return Invalid(absl::StrCat("exploration_std is ", c.exploration_std(),
                                "; expected a finite value > 0 (required)"));
  }
  // Its square is the exploratory policy's variance (before, 1e300 or 1e-300 failed at creation
  // with "GaussianPolicy.noise_variance must be positive and finite").
  RETURN_IF_ERROR(CheckNoiseStd("exploration_std", c.exploration_std()));
  if (c.max_rollout_steps() > static_cast<uint32_t>(kMaxRolloutStepsLimit)) {
    return Invalid(absl::StrCat("max_rollout_steps is ", c.max_rollout_steps(), "; expected <= ",
                                kMaxRolloutStepsLimit));
  }
  if (c.exploration_hold_steps() > c.max_rollout_steps()) {
    return Invalid(absl::StrCat("exploration_hold_steps is ", c.exploration_hold_steps(),
                                "; expected <= max_rollout_steps (", c.max_rollout_steps(),
                                "; 0 or 1: white noise)"));
  }
  if (c.fixed_rollout_steps() > c.max_rollout_steps()) {
    return Invalid(absl::StrCat("fixed_rollout_steps is ", c.fixed_rollout_steps(),
                                "; expected <= max_rollout_steps (", c.max_rollout_steps(), ")"));
  }
  if (c.fixed_rollout_steps() == 0 && c.gamma() >= 1.0) {
    return Invalid("gamma is 1 but fixed_rollout_steps is 0: random resets need gamma < 1");
  }
  if (c.max_exact_transitions() > static_cast<uint32_t>(std::numeric_limits<int>::max())) {
    return Invalid(absl::StrCat("max_exact_transitions is ", c.max_exact_transitions(),
                                "; expected 0 (no cap) or at most ",
                                std::numeric_limits<int>::max()));
  }
  if (BuildsExactKernels(ToLearnerMethod(c.method())) && c.max_exact_transitions() > 0) {
    // The window's mean + 3 sd, so that an accepted experiment rarely has an update refused
    // (the learner checks each real window).
    const bool fixed = c.fixed_rollout_steps() > 0;
    const WindowSize w = ExpectedWindowSize(
        static_cast<int>(c.window_rollouts()), c.gamma(), static_cast<int>(c.max_rollout_steps()),
        static_cast<int>(c.fixed_rollout_steps()));
    const double bound = std::round(w.MeanPlus3Sd());  // as the message prints
    if (bound > c.max_exact_transitions()) {
      return Invalid(absl::StrFormat(
          "window_rollouts is %u: %.0f +- %.0f transitions per window (%s), whose mean + 3 sd, "
          "%.0f, is more than max_exact_transitions (%u): %s builds n x n kernel matrices on "
          "them (%.2g GB each) and factorises them, O(n^3) per update; use a smaller "
          "window_rollouts, METHOD_FOURIER_FEATURES, or raise max_exact_transitions (0: no cap)",
          c.window_rollouts(), w.mean, w.sd,
          fixed ? absl::StrFormat("fixed_rollout_steps %u", c.fixed_rollout_steps())
                : absl::StrFormat("roll-outs of %.1f +- %.1f steps from gamma %g and "
                                  "max_rollout_steps %u", w.steps, w.steps_sd, c.gamma(),
                                  c.max_rollout_steps()),
          bound, c.max_exact_transitions(), v1::Method_Name(c.method()),
          8.0 * bound * bound / 1e9));
    }
  }
  if (c.keep_rollout_data() != 0 && c.keep_rollout_data() < c.window_rollouts()) {
    return Invalid(absl::StrCat("keep_rollout_data is ", c.keep_rollout_data(),
                                "; expected 0 (keep all) or >= window_rollouts (",
                                c.window_rollouts(), ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::ExperimentConfig> NormalizeExperimentConfig(v1::ExperimentConfig config) {
  RETURN_IF_ERROR(ValidateExperimentConfig(config));
  return WithDefaults(std::move(config));
}

absl::StatusOr<v1::ExperimentConfig> ParseExperimentConfigText(const std::string& text,
                                                               const std::string& source) {
  v1::ExperimentConfig config;
  google::protobuf::TextFormat::Parser parser;
  TextErrors errors(source);
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text, &config)) {
    return Invalid(absl::StrCat("cannot parse experiment config: ", errors.Joined()));
  }
  return config;
}

absl::StatusOr<v1::ExperimentConfig> LoadExperimentConfigFile(const std::string& path) {
  // A directory opens but reads nothing (before, it was parsed as an empty config: "name ''
  // has 0 characters").
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return absl::InvalidArgumentError(
        absl::StrCat("experiment config '", path, "' is a directory, not a .textproto file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open experiment config '", path, "'"));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot read experiment config '", path, "': ", std::strerror(errno)));
  }
  return ParseExperimentConfigText(text.str(), path);
}

std::vector<int> BandwidthGroups(const v1::ExperimentConfig& c) {
  return BandwidthGroupsOf(c.observation());
}

int NumBandwidthGroups(const v1::ExperimentConfig& c) {
  const v1::ObservationLayout& o = c.observation();
  if (o.group_sizes_size() > 0) return o.group_sizes_size();
  if (o.bandwidth_group_size() > 0) {
    uint32_t max_id = 0;
    for (uint32_t g : o.bandwidth_group()) max_id = std::max(max_id, g);
    return static_cast<int>(max_id) + 1;
  }
  return static_cast<int>(o.dim());
}

std::vector<bool> PeriodicDims(const v1::ExperimentConfig& c) {
  std::vector<bool> periodic(c.observation().dim(), false);
  for (uint32_t d : c.observation().periodic_dims()) periodic[d] = true;
  return periodic;
}

ActionBounds ConfigActionBounds(const v1::ExperimentConfig& c) {
  ActionBounds b;
  const int a = c.action_bounds().low_size();
  b.low.resize(a);
  b.high.resize(a);
  for (int i = 0; i < a; ++i) {
    b.low(i) = c.action_bounds().low(i);
    b.high(i) = c.action_bounds().high(i);
  }
  return b;
}

absl::StatusOr<LearnerOptions> ToLearnerOptions(const v1::ExperimentConfig& raw) {
  ASSIGN_OR_RETURN(const v1::ExperimentConfig c, NormalizeExperimentConfig(raw));
  LearnerOptions o;
  o.state_dim = static_cast<int>(c.observation().dim());
  o.periodic = PeriodicDims(c);
  o.bandwidth_groups = BandwidthGroups(c);
  o.action_bounds = ConfigActionBounds(c);
  o.method = ToLearnerMethod(c.method());
  o.transition_model = c.transition_model() == v1::TRANSITION_MODEL_SAMPLES
                           ? TransitionModel::kSamples
                           : TransitionModel::kEmbedding;
  o.gamma = c.gamma();
  o.epsilon = c.epsilon();
  o.alpha_l2 = c.l2();
  o.pca = c.pca().enabled();
  o.pca_min_ratio = c.pca().min_ratio();
  o.value_basis_ratio = c.value_basis_ratio();
  o.update_value_basis_ratio = c.update_value_basis_ratio();
  o.max_policy_prior_half_ranges = c.max_policy_prior_half_ranges();
  o.max_exact_transitions = static_cast<int>(c.max_exact_transitions());
  o.num_features_value = static_cast<int>(c.features().value());
  o.num_features_embedding = static_cast<int>(c.features().embedding());
  o.num_features_policy = static_cast<int>(c.features().policy());
  auto draw = [](v1::FeatureDraw d) {
    return d == v1::FEATURE_DRAW_HALTON_PAIRED ? FeatureDraw::kHaltonPaired : FeatureDraw::kIid;
  };
  o.value_feature_draw = draw(c.features().value_draw());
  o.embedding_feature_draw = draw(c.features().embedding_draw());
  o.seed = c.seed();
  const v1::HyperParameterSettings& h = c.hyper();
  o.hyper.value_bandwidths.assign(h.value_bandwidths().begin(), h.value_bandwidths().end());
  o.hyper.action_bandwidths.assign(h.action_bandwidths().begin(), h.action_bandwidths().end());
  o.hyper.embedding_regularizer = h.embedding_regularizer();
  o.hyper.policy_bandwidths.assign(h.policy_bandwidths().begin(), h.policy_bandwidths().end());
  o.hyper.policy_prior_variance = h.policy_prior_variance();
  o.hyper.policy_noise_variance = h.policy_noise_variance();
  o.optimize_embedding = h.optimize_embedding();
  o.optimize_value_bandwidths = h.optimize_value_bandwidths();
  o.optimize_policy = h.optimize_policy();
  o.search_sweeps = static_cast<int>(h.search_sweeps());
  o.value_cv_folds = static_cast<int>(h.value_cv_folds());
  o.value_cv_scored_folds = static_cast<int>(h.value_cv_scored_folds());
  if (h.has_search_range()) o.search_range = h.search_range();
  if (h.has_policy_noise_in_sample()) o.policy_noise_in_sample = h.policy_noise_in_sample();
  if (h.has_value_range_from_window()) o.value_range_from_window = h.value_range_from_window();
  return o;
}

}  // namespace reps
