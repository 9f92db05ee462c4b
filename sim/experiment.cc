#include "sim/experiment.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <initializer_list>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/held_draw_policy.h"
#include "client/runtime/policy_divergence.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"
#include "sim/puddle_world.h"
#include "sim/reaching.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Stream ids of the experiment seed: trial t collects roll-outs from Fork(t) and seeds its
// learner (feature maps, CV splits) from Fork(kLearnerStreams + t), so trials differ in both.
constexpr uint64_t kLearnerStreams = 1u << 20;
// ... and draws feedback and held exploration's random policies from
// Fork(kExplorationStreams + t).
constexpr uint64_t kExplorationStreams = 2u << 20;

absl::StatusOr<std::unique_ptr<Environment>> MakeEnv(const ExperimentOptions& o) {
  EnvironmentOptions env_options = o.env_options;
  env_options.init = o.init;
  return MakeEnvironment(o.env, env_options);
}

// The environment of the evaluation roll-outs when they have their own initial states
// (o.eval_init set; otherwise the evaluation runs in the learning's environment).
absl::StatusOr<std::unique_ptr<Environment>> MakeEvalEnv(const ExperimentOptions& o) {
  ExperimentOptions e = o;
  e.init = o.eval_init;
  return MakeEnv(e);
}

// Sets *out to the one of `values` whose name_of is `name`; otherwise InvalidArgument naming
// `flag`, the value and the valid names (out unchanged).
template <typename Enum>
absl::Status ApplyNamed(const char* flag, const std::string& name,
                        std::initializer_list<Enum> values, const char* (*name_of)(Enum),
                        Enum* out) {
  std::vector<std::string> valid;
  for (Enum v : values) {
    if (name == name_of(v)) {
      *out = v;
      return absl::OkStatus();
    }
    valid.push_back(name_of(v));
  }
  return absl::InvalidArgumentError(absl::StrCat(flag, " '", name, "' is not valid; valid: ",
                                                 absl::StrJoin(valid, ", ")));
}

bool SameBounds(const ActionBounds& a, const ActionBounds& b) {
  return a.dim() == b.dim() && a.low == b.low && a.high == b.high;
}

double ExplorationStd(const ExperimentOptions& o) {
  return o.exploration_std > 0 ? o.exploration_std : DefaultExplorationStd(o.env);
}

absl::Status CheckRange(int value, int lo, int hi, const char* field) {
  if (value < lo || value > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " must be in [", lo, ", ", hi, "], got ", value));
  }
  return absl::OkStatus();
}

// One value for all `n` (repeated), or one per item; `what` names the items ("action dims").
absl::Status ExpandToCount(const char* flag, const std::string& spec, int n, const char* what,
                           std::vector<double>* values) {
  if (values->size() != 1 && static_cast<int>(values->size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat(flag, " '", spec, "' has ", values->size(),
                                                   " values; the environment has ", n, " ", what,
                                                   " (give 1 or ", n, ")"));
  }
  if (values->size() == 1) values->assign(n, (*values)[0]);
  return absl::OkStatus();
}

// The exploration modes; `field` names the flag or option in the error.
absl::Status CheckExplorationMode(const std::string& mode, const char* field) {
  if (mode == "white" || mode == "feedback" || mode == "held") return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " '", mode, "' is not valid; valid: white, feedback, held"));
}

// The policy whose mean --eval_mean evaluates: a held exploratory policy's inner one (its
// held draws are noise, not a mean), otherwise `p` itself.
std::shared_ptr<const Policy> MeanOf(const std::shared_ptr<const Policy>& p) {
  if (const auto* held = dynamic_cast<const HeldDrawPolicy*>(p.get())) return held->inner();
  return p;
}

// Feedback exploration's bandwidths for `o` (its own or the environment's default), checked
// against the environment's `state_dim`.
absl::StatusOr<std::vector<double>> FeedbackBandwidths(const ExperimentOptions& o,
                                                       int state_dim) {
  const bool own = !o.exploration_bandwidths.empty();
  std::vector<double> b = own ? o.exploration_bandwidths : DefaultExplorationBandwidths(o.env);
  if (static_cast<int>(b.size()) != state_dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        "exploration_bandwidths: environment '", o.env, "' has ", state_dim, " state dims, got ",
        b.size(), own ? "" : " (it has no default; set them)"));
  }
  for (std::size_t i = 0; i < b.size(); ++i) {
    if (!(b[i] > 0.0) || !std::isfinite(b[i])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "exploration_bandwidths[", i, "] must be positive and finite, got ", b[i]));
    }
  }
  return b;
}

}  // namespace

absl::StatusOr<std::vector<double>> ParseNumberList(const char* flag, const std::string& spec,
                                                    bool allow_zero) {
  std::vector<double> values;
  for (absl::string_view part : absl::StrSplit(spec, ',')) {
    double v = 0;
    if (!absl::SimpleAtod(absl::StripAsciiWhitespace(part), &v) || !std::isfinite(v) ||
        (allow_zero ? v < 0 : v <= 0)) {
      return absl::InvalidArgumentError(absl::StrCat(flag, " '", spec, "': '", part,
                                                     "' is not a finite number ",
                                                     allow_zero ? ">= 0" : "> 0"));
    }
    values.push_back(v);
  }
  return values;
}

