// The paper's offline experiment protocol (Sec. 3.1) with the learner linked directly. Per
// trial: `initial_rollouts` roll-outs of the exploratory policy (zero mean, standard deviation
// `exploration_std`, clipped to the action bounds); iteration 1 runs one NP-REPS update on
// them; every later iteration first runs `rollouts_per_iteration` roll-outs with the current
// stochastic policy and updates on the newest `window_rollouts` roll-outs. After every update
// the current policy is evaluated on `eval_rollouts` roll-outs drawn from a generator seeded
// with `eval_seed` alone: the same initial states and noise for every iteration, trial and
// method (common random numbers), never used for learning. Iteration 0 evaluates the
// exploratory policy, so a curve starts at the initial policy. With the defaults (30 + 10 per
// iteration, 20 iterations) a trial performs 220 roll-outs, as in the paper.
// When an update's dual has no feasible solution the previous policy is kept (and said so).
// Deterministic: the same options give the same records, apart from the wall times.
// Trials run one after another on the calling thread; nothing here is shared between calls.
#ifndef REPS_SIM_EXPERIMENT_H_
#define REPS_SIM_EXPERIMENT_H_

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "client/runtime/rollout.h"
#include "server/learner/learner.h"
#include "sim/environment.h"
#include "sim/environments.h"

namespace reps {

struct ExperimentOptions {
  std::string env = "pendulum";    // a MakeEnvironment name: pendulum | reaching | puddle
  std::string init;                // initial-state distribution; empty: the environment's default
  // The evaluation roll-outs' initial-state distribution; empty: `init`. Learning from one
  // distribution and scoring from another (e.g. pendulum uniform -> down; robot spread ->
  // hanging start angles) needs the same observation layout and action bounds.
  std::string eval_init;
  EnvironmentOptions env_options;  // further simulator settings (init is taken from `init`)

  int trials = 10;
  // The index of the first trial run: RunExperiment runs trials first_trial, ...,
  // first_trial + trials - 1, each exactly as in a run from 0 (a trial's roll-outs, exploration
  // and learner are seeded from `seed` and its index alone), so one trial of a seed set can be
  // rerun on its own.
  int first_trial = 0;
  int iterations = 20;              // NP-REPS updates per trial
  int initial_rollouts = 30;        // of the exploratory policy, before the first update
  int rollouts_per_iteration = 10;  // with the current policy, before every later update
  int window_rollouts = 30;         // the newest roll-outs an update learns from
  int eval_rollouts = 100;          // evaluation roll-outs per iteration (not learned from)
  // Also evaluate the policy's mean (MeanPolicy: variance 0) on the same evaluation roll-outs
  // (same seed) after every iteration: a diagnostic of what the exploration noise costs. Not in
  // the CSV; IterationRecord::mean_policy_*.
  bool eval_mean_policy = false;
  // With eval_mean_policy: the mean is evaluated with Gaussian noise of this sd (action units)
  // at every state instead of none (FixedVariancePolicy): a learned mean scored with a given
  // noise, to compare policies whose noise differs. 0: none (MeanPolicy).
  double eval_mean_noise_std = 0.0;
  uint64_t seed = 1;                // seeds the trials' roll-outs and the learners' features
  uint64_t eval_seed = 12345;       // the evaluation roll-outs' seed, fixed across everything
  // Standard deviation of the exploratory policy, in action units; 0: the environment's
  // default (DefaultExplorationStd).
  double exploration_std = 0.0;
  // How the initial roll-outs explore:
  //   white     every action drawn independently: N(0, exploration_std^2), clipped.
  //   feedback  every initial roll-out runs its own random smooth state feedback a = f(s) + e,
  //             f a draw from a zero-mean Gaussian process with standard deviation
  //             exploration_std and the squared-exponential kernel of `exploration_bandwidths`
  //             (random Fourier features, kExplorationFeatures of them), e white noise of
  //             standard deviation exploration_std / 2; clipped. Consistent feedback pumps
  //             energy where white noise averages out.
  //   held      every initial roll-out draws N(0, exploration_std^2) once every
  //             `exploration_hold` steps and holds it in between (piecewise-constant noise,
  //             clipped): sustained pushes in one direction for about a quarter swing, which
  //             white noise of the same size averages out step by step.
  std::string exploration = "white";
  // Steps a `held` draw is kept (>= 1; 1 is white noise); 0: the environment's default
  // (DefaultExplorationHold). Only with exploration == "held".
  int exploration_hold = 0;
  // Per state dim, for `feedback` (angles on their (cos, sin) chord); empty: the environment's
  // default (DefaultExplorationBandwidths).
  std::vector<double> exploration_bandwidths;
  int max_steps = 2000;  // cap on the steps of one roll-out