absl::Status ApplyExplorationSpec(const std::string& given_mode, const std::string& bandwidths,
                                  ExperimentOptions* o, int hold) {
  const std::string mode = given_mode.empty() ? o->exploration : given_mode;
  RETURN_IF_ERROR(CheckExplorationMode(mode, "--exploration"));
  if (hold < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--exploration_hold must be >= 1 (0: the environment's default), got ", hold));
  }
  if (hold != 0 && mode != "held") {
    return absl::InvalidArgumentError(
        absl::StrCat("--exploration_hold ", hold, " needs --exploration=held"));
  }
  std::vector<double> values;
  if (!bandwidths.empty()) {
    if (mode != "feedback") {
      return absl::InvalidArgumentError(absl::StrCat(
          "--exploration_bandwidth '", bandwidths, "' needs --exploration=feedback"));
    }
    ASSIGN_OR_RETURN(values,
                     ParseNumberList("--exploration_bandwidth", bandwidths, /*allow_zero=*/false));
  }
  o->exploration = mode;
  o->exploration_bandwidths = std::move(values);
  o->exploration_hold = hold;
  return absl::OkStatus();
}

absl::Status ApplyValueBandwidthSpec(const std::string& spec, LearnerOptions* o) {
  if (spec.empty()) return absl::OkStatus();
  ASSIGN_OR_RETURN(std::vector<double> values,
                   ParseNumberList("--value_bandwidth", spec, /*allow_zero=*/true));
  if (values.size() == 1 && values[0] == 0.0) {
    o->hyper.value_bandwidths.clear();
    o->optimize_value_bandwidths = true;
    return absl::OkStatus();
  }
  if (std::find(values.begin(), values.end(), 0.0) != values.end()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--value_bandwidth '", spec,
                     "': 0 (search) is only valid alone; fixed bandwidths must be > 0"));
  }
  RETURN_IF_ERROR(
      ExpandToCount("--value_bandwidth", spec, o->num_groups(), "bandwidth groups", &values));
  o->hyper.value_bandwidths = values;
  o->optimize_value_bandwidths = false;
  return absl::OkStatus();
}

absl::Status ApplyPolicyBandwidthSpec(const std::string& spec, LearnerOptions* o) {
  if (spec.empty()) return absl::OkStatus();
  ASSIGN_OR_RETURN(std::vector<double> values,
                   ParseNumberList("--policy_bandwidth", spec, /*allow_zero=*/false));
  RETURN_IF_ERROR(
      ExpandToCount("--policy_bandwidth", spec, o->num_groups(), "bandwidth groups", &values));
  o->hyper.policy_bandwidths = values;
  o->optimize_policy_bandwidths = false;
  return absl::OkStatus();
}

absl::Status ApplyEmbeddingSpec(const std::string& action_bandwidth,
                                const std::string& regularizer, LearnerOptions* o) {
  if (action_bandwidth.empty() && regularizer.empty()) return absl::OkStatus();
  if (action_bandwidth.empty() || regularizer.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--action_bandwidth '", action_bandwidth, "' and --embedding_regularizer '", regularizer,
        "': give both or neither (the Sec. 2.6 embedding search chooses them together)"));
  }
  ASSIGN_OR_RETURN(std::vector<double> values,
                   ParseNumberList("--action_bandwidth", action_bandwidth, /*allow_zero=*/false));
  RETURN_IF_ERROR(ExpandToCount("--action_bandwidth", action_bandwidth, o->action_dim(),
                                "action dims", &values));
  double l_c = 0;
  if (!absl::SimpleAtod(absl::StripAsciiWhitespace(regularizer), &l_c) || !std::isfinite(l_c) ||
      l_c <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("--embedding_regularizer '", regularizer,
                                                   "' is not a finite number > 0"));
  }
  o->hyper.action_bandwidths = values;
  o->hyper.embedding_regularizer = l_c;
  o->optimize_embedding = false;
  return absl::OkStatus();
}

absl::Status ApplyPolicyVarianceSpec(double noise_std, double prior_std, LearnerOptions* o) {
  if (noise_std == 0.0 && prior_std == 0.0) return absl::OkStatus();
  for (auto [v, name] : {std::pair{noise_std, "--policy_noise_std"},
                         std::pair{prior_std, "--policy_prior_std"}}) {
    if (!(v > 0.0) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(absl::StrCat(
          name, " is ", v, "; --policy_noise_std and --policy_prior_std must both be finite "
          "numbers > 0 (or both 0: searched)"));
    }
  }
  if (o->optimize_policy_bandwidths) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--policy_noise_std ", noise_std, " and --policy_prior_std ", prior_std,
        " turn the policy search off, so they need the policy's bandwidths fixed too "
        "(--policy_bandwidth)"));
  }
  o->hyper.policy_noise_variance = noise_std * noise_std;
  o->hyper.policy_prior_variance = prior_std * prior_std;
  o->optimize_policy = false;
  return absl::OkStatus();
}

absl::Status ApplyPolicyRidgeFactor(double factor, LearnerOptions* o) {
  if (factor == 0.0) return absl::OkStatus();
  if (!(factor > 0.0) || !std::isfinite(factor)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--policy_ridge_factor is ", factor, "; expected a finite number > 0 (or 0: 1)"));
  }
  if (o->method != LearnerMethod::kSparseRegression) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--policy_ridge_factor is the l_2 of --method=sparse-gp only; the method is '",
        LearnerMethodName(o->method), "'"));
  }
  o->hyper.policy_ridge_factor = factor;
  return absl::OkStatus();
}

absl::Status ApplyMinPolicyNoiseStd(double std_floor, LearnerOptions* o) {
  if (std_floor == 0.0) return absl::OkStatus();
  if (!(std_floor > 0.0) || !std::isfinite(std_floor)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--min_policy_noise_std is ", std_floor, "; expected a finite number > 0 (or 0)"));
  }
  o->min_policy_noise_variance = std_floor * std_floor;
  return absl::OkStatus();
}

absl::Status ApplyValueCvCriterion(const std::string& name, LearnerOptions* o) {
  return ApplyNamed("--value_cv", name,
                    {ValueCvCriterion::kSampledTdError, ValueCvCriterion::kPredictedTdError,
                     ValueCvCriterion::kHeldOutDual, ValueCvCriterion::kMonteCarloReturn,
                     ValueCvCriterion::kLstdTdError, ValueCvCriterion::kAbsoluteTdError},
                    ValueCvCriterionName, &o->value_cv);
}

absl::Status ApplyTransitionModel(const std::string& name, LearnerOptions* o) {
  return ApplyNamed("--transition_model", name,
                    {TransitionModel::kEmbedding, TransitionModel::kSamples},
                    TransitionModelName, &o->transition_model);
}

namespace {
const char* FeatureDrawName(FeatureDraw d) { return d == FeatureDraw::kIid ? "iid" : "halton"; }
}  // namespace

absl::Status ApplyValueFeatureDraw(const std::string& name, LearnerOptions* o) {
  if (name.empty()) return absl::OkStatus();
  return ApplyNamed("--value_feature_draw", name, {FeatureDraw::kIid, FeatureDraw::kHaltonPaired},
                    FeatureDrawName, &o->value_feature_draw);
}

absl::Status ApplyEmbeddingFeatureDraw(const std::string& name, LearnerOptions* o) {
  if (name.empty()) return absl::OkStatus();
  return ApplyNamed("--embedding_feature_draw", name,
                    {FeatureDraw::kIid, FeatureDraw::kHaltonPaired}, FeatureDrawName,
                    &o->embedding_feature_draw);
}

absl::Status ApplyPolicyNoiseEstimate(const std::string& name, LearnerOptions* o) {
  if (name.empty()) return absl::OkStatus();
  return ApplyNamed<bool>(
      "--policy_noise", name, {false, true},
      [](bool in_sample) { return in_sample ? "in-sample" : "cv"; },
      &o->policy_noise_in_sample);
}

absl::Status ApplyValueRange(const std::string& name, LearnerOptions* o) {
  if (name.empty()) return absl::OkStatus();
  return ApplyNamed<bool>(
      "--value_range", name, {false, true},
      [](bool window) { return window ? "window" : "first"; }, &o->value_range_from_window);
}

absl::StatusOr<std::vector<double>> ParseReferenceNoiseStds(const std::string& spec) {
  if (spec.empty()) return std::vector<double>();
  return ParseNumberList("--reference_noise_std", spec, /*allow_zero=*/true);
}

double DefaultExplorationStd(const std::string& env) {
  // Pendulum: issue 3 measured that only a std of 30 Nm (the torque bound; clipped, so a
  // third of the draws saturate) makes roll-outs from `down` ever get near upright, without
  // which the value function never sees a swing-up; smaller stds stalled in every seed.
  if (env == "pendulum") return 30.0;
  // Reaching: half the 50 rad/s^2 bound moves the arm across its workspace within an average
  // roll-out (24 steps) while rarely saturating.
  if (env == "reaching") return 25.0;
  // Puddle world: the action bound (moves of up to 0.05 per step); a random walk from a
  // uniform start then covers a good part of the square within the 25-step roll-outs.
  if (env == "puddle") return 1.0;
  // Robot: the torque increment's bound, 1 N m per step (deploy/experiments/robot-*.textproto).
  if (env == "robot") return 1.0;
  return 0.0;
}

int ExplorationHold(const ExperimentOptions& o) {
  return o.exploration_hold > 0 ? o.exploration_hold : DefaultExplorationHold(o.env);
}

std::string DefaultExploration(const std::string& env, const std::string& init) {
  // Pendulum from hanging: white noise at 20 Hz averages out and most trials stall at the
  // lean (README); held draws pump. Over three 10-trial seed sets at iteration 20, white
  // noise gave -43.0, -53.2 (the protocol's seeds) and -43.3, held -39.0, -33.0 and -32.7.
  // From `uniform` starts held gave -31.2 and -36.5 against white's -34.5 and -29.8: no
  // clear change, so white noise stays there.
  if (env == "pendulum" && init == "down") return "held";
  return "white";
}

int DefaultExplorationHold(const std::string& env) {
  // Pendulum: 6 steps (0.3 s, about a quarter of the 1.16 s small-swing period). Chosen on
  // the exploratory roll-outs alone (no learning, no evaluation set): 1000 roll-outs from
  // hanging at std 30, the share that comes within 0.5 rad of upright is 6 % for white noise
  // (hold 1) and 17, 33, 41, 43, 34 % for holds 2, 4, 6, 8, 12; the mean closest approach is
  // smallest at 6 (1.31 rad; white 2.23). From `uniform` starts: 33 % white, 64 % at 6.
  if (env == "pendulum") return 6;
  return 1;
}

std::vector<double> DefaultExplorationBandwidths(const std::string& env) {
  // Angles: 1 on the (cos, sin) chord (opposite angles at distance 2). Velocities: about the
  // speeds white-noise exploration reaches, so that f changes sign across a swing.
  if (env == "pendulum") return {1.0, 4.0};
  if (env == "reaching") return {1.0, 1.0, 4.0, 4.0};
  return {};
}