  // Everything but the seed, which each trial derives from `seed` and its index.
  LearnerOptions learner;

  // Every field checked (also that the environment exists and matches the learner's layout);
  // InvalidArgument naming the field and the value.
  absl::Status Validate() const;
};

// The documented defaults for an environment (see experiment.cc for the reasons):
//   pendulum  L = 500 for V, psi and the policy, eps = 0.5, gamma from the environment,
//             theta periodic, every hyper-parameter searched (Sec. 2.6), V's range around each
//             window's medians (value_range_from_window), the policy's noise then set in
//             sample (policy_noise_in_sample), exploration 30 Nm: white noise from `uniform`,
//             held for 6 steps (DefaultExplorationHold) from `down`.
//   reaching  L = 500, eps = 0.5, both angles periodic, searched hyper-parameters, the
//             policy's noise then set in sample (policy_noise_in_sample), exploration
//             25 rad/s^2 (half the bound).
//   puddle    L = 500, eps = 0.5, the 400 pixels in one bandwidth group, V's bandwidth fixed at
//             0.5 (Sec. 3.6: half the maximal pixel intensity), l2 term 1e-9 on alpha (Sec.
//             3.6), the other hyper-parameters searched, exploration 1 (the action bound).
//   robot     (registered by robot_bridge/) the policy's noise set in sample
//             (policy_noise_in_sample), exploration 1 N m; from vision also the dual on the
//             PCA projection and V's bandwidths fixed at 0.5, 1.4, 4.0 (Sec. 3.8).
// An empty init is replaced by the environment's default's name (pendulum "uniform", reaching
// "stretched", puddle "uniform"). InvalidArgument for an unknown environment or init.
absl::StatusOr<ExperimentOptions> DefaultExperimentOptions(const std::string& env,
                                                           const std::string& init = "");
// The learner layout (state dims, periodic dims, bandwidth groups, bounds, gamma) of `env` and
// the per-environment settings above.
LearnerOptions DefaultLearnerOptions(const Environment& env);
// The exploratory policy's standard deviation for an environment name (0 for unknown names).
double DefaultExplorationStd(const std::string& env);
// The exploration mode of an experiment: "held" for the pendulum from `down` (hanging; see
// experiment.cc), "white" for every other environment and start distribution.
std::string DefaultExploration(const std::string& env, const std::string& init);
// The steps one `held` exploration draw is kept for an environment name (1 if unknown).
int DefaultExplorationHold(const std::string& env);
// The steps `o`'s held draws are kept: o.exploration_hold, or the environment's default.
int ExplorationHold(const ExperimentOptions& o);
// The state bandwidths of `feedback` exploration for an environment name (empty if unknown).
std::vector<double> DefaultExplorationBandwidths(const std::string& env);
// Random features of one `feedback` exploratory policy.
inline constexpr int kExplorationFeatures = 200;
// One exploratory policy of `o` for `env`: the white-noise one, (feedback) a fresh random
// state feedback drawn from `rng`, or (held) a fresh HeldDrawPolicy around the white-noise one,
// seeded from `rng`. That one is stateful (its draws follow its own calls, one per step of the
// roll-out loop), so it serves one roll-out at a time, on one thread.
// InvalidArgument for a bad exploration setting.
absl::StatusOr<std::shared_ptr<const Policy>> DrawExploratoryPolicy(const ExperimentOptions& o,
                                                                    const Environment& env,
                                                                    Rng& rng);
// --min_policy_noise_std: 0 leaves `o` alone; a finite s > 0 sets the floor on the policy's
// noise variance to s^2; anything else is INVALID_ARGUMENT naming the flag and the value.
absl::Status ApplyMinPolicyNoiseStd(double std_floor, LearnerOptions* o);
// --value_cv: td | td-predicted | dual | returns | lstd | td-abs (ValueCvCriterion); anything
// else is INVALID_ARGUMENT naming the flag, the value and the valid ones.
absl::Status ApplyValueCvCriterion(const std::string& name, LearnerOptions* o);
// Sets o->transition_model from its name ("embedding", "samples"); InvalidArgument lists the
// valid names.
absl::Status ApplyTransitionModel(const std::string& name, LearnerOptions* o);
// --value_feature_draw / --embedding_feature_draw: "" leaves `o` alone (the experiment's
// default), "iid" or "halton" sets o->value_feature_draw / o->embedding_feature_draw
// (FeatureDraw::kIid, kHaltonPaired); anything else is INVALID_ARGUMENT naming the flag, the
// value and the valid ones.
absl::Status ApplyValueFeatureDraw(const std::string& name, LearnerOptions* o);
absl::Status ApplyEmbeddingFeatureDraw(const std::string& name, LearnerOptions* o);
// --policy_noise: "" leaves `o` alone (the experiment's default), "cv" is Sec. 2.6's held-out
// likelihood alone, "in-sample" sets o->policy_noise_in_sample; anything else is
// INVALID_ARGUMENT naming the flag, the value and the valid ones.
absl::Status ApplyPolicyNoiseEstimate(const std::string& name, LearnerOptions* o);
// --value_range: "" leaves `o` alone (the experiment's default), "first" keeps V's search range
// around the first window's median distances, "window" around each window's
// (o->value_range_from_window); anything else is INVALID_ARGUMENT naming the flag, the value
// and the valid ones.
absl::Status ApplyValueRange(const std::string& name, LearnerOptions* o);

// The --value_bandwidth spec applied to `o`: "" leaves `o` alone; "0" searches V's bandwidths
// (Sec. 2.6 TD-error CV); one value > 0 fixes every bandwidth group at it; one comma-separated
// value > 0 per group (o->num_groups()) fixes each. Anything else is INVALID_ARGUMENT naming
// the spec and the offending part.
absl::Status ApplyValueBandwidthSpec(const std::string& spec, LearnerOptions* o);
// --action_bandwidth and --embedding_regularizer applied to `o`: both empty leaves `o` alone;
// both given fixes the embedding's action bandwidths (one value for every action dim, or one
// per dim) and l_C (> 0) and turns the embedding search off. One without the other, or a value
// that is not a finite number > 0, is INVALID_ARGUMENT naming the flag and the value.
// The --policy_bandwidth spec: "" leaves `o` alone; one value > 0 (every group) or one per
// bandwidth group fixes the policy's state bandwidths (prior and noise still searched);
// anything else is INVALID_ARGUMENT naming the flag and the value.
absl::Status ApplyPolicyBandwidthSpec(const std::string& spec, LearnerOptions* o);
// --exploration, --exploration_bandwidth and --exploration_hold: `mode` white | feedback |
// held, or empty (keep o->exploration, the experiment's default); `bandwidths` empty (the
// environment's default) or a comma-separated list of one value per state dim (> 0), only with
// feedback; `hold` 0 (the environment's default) or >= 1 steps, only with held (the mode given
// or kept). Anything else is INVALID_ARGUMENT naming the flag and the value; `o` is left
// unchanged then.
absl::Status ApplyExplorationSpec(const std::string& mode, const std::string& bandwidths,
                                  ExperimentOptions* o, int hold = 0);
absl::Status ApplyEmbeddingSpec(const std::string& action_bandwidth,
                                const std::string& regularizer, LearnerOptions* o);
// --policy_noise_std and --policy_prior_std applied to `o`: both 0 leaves `o` alone; both > 0
// fixes the policy's noise variance (1/beta of Eq. 15) and its weights' prior variance
// (1/alpha) at their squares and turns the policy search off, which needs the policy's
// bandwidths fixed too (--policy_bandwidth). One without the other, a value that is not a
// finite number > 0, or no fixed bandwidths is INVALID_ARGUMENT naming the flag and value.
absl::Status ApplyPolicyVarianceSpec(double noise_std, double prior_std, LearnerOptions* o);
// --policy_ridge_factor applied to `o`: 0 leaves it alone (1, i.e. l_2 = l / prior variance);
// a finite number > 0 sets the regression-based sparse GP's l_2 factor (Sec. 2.7), the start
// of its search when the policy search is on (then clamped into [range^-8, range^4]), its value
// when it is off. Only `o->method` kSparseRegression uses it, so any other method, like a value
// that is not a finite number > 0, is INVALID_ARGUMENT naming the flag; `o` is unchanged then.
absl::Status ApplyPolicyRidgeFactor(double factor, LearnerOptions* o);

// Task metrics of one evaluation, from the simulator's true states (NaN where not applicable).
struct TaskMetrics {
  // reaching (the target): the mean distance of the end-effector to x_des over the last
  // half of the evaluation roll-outs' steps, i.e. over the states in which steps floor(T/2) ..
  // T-1 of every roll-out were taken, pooled (each step counts once).
  double reaching_distance = std::numeric_limits<double>::quiet_NaN();
  // reaching: the same per roll-out, then averaged over the roll-outs. Short roll-outs weigh as
  // much as long ones, so it cannot fall below 0.04 * 2.06 (a one-step roll-out's last half is
  // its start state); the reference controller scores 0.21 here at 0.1 s (0.041 pooled).
  double reaching_distance_per_rollout = std::numeric_limits<double>::quiet_NaN();
  // puddle: the fraction of evaluation roll-outs that enter the goal region (x + y >= 1.8).
  double goal_fraction = std::numeric_limits<double>::quiet_NaN();
  // robot: the fraction of evaluation roll-outs whose joint angle (state column 0) is within
  // 0.3 rad of upright after each of their last 10 steps (issue 5's criterion).
  double upright_fraction = std::numeric_limits<double>::quiet_NaN();
  // robot: the fraction whose joint angle comes within 0.3 rad of upright after any step (the
  // roll-out got there, whether or not it stayed): how often exploration finds the reward.
  double reached_fraction = std::numeric_limits<double>::quiet_NaN();
};

// The mean of each metric over `metrics` (NaN stays NaN: a metric that does not apply; an empty
// list gives all NaN).
TaskMetrics MeanTaskMetrics(const std::vector<TaskMetrics>& metrics);

struct Evaluation {
  double mean_reward = 0.0;  // per step over all evaluation roll-outs (MeanRewardPerStep)
  int transitions = 0;
  TaskMetrics metrics;
};

// Runs `policy` on `options.eval_rollouts` roll-outs from Rng(options.eval_seed) in `env`.
absl::StatusOr<Evaluation> EvaluatePolicy(Environment& env, const Policy& policy,
                                          const ExperimentOptions& options);

// The evaluation (same roll-outs, seed and metrics as EvaluatePolicy) of the environment's
// hand-written reference controller, for reading learned scores against what the task allows:
// reaching (ReachingReferencePolicy) and puddle (PuddleReferencePolicy) have one, both
// deterministic; NOT_FOUND for the others. noise_std > 0 adds Gaussian action noise of that
// std to the reaching controller (a yardstick: what a good controller scores with that much
// noise, read against a learned stochastic policy's); InvalidArgument for puddle's, which has
// none.
absl::StatusOr<Evaluation> EvaluateReference(const ExperimentOptions& options,
                                             double noise_std = 0.0);
// A comma-separated list of finite numbers, each >= 0 (allow_zero) or > 0: a flag's value,
// INVALID_ARGUMENT naming `flag`, the whole value and the bad part otherwise.
absl::StatusOr<std::vector<double>> ParseNumberList(const char* flag, const std::string& spec,
                                                    bool allow_zero);
// --reference_noise_std: "" is none; else a comma-separated list of finite stds >= 0.
absl::StatusOr<std::vector<double>> ParseReferenceNoiseStds(const std::string& spec);

// One row of the learning curve: what the CSV holds (first block) plus diagnostics.
struct IterationRecord {
  int trial = 0;        // 0-based
  int iteration = 0;    // 0: the exploratory policy; k >= 1: after the k-th update
  int rollouts = 0;     // roll-outs performed so far in the trial (0 at iteration 0)
  int transitions = 0;  // transitions in the window of the update (0 at iteration 0)
  double eval_mean_reward = 0.0;
  // Of the update's dual; NaN at iteration 0 and when the dual had no feasible solution.
  double eta = std::numeric_limits<double>::quiet_NaN();
  double kl = std::numeric_limits<double>::quiet_NaN();
  double ess = std::numeric_limits<double>::quiet_NaN();
  double update_seconds = 0.0;  // wall time of Learner::Update