absl::StatusOr<std::shared_ptr<const Policy>> DrawExploratoryPolicy(const ExperimentOptions& o,
                                                                    const Environment& env,
                                                                    Rng& rng) {
  const double stddev = ExplorationStd(o);
  if (o.exploration == "white" || o.exploration == "held") {
    ASSIGN_OR_RETURN(GaussianPolicy p, GaussianPolicy::Exploratory(env.observation_dim(),
                                                                   env.action_bounds(), stddev));
    auto white = std::make_shared<const GaussianPolicy>(std::move(p));
    if (o.exploration == "white") return white;
    ASSIGN_OR_RETURN(std::unique_ptr<HeldDrawPolicy> held,
                     HeldDrawPolicy::Create(std::move(white), ExplorationHold(o), rng.NextU64()));
    return std::shared_ptr<const Policy>(std::move(held));
  }
  RETURN_IF_ERROR(CheckExplorationMode(o.exploration, "exploration:"));
  FeatureMapSpec spec;
  spec.periodic = env.periodic();
  ASSIGN_OR_RETURN(spec.bandwidths, FeedbackBandwidths(o, env.observation_dim()));
  spec.num_features = kExplorationFeatures;
  spec.seed = rng.NextU64();
  ASSIGN_OR_RETURN(FeatureMap features, FeatureMap::Create(std::move(spec)));
  // z(s)^T z(s) ~ 1, so weights N(0, stddev^2) give f(s) = W^T z(s) a standard deviation of
  // about `stddev` at every state.
  const int action_dim = env.action_bounds().dim();
  Eigen::MatrixXd weights(kExplorationFeatures, action_dim);
  for (int j = 0; j < kExplorationFeatures; ++j) {
    for (int a = 0; a < action_dim; ++a) weights(j, a) = rng.Normal(0.0, stddev);
  }
  ASSIGN_OR_RETURN(
      GaussianPolicy p,
      GaussianPolicy::Create(std::move(features), std::move(weights),
                             Eigen::MatrixXd::Zero(kExplorationFeatures, kExplorationFeatures),
                             0.25 * stddev * stddev, env.action_bounds()));
  return std::make_shared<const GaussianPolicy>(std::move(p));
}

LearnerOptions DefaultLearnerOptions(const Environment& env) {
  LearnerOptions o;
  o.state_dim = env.observation_dim();
  o.periodic = env.periodic();
  o.bandwidth_groups = env.bandwidth_groups();
  o.action_bounds = env.action_bounds();
  o.gamma = env.gamma();
  o.method = LearnerMethod::kFeatures;
  o.epsilon = 0.5;  // Secs. 3.4-3.6: "good performance in all tasks we tried"
  o.num_features_value = 500;
  o.num_features_embedding = 500;
  o.num_features_policy = 500;
  // Every hyper-parameter is searched by the Sec. 2.6 objectives, starting from the median
  // heuristic (empty HyperParameters), with the same settings for every seed.
  o.optimize_embedding = true;
  o.optimize_value_bandwidths = true;
  o.optimize_policy = true;
  if (env.name() == "puddle") {
    // Sec. 3.6 adds a l2 regulariser 1e-9 alpha^T alpha to Eq. (11). It also fixes V's
    // bandwidth at "half the maximal pixel intensity"; read as 0.5 per pixel in our kernel
    // (intensities in [0, 1], 400 pixels in one group) that kernel is so narrow that features of
    // neighbouring positions are nearly orthogonal, the dual is held only by the 1e-9 term
    // (eta ~ 4e4) and nothing is learned (10 trials: -14.1 vs random -14.4). So V's bandwidth
    // is searched by the TD-error CV like every other task's (it settles near 10-12).
    o.alpha_l2 = 1e-9;
  }
  if (env.name() == "robot") {
    // The policy's noise by in-sample weighted ML, as the pendulum and reaching (2026-12-24,
    // with the servo feedback; robot_bridge/README.md). Thin evidence, from joints at iteration
    // 15: the only runs that ended upright used it (offline 1 of 6 trials, 90 % of the
    // evaluation roll-outs; through the service 1 of 3 seeds, 2 of 20), none with the held-out
    // likelihood's noise (offline 0 of 3, service 0 of 2), whose noise stays at sd 0.6-0.8.
    // deploy/experiments/robot-*.textproto set the same.
    o.policy_noise_in_sample = true;
    if (env.observation_dim() > 3) {
      // Sec. 3.8 from vision: the dual on the PCA projection, V's three bandwidths fixed by
      // hand (current image, difference image, previous torque). The paper's eps 0.8 and
      // L = 1000 are the --epsilon and --features flags.
      o.pca = true;
      o.hyper.value_bandwidths = {0.5, 1.4, 4.0};
      o.optimize_value_bandwidths = false;
    }
  }
  if (env.name() == "pendulum") {
    // V's search range around each window's median distances (2026-12-22, sixth session, 10
    // trials on each of three seed sets, same machine): uniform -20.4, -20.9, -22.1 at
    // iteration 20 against -25.6, -21.1, -22.5 with the first window's; down -25.1 against
    // -26.4. Reaching is worse with it (0.352 against 0.298), so only the pendulum.
    o.value_range_from_window = true;
    // With it, the policy's noise by in-sample weighted ML (the same day and seed sets): -19.1,
    // -19.3, -20.6 against -20.4, -20.9, -22.1 with the held-out likelihood's noise alone
    // (noise sd 6-7 at iteration 20 instead of 12-16). Without the window's range the in-sample
    // noise was no gain here (STUDIES).
    o.policy_noise_in_sample = true;
    // V's and the embedding's maps stay iid (the paper's draw). Halton-paired frequencies
    // (FeatureDraw::kHaltonPaired) have a smaller kernel error at the same L but learned no
    // measurably better (2026-12-23, eighth session, 10 trials on each of six seed sets, same
    // machine): uniform -18.5 against -19.2 over the 60 trials (difference 0.6, standard error
    // 0.9), and on the three sets run after the first three -19.3 against -18.7. README,
    // results/STUDIES.md.
  }
  if (env.name() == "reaching") {
    // The policy's noise by in-sample weighted ML (2026-12-22, 10 trials on each of three seed
    // sets): iteration 20 ends at 0.298, 0.304 and 0.340 from x_des against 0.380, 0.411 and
    // 0.463 with the held-out likelihood's noise.
    o.policy_noise_in_sample = true;
  }
  return o;
}

absl::StatusOr<ExperimentOptions> DefaultExperimentOptions(const std::string& env,
                                                           const std::string& init) {
  ExperimentOptions o;
  o.env = env;
  o.init = init;
  if (o.init.empty()) {  // name the default, so that output says which distribution ran
    if (env == "pendulum") o.init = "uniform";
    if (env == "reaching") o.init = "stretched";
    if (env == "puddle") o.init = "uniform";
    if (env == "robot") o.init = "vision";
  }
  ASSIGN_OR_RETURN(std::unique_ptr<Environment> e, MakeEnv(o));
  o.learner = DefaultLearnerOptions(*e);
  o.exploration_std = DefaultExplorationStd(env);
  o.exploration = DefaultExploration(env, o.init);
  return o;
}

absl::Status ExperimentOptions::Validate() const {
  absl::StatusOr<std::unique_ptr<Environment>> e = MakeEnv(*this);
  if (!e.ok()) return e.status();
  if (!eval_init.empty()) {
    absl::StatusOr<std::unique_ptr<Environment>> ev = MakeEvalEnv(*this);
    if (!ev.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("eval_init '", eval_init, "': ", ev.status().message()));
    }
    const ActionBounds a = (*e)->action_bounds(), b = (*ev)->action_bounds();
    if ((*ev)->observation_dim() != (*e)->observation_dim() || !SameBounds(a, b)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "eval_init '", eval_init, "' gives ", (*ev)->observation_dim(),
          " observation dims and ", b.dim(), " action dims; init '", init, "' gives ",
          (*e)->observation_dim(), " and ", a.dim(), " (they must match, bounds too)"));
    }
  }
  RETURN_IF_ERROR(CheckRange(trials, 1, 10000, "trials"));
  RETURN_IF_ERROR(CheckRange(first_trial, 0, 1000000, "first_trial"));
  RETURN_IF_ERROR(CheckRange(iterations, 0, 10000, "iterations"));
  // The Sec. 2.6 cross-validation needs two roll-outs in every window.
  RETURN_IF_ERROR(CheckRange(initial_rollouts, 2, 100000, "initial_rollouts"));
  RETURN_IF_ERROR(CheckRange(rollouts_per_iteration, 1, 100000, "rollouts_per_iteration"));
  RETURN_IF_ERROR(CheckRange(window_rollouts, 2, 100000, "window_rollouts"));
  RETURN_IF_ERROR(CheckRange(eval_rollouts, 1, 100000, "eval_rollouts"));
  RETURN_IF_ERROR(CheckRange(max_steps, 1, 10000000, "max_steps"));
  if (!(eval_mean_noise_std >= 0.0) || !std::isfinite(eval_mean_noise_std)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "eval_mean_noise_std must be >= 0 and finite (0: no noise), got ", eval_mean_noise_std));
  }
  if (!(exploration_std >= 0.0) || !std::isfinite(exploration_std)) {
    return absl::InvalidArgumentError(
        absl::StrCat("exploration_std must be >= 0 and finite (0: the environment's default), got ",
                     exploration_std));
  }
  // Each becomes a policy's variance (before, 1e-300 or 1e300 failed with
  // "GaussianPolicy.noise_variance must be positive and finite").
  if (exploration_std > 0.0) RETURN_IF_ERROR(CheckNoiseStd("exploration_std", exploration_std));
  if (eval_mean_noise_std > 0.0) {
    RETURN_IF_ERROR(CheckNoiseStd("eval_mean_noise_std", eval_mean_noise_std));
  }
  if (!(ExplorationStd(*this) > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("exploration_std: environment '", env,
                                                   "' has no default; set a positive value"));
  }
  RETURN_IF_ERROR(CheckExplorationMode(exploration, "exploration:"));
  if (exploration == "feedback") {
    RETURN_IF_ERROR(FeedbackBandwidths(*this, (*e)->observation_dim()).status());
  }
  if (exploration_hold < 0 || (exploration_hold != 0 && exploration != "held")) {
    return absl::InvalidArgumentError(absl::StrCat(
        "exploration_hold must be 0 (the default) or, with exploration 'held', >= 1; got ",
        exploration_hold, " with exploration '", exploration, "'"));
  }
  RETURN_IF_ERROR(learner.Validate());
  const Environment& environment = **e;
  // The exact methods' O(n^3) build, before any roll-out is run (Update checks the real count):
  // the window's mean + 3 sd, so that an accepted run rarely meets a refused update.
  const Termination termination = environment.termination();
  const WindowSize w = ExpectedWindowSize(
      window_rollouts, environment.gamma(), max_steps,
      termination.kind == Termination::Kind::kFixedLength ? termination.length : 0);
  RETURN_IF_ERROR(CheckExactTransitions(
      learner, w.MeanPlus3Sd(),
      absl::StrFormat("window_rollouts %d (roll-outs of %.1f +- %.1f steps: %.0f +- %.0f "
                      "transitions per window; its mean + 3 sd)",
                      window_rollouts, w.steps, w.steps_sd, w.mean, w.sd)));
  if (learner.state_dim != environment.observation_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("learner.state_dim is ", learner.state_dim, " but environment '", env,
                     "' has observation_dim ", environment.observation_dim()));
  }
  if (learner.periodic != environment.periodic()) {
    return absl::InvalidArgumentError(
        absl::StrCat("learner.periodic does not match environment '", env, "'s periodic dims"));
  }
  const ActionBounds bounds = environment.action_bounds();
  if (!SameBounds(learner.action_bounds, bounds)) {
    return absl::InvalidArgumentError(absl::StrCat("learner.action_bounds (", learner.action_dim(),
                                                   " dims) must equal environment '", env,
                                                   "'s action bounds (", bounds.dim(), " dims)"));
  }
  return absl::OkStatus();
}