  // Not in the CSV.
  bool policy_updated = false;  // a new policy came out of this iteration's update
  std::string dual_message;     // the solver's reason when it found no feasible solution
  // Transitions the update used: `transitions`, or the subset of --method=subsample.
  int used_transitions = 0;
  double window_mean_reward = std::numeric_limits<double>::quiet_NaN();  // over those
  double policy_noise_std = std::numeric_limits<double>::quiet_NaN();  // sqrt(1/beta)
  // KL(new policy || policy before the update), averaged over the window's states
  // (MeanPolicyKl, client/runtime/policy_divergence.h): how far the fitted policy moved, next
  // to the sample weights' kl; NaN when no policy came out or it has no finite value.
  double policy_kl = std::numeric_limits<double>::quiet_NaN();
  PhaseSeconds seconds;
  HyperParameters hyper;  // the values the update used (empty at iteration 0)
  int dual_dimension = 0;  // dimension of alpha after the rank reduction / PCA (0 at iteration 0)
  bool update_basis_fallback = false;  // UpdateDiagnostics::update_basis_fallback
  TaskMetrics metrics;
  // With ExperimentOptions::eval_mean_policy: the same evaluation of the policy's mean (NaN
  // without it).
  double mean_policy_eval_reward = std::numeric_limits<double>::quiet_NaN();
  TaskMetrics mean_policy_metrics;
  double mean_policy_noise_std = 0.0;  // ExperimentOptions::eval_mean_noise_std
};

struct TrialResult {
  std::vector<IterationRecord> records;        // iterations 0..N
  std::shared_ptr<const Policy> final_policy;  // the policy evaluated last
};

using ProgressCallback = std::function<void(const IterationRecord&)>;

// One trial (index `trial`, 0-based). Errors from the options, the roll-outs or the learner.
absl::StatusOr<TrialResult> RunTrial(const ExperimentOptions& options, int trial,
                                     const ProgressCallback& progress = nullptr);

// Trials first_trial .. first_trial + trials - 1 in sequence; `progress` is called after every
// iteration's evaluation.
absl::StatusOr<std::vector<TrialResult>> RunExperiment(const ExperimentOptions& options,
                                                       const ProgressCallback& progress = nullptr);

// The records of every trial, in trial then iteration order.
std::vector<IterationRecord> AllRecords(const std::vector<TrialResult>& trials);

// The progress line printed per iteration, e.g.
// "trial 0 iter 3/20: roll-outs 50, window 1462 transitions | eval -45.21 | eta 12.3 kl 0.5
//  ess 812 | noise sd 3.1 | update 3.21 s (search 2.10 dual 0.50)".
std::string FormatProgress(const IterationRecord& record, int iterations);
// The hyper-parameters of an update on one line, e.g. "V bw [0.81 3.2] | a bw [12] l_C 0.03 |
// policy bw [0.9 2.8] prior var 210 noise var 95", with " ridge factor F" after it when the
// regression-based sparse GP's l_2 factor is not 1.
std::string FormatHyper(const HyperParameters& hyper);
// A reward (or a reward's standard error) for a progress or summary line: two decimals, as
// "-19.32", except that a nonzero value below 0.005 in magnitude keeps two significant digits
// ("0.00012"), so the robot's small rewards do not all print as 0.00.
std::string FormatReward(double reward);
// The task metrics that apply, e.g. "goal reached in 87% of evaluation roll-outs"; empty if none.
std::string FormatMetrics(const TaskMetrics& metrics);
// " with noise sd X" for a mean-policy evaluation with noise (eval_mean_noise_std), else "".
std::string MeanPolicyNoiseLabel(double noise_std);

}  // namespace reps

#endif  // REPS_SIM_EXPERIMENT_H_