absl::StatusOr<Evaluation> EvaluatePolicy(Environment& env, const Policy& policy,
                                          const ExperimentOptions& options) {
  RolloutOptions ro;
  ro.max_steps = options.max_steps;
  Rng rng(options.eval_seed);
  const bool reaching = env.name() == "reaching";
  const bool puddle = env.name() == "puddle";
  const bool robot = env.name() == "robot";
  int upright = 0, reached_upright = 0;
  double reward = 0.0, distance_per_rollout = 0.0, distance_pooled = 0.0;
  long steps = 0, distance_steps = 0;
  int reached = 0;
  for (int i = 0; i < options.eval_rollouts; ++i) {
    RolloutTrace trace;
    ASSIGN_OR_RETURN(const Rollout r, RunRollout(env, policy, rng, ro, &trace));
    reward += r.rewards.sum();
    steps += r.steps();
    const int t_steps = r.steps();
    if (reaching && trace.states.cols() >= 2) {
      double sum = 0.0;
      const int first = t_steps / 2;
      for (int t = first; t < t_steps; ++t) {
        const Eigen::Vector2d x = Reaching::EndEffector(trace.states(t, 0), trace.states(t, 1));
        sum += (x - Reaching::Target()).norm();
      }
      distance_per_rollout += sum / (t_steps - first);
      distance_pooled += sum;
      distance_steps += t_steps - first;
    }
    if (robot && trace.states.cols() >= 1 && t_steps >= 10) {
      bool held = true;
      for (int t = t_steps - 9; t <= t_steps; ++t) held = held && std::abs(trace.states(t, 0)) < 0.3;
      upright += held;
      bool got_there = false;
      for (int t = 1; t <= t_steps; ++t) got_there = got_there || std::abs(trace.states(t, 0)) < 0.3;
      reached_upright += got_there;
    }
    if (puddle && trace.states.cols() >= 2) {
      for (int t = 1; t <= t_steps; ++t) {
        if (PuddleWorld::InGoal(trace.states.row(t).head<2>().transpose())) {
          ++reached;
          break;
        }
      }
    }
  }
  Evaluation e;
  e.mean_reward = reward / static_cast<double>(steps);
  e.transitions = static_cast<int>(steps);
  if (reaching) {
    e.metrics.reaching_distance = distance_pooled / static_cast<double>(distance_steps);
    e.metrics.reaching_distance_per_rollout = distance_per_rollout / options.eval_rollouts;
  }
  if (puddle) e.metrics.goal_fraction = static_cast<double>(reached) / options.eval_rollouts;
  if (robot) {
    e.metrics.upright_fraction = static_cast<double>(upright) / options.eval_rollouts;
    e.metrics.reached_fraction = static_cast<double>(reached_upright) / options.eval_rollouts;
  }
  return e;
}

absl::StatusOr<Evaluation> EvaluateReference(const ExperimentOptions& options,
                                             double noise_std) {
  if (!(noise_std >= 0.0) || !std::isfinite(noise_std)) {
    return absl::InvalidArgumentError(
        absl::StrCat("reference noise std must be finite and >= 0, got ", noise_std));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<Environment> env, MakeEnv(options));
  if (const auto* reaching = dynamic_cast<const Reaching*>(env.get()); reaching != nullptr) {
    const ReachingReferencePolicy reference(reaching->dt(), noise_std);
    return EvaluatePolicy(*env, reference, options);
  }
  if (env->name() == "puddle") {
    if (noise_std > 0.0) {
      return absl::InvalidArgumentError(
          "environment 'puddle': its reference controller has no noisy version (reaching's has)");
    }
    const PuddleReferencePolicy reference(env->observation_dim());
    return EvaluatePolicy(*env, reference, options);
  }
  return absl::NotFoundError(
      absl::StrCat("environment '", options.env, "' has no reference controller"));
}

absl::StatusOr<TrialResult> RunTrial(const ExperimentOptions& options, int trial,
                                     const ProgressCallback& progress) {
  RETURN_IF_ERROR(options.Validate());
  if (trial < 0) {
    return absl::InvalidArgumentError(absl::StrCat("trial must be >= 0, got ", trial));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<Environment> env, MakeEnv(options));
  // The evaluation's own environment only when its initial states differ.
  std::unique_ptr<Environment> eval_own;
  if (!options.eval_init.empty()) {
    ASSIGN_OR_RETURN(eval_own, MakeEvalEnv(options));
  }
  Environment* const eval_env = eval_own ? eval_own.get() : env.get();
  const Rng root(options.seed);
  LearnerOptions lo = options.learner;
  lo.seed = root.Fork(kLearnerStreams + static_cast<uint64_t>(trial)).NextU64();
  ASSIGN_OR_RETURN(Learner learner, Learner::Create(lo));
  Rng rng = root.Fork(static_cast<uint64_t>(trial));

  // Feedback exploration draws its random functions from a stream of its own, so the white-
  // noise path's roll-outs are unchanged by its existence. Iteration 0 evaluates the first draw.
  Rng explore_rng = root.Fork(kExplorationStreams + static_cast<uint64_t>(trial));
  ASSIGN_OR_RETURN(std::shared_ptr<const Policy> current,
                   DrawExploratoryPolicy(options, *env, explore_rng));
  int64_t version = 0;

  TrialResult result;
  auto evaluate = [&](IterationRecord record) -> absl::Status {
    ASSIGN_OR_RETURN(const Evaluation e, EvaluatePolicy(*eval_env, *current, options));
    record.eval_mean_reward = e.mean_reward;
    record.metrics = e.metrics;
    if (options.eval_mean_policy) {
      const double sd = options.eval_mean_noise_std;
      ASSIGN_OR_RETURN(
          const Evaluation m,
          EvaluatePolicy(*eval_env, FixedVariancePolicy(MeanOf(current), sd * sd), options));
      record.mean_policy_eval_reward = m.mean_reward;
      record.mean_policy_noise_std = sd;
      record.mean_policy_metrics = m.metrics;
    }
    if (progress) progress(record);
    result.records.push_back(std::move(record));
    return absl::OkStatus();
  };
  IterationRecord initial;
  initial.trial = trial;
  initial.iteration = 0;
  RETURN_IF_ERROR(evaluate(initial));

  RolloutOptions ro;
  ro.max_steps = options.max_steps;
  std::deque<Rollout> window;
  int total = 0;
  auto collect = [&](int count) -> absl::Status {
    for (int i = 0; i < count; ++i) {
      // With held or feedback exploration every roll-out before the first update runs its own
      // random policy (the first the one iteration 0 evaluated). `current` stays the policy in
      // force, which the evaluations, the first update's policy KL and a run of no iterations'
      // final policy (--plot_policy) refer to (before, `current` became each draw, so those
      // took the last draw).
      std::shared_ptr<const Policy> behaviour = current;
      if (version == 0 && options.exploration != "white" && total > 0) {
        ASSIGN_OR_RETURN(behaviour, DrawExploratoryPolicy(options, *env, explore_rng));
      }
      ASSIGN_OR_RETURN(Rollout r, RunRollout(*env, *behaviour, rng, ro));
      r.id = absl::StrCat("trial", trial, "-rollout", total);
      r.policy_version = version;
      window.push_back(std::move(r));
      ++total;
    }
    while (static_cast<int>(window.size()) > options.window_rollouts) window.pop_front();
    return absl::OkStatus();
  };
  RETURN_IF_ERROR(collect(options.initial_rollouts));

  for (int k = 1; k <= options.iterations; ++k) {
    if (k > 1) RETURN_IF_ERROR(collect(options.rollouts_per_iteration));
    const std::vector<Rollout> batch(window.begin(), window.end());
    absl::StatusOr<UpdateResult> update = learner.Update(batch);
    if (!update.ok()) {
      return absl::Status(update.status().code(),
                          absl::StrCat("trial ", trial, " iteration ", k,
                                       ": learner update: ", update.status().message()));
    }
    const UpdateDiagnostics& d = update->diagnostics;
    IterationRecord record;
    record.trial = trial;
    record.iteration = k;
    record.rollouts = total;
    record.transitions = CountTransitions(batch);
    record.used_transitions = d.num_transitions;
    record.update_seconds = d.seconds.total;
    record.seconds = d.seconds;
    record.window_mean_reward = d.mean_reward;
    record.hyper = d.hyper;
    record.dual_dimension = d.dual_dimension;
    record.update_basis_fallback = d.update_basis_fallback;
    record.policy_updated = update->policy != nullptr;
    if (record.policy_updated) {
      record.eta = d.dual.eta;
      record.kl = d.dual.kl;
      record.ess = d.dual.ess;
      record.policy_noise_std = std::sqrt(d.hyper.policy_noise_variance);
      const absl::StatusOr<double> moved =
          MeanPolicyKl(*update->policy, *MeanOf(current), WindowActionStates(batch));
      if (moved.ok()) record.policy_kl = *moved;
      current = update->policy;
      version = k;
    } else {
      record.dual_message = d.dual.message.empty() ? "no feasible solution" : d.dual.message;
    }
    RETURN_IF_ERROR(evaluate(std::move(record)));
  }
  result.final_policy = current;
  return result;
}

absl::StatusOr<std::vector<TrialResult>> RunExperiment(const ExperimentOptions& options,
                                                       const ProgressCallback& progress) {
  RETURN_IF_ERROR(options.Validate());
  std::vector<TrialResult> trials;
  for (int t = options.first_trial; t < options.first_trial + options.trials; ++t) {
    ASSIGN_OR_RETURN(TrialResult r, RunTrial(options, t, progress));
    trials.push_back(std::move(r));
  }
  return trials;
}

std::vector<IterationRecord> AllRecords(const std::vector<TrialResult>& trials) {
  std::vector<IterationRecord> all;
  for (const TrialResult& t : trials) all.insert(all.end(), t.records.begin(), t.records.end());
  return all;
}

std::string FormatHyper(const HyperParameters& h) {
  auto list = [](const std::vector<double>& v) {
    std::string s = "[";
    for (size_t i = 0; i < v.size(); ++i)
      absl::StrAppend(&s, i ? " " : "", absl::StrFormat("%.3g", v[i]));
    return s + "]";
  };
  const std::string embedding =
      h.action_bandwidths.empty()
          ? std::string("no embedding (samples)")
          : absl::StrFormat("%sa bw %s l_C %.3g",
                            h.embedding_state_bandwidths.empty()
                                ? std::string()
                                : absl::StrCat("s bw ", list(h.embedding_state_bandwidths), " "),
                            list(h.action_bandwidths), h.embedding_regularizer);
  // The regression-based sparse GP's l_2 factor, where it is not its default.
  const std::string ridge = h.policy_ridge_factor == 1.0
                                ? std::string()
                                : absl::StrFormat(" ridge factor %.3g", h.policy_ridge_factor);
  return absl::StrFormat("V bw %s | %s | policy bw %s prior var %.3g noise var %.3g%s",
                         list(h.value_bandwidths), embedding, list(h.policy_bandwidths),
                         h.policy_prior_variance, h.policy_noise_variance, ridge);
}

TaskMetrics MeanTaskMetrics(const std::vector<TaskMetrics>& metrics) {
  TaskMetrics mean;
  if (metrics.empty()) return mean;
  auto average = [&](double TaskMetrics::*field) {
    double sum = 0.0;
    for (const TaskMetrics& m : metrics) sum += m.*field;
    mean.*field = sum / static_cast<double>(metrics.size());
  };
  average(&TaskMetrics::reaching_distance);
  average(&TaskMetrics::reaching_distance_per_rollout);
  average(&TaskMetrics::goal_fraction);
  average(&TaskMetrics::upright_fraction);
  average(&TaskMetrics::reached_fraction);
  return mean;
}

std::string FormatMetrics(const TaskMetrics& m) {
  std::string s;
  if (!std::isnan(m.reaching_distance)) {
    absl::StrAppend(&s, absl::StrFormat("end-effector distance to x_des (last half) %.3f",
                                        m.reaching_distance));
    if (!std::isnan(m.reaching_distance_per_rollout)) {
      absl::StrAppend(&s, absl::StrFormat(" (per roll-out mean %.3f)",
                                          m.reaching_distance_per_rollout));
    }
  }
  if (!std::isnan(m.upright_fraction)) {
    if (!s.empty()) s += ", ";
    absl::StrAppend(&s, absl::StrFormat("upright for the last 10 steps in %.0f%% of evaluation "
                                        "roll-outs", 100.0 * m.upright_fraction));
    if (!std::isnan(m.reached_fraction)) {
      absl::StrAppend(&s, absl::StrFormat(" (reached upright in %.0f%%)",
                                          100.0 * m.reached_fraction));
    }
  }
  if (!std::isnan(m.goal_fraction)) {
    if (!s.empty()) s += ", ";
    absl::StrAppend(&s, absl::StrFormat("goal reached in %.0f%% of evaluation roll-outs",
                                        100.0 * m.goal_fraction));
  }
  return s;
}

std::string FormatReward(double reward) {
  if (reward != 0.0 && std::abs(reward) < 0.005) return absl::StrFormat("%.2g", reward);
  return absl::StrFormat("%.2f", reward);
}

std::string FormatProgress(const IterationRecord& r, int iterations) {
  std::string s = absl::StrFormat("trial %d iter %d/%d: roll-outs %d", r.trial, r.iteration,
                                  iterations, r.rollouts);
  if (r.iteration == 0) {
    absl::StrAppend(
        &s, absl::StrCat(" | eval ", FormatReward(r.eval_mean_reward), " | exploratory policy"));
  } else {
    absl::StrAppend(&s, absl::StrFormat(", window %d transitions", r.transitions));
    if (r.used_transitions > 0 && r.used_transitions != r.transitions) {
      absl::StrAppend(&s, absl::StrFormat(" (%d sampled: reward %s)", r.used_transitions,
                                          FormatReward(r.window_mean_reward)));
    } else {
      absl::StrAppend(&s, absl::StrCat(" (reward ", FormatReward(r.window_mean_reward), ")"));
    }
    absl::StrAppend(&s, absl::StrCat(" | eval ", FormatReward(r.eval_mean_reward)));
    if (r.policy_updated) {
      absl::StrAppend(&s, absl::StrFormat(" | eta %.4g kl %.3f ess %.0f", r.eta, r.kl, r.ess));
      if (!std::isnan(r.policy_kl)) {
        absl::StrAppend(&s, absl::StrFormat(" | policy kl %.3f", r.policy_kl));
      }
      absl::StrAppend(&s, absl::StrFormat(" | noise sd %.3g", r.policy_noise_std));
    } else {
      absl::StrAppend(&s, " | dual infeasible (", r.dual_message, "): kept the previous policy");
    }
    if (r.update_basis_fallback) {
      absl::StrAppend(&s, " | ", UpdateDiagnostics::kUpdateBasisFallbackNote);
    }
    absl::StrAppend(&s,
                    absl::StrFormat(" | update %.2f s (search %.2f dual %.2f)", r.update_seconds,
                                    r.seconds.hyperparameters, r.seconds.dual));
  }
  const std::string metrics = FormatMetrics(r.metrics);
  if (!metrics.empty()) absl::StrAppend(&s, " | ", metrics);
  if (!std::isnan(r.mean_policy_eval_reward)) {
    const std::string mean_metrics = FormatMetrics(r.mean_policy_metrics);
    absl::StrAppend(&s, " | mean policy", MeanPolicyNoiseLabel(r.mean_policy_noise_std), ": eval ",
                    FormatReward(r.mean_policy_eval_reward), mean_metrics.empty() ? "" : ", ",
                    mean_metrics);
  }
  return s;
}

std::string MeanPolicyNoiseLabel(double noise_std) {
  return noise_std > 0.0 ? absl::StrCat(" with noise sd ", noise_std) : "";
}

}  // namespace reps
