// reps-experiment: the paper's offline protocol (Sec. 3.1) with the learner linked directly
// (sim/experiment.h), writing the learning-curve CSV and PNGs; or, with --csv_in, a plot of
// several existing CSVs in one figure (e.g. eps in {0.05, 0.5, 5}, Fig. 2b).
// Flag names use underscores (Abseil); dashes in flag names are accepted too and translated
// before parsing, so --plot-policy=FILE works as --plot_policy=FILE.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/container/flat_hash_set.h"
#include "absl/flags/flag.h"
#include "absl/flags/reflection.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "client/cli/help_flags.h"
#include "client/plot/canvas.h"
#include "robot_bridge/robot_environment.h"
#include "server/learner/malloc_tuning.h"
#include "sim/experiment.h"
#include "sim/experiment_csv.h"
#include "sim/experiment_plots.h"

ABSL_FLAG(std::string, env, "pendulum",
          "Environment: pendulum | reaching | puddle | robot (the simulated camera robot of "
          "Sec. 3.8 through the bridge's preprocessing and App. C feedback; --init=vision | "
          "joints, optionally :paper | :sim-tuned | :sim-envelope | :servo (the default feedback: "
          "App. C in the simulated drive's 1 ms servo loop); use "
          "--features=1000 --epsilon=0.8 for the paper's settings).");
ABSL_FLAG(std::string, init, "",
          "Initial-state distribution. pendulum: uniform (theta uniform, at rest; the default) | "
          "down (hanging at rest). reaching: stretched (the only start), optionally "
          "stretched:DT for a control period of DT seconds (default 0.1). puddle: uniform "
          "(uniform outside the goal; the only start). robot: the "
          "observation, feedback and start angles, "
          "OBSERVATION[:FEEDBACK[:STARTS[:JITTER[:SCALE[:DISTURBANCE]]]]], empty parts their "
          "defaults "
          "(vision:servo:hanging:3 and SCALE 1/255 ~ 0.0039216; STARTS hanging | spread | "
          "angles in radians separated by '/', e.g. joints::-0.3/0/0.3; JITTER the camera's "
          "frame jitter bound in ms, e.g. joints:::0 for no transition noise; SCALE the vision "
          "features' units per 8-bit intensity level, e.g. vision::::0.196078 for 50/255; "
          "DISTURBANCE the sd of an external torque on the simulated rod in N m, redrawn every "
          "100 ms, e.g. joints:::::0.1 (default 0: the frame timing is the only transition "
          "noise)). "
          "Empty: the environment's default.");
ABSL_FLAG(std::string, eval_init, "",
          "The evaluation roll-outs' initial-state distribution, in --init's terms (same "
          "observation layout and action bounds), e.g. learn from --init=uniform and score from "
          "--eval_init=down, or --init=joints::spread --eval_init=joints. Empty: --init.");
ABSL_FLAG(std::string, method, "rff",
          "rff: random Fourier features (Sec. 2.7) | exact: exact kernels (Sec. 2.2-2.5, "
          "O(n^3) in the window's transitions, slow) | rff-exact-dual: the Sec. 2.6 searches "
          "and the policy on random features, the update's own dual on exact kernels (one "
          "O(n^3) build per update; LearnerMethod::kFeaturesExactDual) | subsample: Sec. "
          "3.3's sub-sampling baseline, exact kernels on --features transitions drawn at random "
          "from the window at every update, the rest ignored (LearnerMethod::kSubsample) | "
          "nystrom-dual: as rff, but V's and the embedding's features are Nystrom features at "
          "--features (or --value_features / --embedding_features) window states / "
          "state-actions drawn at every update (Sec. 2.7's "
          "sparsification; LearnerMethod::kNystromDual); the policy stays on random features | "
          "rbf-grid: Sec. 3.2's feature-based REPS with fixed basis functions (Fig. 2a's "
          "baseline): as nystrom-dual, but V's and the embedding's centres are a regular grid of "
          "--grid_points per dim, fixed at the first update (angles: the circle; other state "
          "dims: the first window's range; actions: their bounds; LearnerMethod::kRbfGrid) | "
          "spgp, plv, sparse-gp: Sec. 2.7's sparse GP policies (Fig. 5's SPGP, LPV and "
          "regression-based 'Sparse'): nystrom-dual's dual, the policy a weighted sparse GP on "
          "--features (or --policy_features) window states drawn at every update, its "
          "bandwidths, prior and noise by two-fold CV (Sec. 3.7). Offline only: their "
          "policies are not feature policies.");
ABSL_FLAG(int, grid_points, 10,
          "--method=rbf-grid: grid points per dimension, in [2, 100]: V's basis has "
          "grid_points^(state dims) centres, the embedding's grid_points^(state + action dims), "
          "at most 4000 (the paper's pendulum grid: 10 x 10 x 10, Sec. 3.5). The policy keeps "
          "--features (or --policy_features) random features.");
ABSL_FLAG(int, features, 500,
          "L, the number of random Fourier features of each of the three maps (V, the "
          "embedding's psi(s, a), the policy). Used by --method=rff and rff-exact-dual (and "
          "nystrom-dual: its inducing inputs for V and the embedding; spgp, plv, sparse-gp: the "
          "inducing inputs of all three; rbf-grid: the policy's "
          "alone, V's and the embedding's centres being --grid_points'); with "
          "--method=subsample the number of transitions kept per update (the paper's 'number "
          "of features or inducing inputs', Sec. 3.7).");
ABSL_FLAG(int, value_features, 0,
          "L of V's map alone, where it should differ from --features (a diagnostic: what "
          "each map's rank costs); 0: --features.");
ABSL_FLAG(int, embedding_features, 0,
          "L of the embedding's psi(s, a) alone (as --value_features); 0: --features.");
ABSL_FLAG(int, policy_features, 0,
          "L of the policy's map alone (as --value_features); 0: --features.");
ABSL_FLAG(std::string, value_feature_draw, "",
          "How V's random Fourier features draw their frequencies (--method=rff, "
          "rff-exact-dual): iid (the paper's: independent Gaussian frequencies and uniform "
          "phases) | halton (randomised "
          "quasi-Monte Carlo frequencies in sine/cosine pairs: a smaller kernel error at the same "
          "L in low dims; at most 12 transformed input dims). Empty: the experiment's default.");
ABSL_FLAG(std::string, embedding_feature_draw, "",
          "The same for the embedding's psi(s, a) (as --value_feature_draw). The policy's map "
          "is always iid: workers rebuild it from its seed.");
ABSL_FLAG(double, epsilon, 0.5, "The KL bound of each update (Eq. 4).");
ABSL_FLAG(int, trials, 10, "Independent trials (different roll-out and feature seeds).");
ABSL_FLAG(int, first_trial, 0,
          "Index of the first trial: runs trials --first_trial .. --first_trial + --trials - 1, "
          "each exactly as in a run from trial 0 with the same --seed (e.g. --first_trial=4 "
          "--trials=1 reruns trial 4 alone). The CSV and the progress lines keep the index.");
ABSL_FLAG(int, iterations, 20, "NP-REPS updates per trial.");
ABSL_FLAG(uint64_t, seed, 1,
          "Seeds every trial's roll-outs and learner (trial t uses streams derived from seed "
          "and t).");
ABSL_FLAG(uint64_t, eval_seed, 12345,
          "Seed of the evaluation roll-outs: the same for every iteration, trial and method, and "
          "never learned from.");
ABSL_FLAG(double, exploration_std, 0.0,
          "Standard deviation of the initial exploratory policy (clipped to the action bounds; "
          "--exploration=white: zero mean; feedback: that of the random function f). 0: the "
          "environment's default (pendulum 30 Nm, reaching 25 rad/s^2, puddle 1).");
ABSL_FLAG(std::string, exploration, "",
          "How the initial roll-outs explore; empty: the experiment's default (held for the "
          "pendulum from --init=down, white otherwise): white (every action drawn independently "
          "with --exploration_std) | feedback (every initial roll-out runs its own random "
          "smooth state feedback f(s), a Gaussian-process draw of standard deviation "
          "--exploration_std, plus white noise of half that; clipped) | held (every initial "
          "roll-out draws N(0, --exploration_std^2) once every --exploration_hold steps and "
          "holds it; clipped).");
ABSL_FLAG(int, exploration_hold, 0,
          "Steps one --exploration=held draw is kept (>= 1). 0: the environment's default "
          "(pendulum 6, i.e. 0.3 s; others 1).");
ABSL_FLAG(std::string, exploration_bandwidth, "",
          "State bandwidths of --exploration=feedback's random functions, one per state dim "
          "(angles on their (cos, sin) chord), e.g. 1,4. Empty: the environment's default "
          "(pendulum 1,4; reaching 1,1,4,4).");
ABSL_FLAG(int, initial_rollouts, 30,
          "Roll-outs of the exploratory policy before the first update.");
ABSL_FLAG(int, rollouts_per_iteration, 10,
          "Roll-outs with the current policy before every later update.");
ABSL_FLAG(int, window_rollouts, 30, "The newest roll-outs each update learns from.");
ABSL_FLAG(int, eval_rollouts, 100, "Evaluation roll-outs of the stochastic policy per iteration.");
ABSL_FLAG(std::string, reference_noise_std, "",
          "Comma-separated action-noise stds: before learning, also evaluate the hand-written "
          "reference controller (reaching only) with Gaussian action noise of each std on the "
          "evaluation roll-outs: a yardstick (what a good controller scores with that much "
          "noise) to read a learned stochastic policy's score (and its noise sd, in the "
          "progress lines) against.");
ABSL_FLAG(bool, eval_mean, false,
          "Also evaluate the policy's mean (no exploration noise) on the same evaluation "
          "roll-outs after every iteration: shown in the progress lines and the summary, not in "
          "the CSV or the plot (which stay the stochastic policy's, the protocol's measure).");
ABSL_FLAG(double, eval_mean_noise_std, 0.0,
          "With --eval_mean: evaluate the mean with Gaussian action noise of this sd at every "
          "state instead of none (policies whose noise differs, compared at one noise level). "
          "0: no noise.");
ABSL_FLAG(bool, search, true,
          "Choose hyper-parameters by the Sec. 2.6 cross-validation searches. false: keep the "
          "starting values (median heuristic).");
ABSL_FLAG(std::string, value_bandwidth, "",
          "Bandwidths of V's state kernel: one value for every bandwidth group, or a "
          "comma-separated value per group (pendulum: theta, theta_dot, e.g. 0.5,3). Empty: the "
          "environment's default (searched); 0: search it "
          "(Sec. 2.6 TD-error CV, starting from the median heuristic); > 0: fix it.");
ABSL_FLAG(std::string, action_bandwidth, "",
          "Fix the embedding's action bandwidth (one value, or one per action dim, e.g. 10); "
          "needs --embedding_regularizer. Empty: searched (Sec. 2.6 embedding CV).");
ABSL_FLAG(std::string, embedding_regularizer, "",
          "Fix l_C of Eq. 10 (> 0, e.g. 0.1); needs --action_bandwidth. Empty: searched.");
ABSL_FLAG(std::string, value_cv, "td",
          "The held-out criterion of V's bandwidth search (two folds by roll-out by default): "
          "td (Sec. 2.6: mean squared TD error with V at the observed s') | td-predicted (with the "
          "embedding's E[V(s') | s, a] instead) | dual (the dual g of Eq. 11 at the training "
          "fold's eta and alpha on the held-out Bellman errors) | returns (a least-squares fit of "
          "V's basis to the Monte-Carlo returns to the reset, its held-out squared error) | lstd "
          "(the LSTD fixed point of V's basis on the training fold, its held-out mean squared TD "
          "error) | td-abs (td's TD error, its mean absolute value).");
ABSL_FLAG(std::string, transition_model, "embedding",
          "The expected next value in the Bellman errors: embedding (Eq. 9-10, the paper's "
          "NP-REPS, l_C and action bandwidths searched when the embedding search is on) | "
          "samples (the observed successor itself: the sample-based model of Sec. 3.4 and "
          "Fig. 1, exact for the deterministic reaching task; no embedding, no embedding "
          "search; needs --value_cv=td, td-abs, returns or lstd).");
ABSL_FLAG(int, value_cv_folds, reps::LearnerOptions{}.value_cv_folds,
          "Folds of V's bandwidth CV, >= 2 (LearnerOptions::value_cv_folds; the paper's is 2; "
          "by roll-out, capped at the window's roll-out count, or by transition with "
          "--value_cv_by_transition).");
ABSL_FLAG(int, value_cv_scored_folds, reps::LearnerOptions{}.value_cv_scored_folds,
          "Of --value_cv_folds, hold out only the first this many (each still trains on all the "
          "others; LearnerOptions::value_cv_scored_folds); 0: all.");
ABSL_FLAG(bool, value_cv_by_transition, false,
          "V's bandwidth CV draws its folds by transition (step i in fold i mod "
          "--value_cv_folds) instead of by roll-out (LearnerOptions::value_cv_by_transition).");
ABSL_FLAG(bool, value_bandwidth_from_policy, false,
          "From the second update on, V's bandwidths are the previous update's searched policy "
          "bandwidths, V's own search skipped (LearnerOptions::value_bandwidths_from_policy).");
ABSL_FLAG(bool, value_bandwidth_common_scale, false,
          "V's bandwidth search varies one common factor of all groups instead of each group "
          "(LearnerOptions::value_bandwidth_common_scale).");
ABSL_FLAG(std::string, policy_bandwidth, "",
          "Fix the policy's state bandwidths: one value for every bandwidth group or one per "
          "group (pendulum: theta, theta_dot); the prior and noise variances are still searched. "
          "Empty: searched (Sec. 2.6 weighted likelihood CV).");
ABSL_FLAG(double, value_basis_ratio, 0.0,
          "V's basis: the principal components of its features with eigenvalue >= this ratio "
          "x the largest, in (0, 1). 0: the learner's default (1e-3).");
ABSL_FLAG(double, pca_min_ratio, 0.0,
          "With the PCA projection (the robot-vision set-up, Sec. 3.8): the dual keeps the "
          "principal components with eigenvalue >= this ratio x the largest, in (0, 1). 0: the "
          "learner's default (the paper's 5 %).");
ABSL_FLAG(double, update_value_basis_ratio, reps::LearnerOptions{}.update_value_basis_ratio,
          "> 0: the update's dual uses V's basis cut at this ratio, the TD-error CV of V's "
          "bandwidths keeps --value_basis_ratio (LearnerOptions::update_value_basis_ratio). "
          "0: one cut for both. Ignored with PCA (the robot-vision set-up).");
ABSL_FLAG(int, value_basis_components, 0,
          "Keep at most this many of V's leading principal components (a capacity that does "
          "not change with V's bandwidths during their search), >= 0. 0: no cap (the default).");
ABSL_FLAG(double, alpha_l2, -1.0,
          "The l2 term alpha_l2 |alpha|^2 added to the dual (Eq. 11; Sec. 3.6 uses 1e-9 for the "
          "puddle world), >= 0; in V's basis coordinates. -1: the environment's default (puddle "
          "1e-9, else 0).");
ABSL_FLAG(double, max_action_bandwidth, 0.0,
          "Cap the searched action bandwidths of the embedding at this many half action ranges "
          "(pendulum: 1 = 30 Nm); 0: no cap beyond the search range.");
ABSL_FLAG(double, max_policy_prior, reps::LearnerOptions{}.max_policy_prior_half_ranges,
          "Cap the searched policy prior's standard deviation at this many half action ranges "
          "(LearnerOptions::max_policy_prior_half_ranges); 0: no cap.");
ABSL_FLAG(int, search_sweeps, reps::LearnerOptions{}.search_sweeps,
          "Coordinate sweeps of each Sec. 2.6 search per update (each warm-started from the "
          "previous update's values), >= 1 (LearnerOptions::search_sweeps; the service "
          "config's hyper.search_sweeps).");
ABSL_FLAG(double, search_step_limit, reps::LearnerOptions{}.search_step_limit,
          "The factor by which a warm-started Sec. 2.6 search may move each value per update, "
          "> 1 (LearnerOptions::search_step_limit); values stay within --search_range of the "
          "first window's scales.");
ABSL_FLAG(double, search_range, reps::LearnerOptions{}.search_range,
          "Searched bandwidths stay within [s / R, s * R] of the first window's median "
          "distance s, the policy prior's variance within a factor R^2 of the mean squared "
          "action, the sparse-gp policy's l_2 factor within [R^-8, R^4]; > 1 "
          "(LearnerOptions::search_range, the service config's "
          "hyper.search_range; 3 since 2026-12-21, 10 before).");
ABSL_FLAG(int32_t, max_exact_transitions, reps::LearnerOptions{}.max_exact_transitions,
          "--method=exact and rff-exact-dual refuse a window of more transitions than this "
          "(their n x n kernel matrices: 8 n^2 bytes each, O(n^3) per update), checked on the "
          "window's mean + 3 sd before the run and on every real window; 0: no cap "
          "(LearnerOptions::max_exact_transitions, the service config's max_exact_transitions).");
ABSL_FLAG(std::string, value_range, "",
          "Around which median distances V's searched bandwidths stay within --search_range: "
          "first (the first window's, as every other search) | window (each window's own; "
          "LearnerOptions::value_range_from_window). Empty: the experiment's default (the "
          "pendulum window, the others first).");
ABSL_FLAG(double, max_periodic_bandwidth, 0.0,
          "Cap every searched state bandwidth (V's, the policy's, the embedding's own) of a "
          "periodic group (an angle, measured on (cos, sin), where no two angles are further "
          "apart than 2) at this value; 0: no cap beyond the search range.");
ABSL_FLAG(bool, separate_embedding_bandwidths, false,
          "Give the embedding's input state kernel (the state part of psi(s, a)) its own "
          "bandwidths, searched by the embedding CV with the action bandwidths and l_C (Sec. "
          "2.6), instead of V's, from which the search starts. With the embedding search off "
          "(--action_bandwidth) they are V's at every update: no change.");
ABSL_FLAG(double, min_policy_noise_std, 0.0,
          "Floor on the learned policy's noise standard deviation (a floor on exploration, in "
          "action units); 0: the learner's default, 1e-2 for action ranges of +-1 or wider and "
          "the same share of a narrower one (1e-2 x the largest half range).");
ABSL_FLAG(double, policy_noise_std, 0.0,
          "Fix the policy's noise standard deviation (sqrt(1/beta) of Eq. 15, action units); "
          "needs --policy_prior_std and --policy_bandwidth, and turns the policy search off. "
          "0: searched (Sec. 2.6 weighted likelihood CV).");
ABSL_FLAG(double, policy_prior_std, 0.0,
          "Fix the prior standard deviation of the policy's feature weights (sqrt(1/alpha) of "
          "Eq. 15; with z(s)^T z(s) ~ 1 also the mean's prior spread, action units); needs "
          "--policy_noise_std. 0: searched.");
ABSL_FLAG(double, policy_ridge_factor, 0.0,
          "--method=sparse-gp only: its l_2 (Sec. 2.7) as a multiple of l / prior variance, the "
          "start of its search (within [range^-8, range^4]), or its value with the policy "
          "search off (--policy_noise_std, --policy_prior_std). 0: 1.");
ABSL_FLAG(bool, fit_applied_actions, false,
          "Fit the policy to the applied (clipped) actions instead of the policy's Gaussian "
          "draws before clipping (the learner's behaviour before 2026-12-16; an ablation).");
ABSL_FLAG(std::string, policy_noise, "",
          "How the policy's noise variance is set after the Sec. 2.6 policy search: cv (the "
          "held-out likelihood's own choice) | in-sample (the weighted in-sample residual "
          "variance of the searched mean, the prior scaled so the mean stays the search's; "
          "LearnerOptions::policy_noise_in_sample; a hand-set noise, --policy_noise_std, stays). "
          "Empty: the experiment's default (the pendulum, reaching and the robot in-sample, the "
          "puddle world cv).");
ABSL_FLAG(bool, censored_policy_cv, false,
          "The policy search's held-out likelihood treats clipped steps as censored (the "
          "probability of a draw beyond the bound) instead of scoring the draw's density "
          "(LearnerOptions::censored_policy_cv). Ignored with --fit_applied_actions.");
ABSL_FLAG(int, policy_cv_folds, 0,
          "The policy search's folds by roll-out (LearnerOptions::policy_cv_folds): 0, the "
          "method's own (one per roll-out, Sec. 2.6; two for spgp, plv and sparse-gp, Sec. "
          "3.7); k >= 2: roll-out r in fold r mod k (one per roll-out when k exceeds the "
          "window's roll-outs). 1 and negative values are refused.");
ABSL_FLAG(bool, policy_cv_weighted_noise, false,
          "The policy search's held-out likelihood as the weighted GP's own (Eq. 16-17, D_ii = "
          "1/w_i): each held-out step's noise variance l / w_j, unweighted, instead of the "
          "likelihood raised to the power w_j (LearnerOptions::policy_cv_weighted_noise). Not "
          "with --censored_policy_cv.");
ABSL_FLAG(bool, print_hyper, false,
          "After every update, print the hyper-parameters it used (bandwidths, l_C, policy "
          "prior and noise variances, sparse-gp's l_2 factor when not 1) and the dimension of "
          "V's basis in the dual.");
ABSL_FLAG(std::string, csv, "",
          "Write the learning curve here (rewritten after every iteration): header "
          "trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,ess,update_seconds.");
ABSL_FLAG(std::string, plot, "",
          "Write a PNG of the mean eval reward over trials with +-2 standard errors. With "
          "--csv_in: the plot of those CSVs.");
ABSL_FLAG(std::string, plot_policy, "",
          "Write a PNG of the learned policy. pendulum: its mean over (theta, theta') with 15 "
          "noise-free trajectories of the mean policy from rest (Fig. 3). puddle: its mean move "
          "over the square (arrows) with noise-free mean-policy trajectories from a 4 x 4 grid "
          "of starts, on the reward map. reaching: the end-effector's distance to x_des over "
          "60 steps from the start without resets, for the policy's mean, the policy with its "
          "noise (20 roll-outs), the reference controller and the reference with the policy's "
          "noise sd. Other environments: refused.");
ABSL_FLAG(int, plot_policy_trial, -1,
          "Whose final policy --plot_policy draws (a trial index among those run); -1: the first "
          "trial run (--first_trial).");
ABSL_FLAG(std::string, plot_x, "rollouts", "x axis of --plot: rollouts | iterations.");
ABSL_FLAG(std::string, title, "", "Title of --plot. Empty: a description of the run.");
ABSL_FLAG(std::vector<std::string>, csv_in, {},
          "Comma-separated CSVs written by --csv: plot them as one curve each into --plot "
          "instead of running anything.");
ABSL_FLAG(int64_t, malloc_retain_mib, reps::kDefaultMallocRetainMib,
          reps::kMallocRetainMibHelp);
ABSL_FLAG(std::vector<std::string>, labels, {},
          "Comma-separated legend labels for --csv_in, one per file. Default: the file names.");

namespace reps {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

int Fail(const absl::Status& status) {
  std::fprintf(stderr, "reps-experiment: %s\n", std::string(status.message()).c_str());
  return 1;
}

// The names of the flags on the command line (after NormalizeFlagNames; "--nofoo" as "foo").
std::set<std::string>& GivenFlags() {
  static std::set<std::string> names;
  return names;
}

// --foo-bar[=v] -> --foo_bar[=v] for every argument before a bare "--"; their names go to
// GivenFlags().
std::vector<std::string> NormalizeFlagNames(int argc, char** argv) {
  std::vector<std::string> args(argv, argv + argc);
  for (size_t i = 1; i < args.size(); ++i) {
    std::string& a = args[i];
    if (a == "--") break;
    if (!absl::StartsWith(a, "-")) continue;
    const size_t start = a.find_first_not_of('-');
    const size_t end = std::min(a.find('='), a.size());
    for (size_t k = start; k < end && start != std::string::npos; ++k) {
      if (a[k] == '-') a[k] = '_';
    }
    if (start != std::string::npos && start < end) GivenFlags().insert(a.substr(start, end - start));
  }
  return args;
}

absl::StatusOr<CurveAxis> ParseCurveAxis(const std::string& s) {
  if (s == "rollouts") return CurveAxis::kRollouts;
  if (s == "iterations") return CurveAxis::kIterations;
  return absl::InvalidArgumentError(
      absl::StrCat("--plot_x '", s, "' is not valid; valid: rollouts, iterations"));
}

std::string BaseName(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  if (absl::EndsWith(name, ".csv")) name.resize(name.size() - 4);
  return name;
}

// "+- X (2 s.e., N trials)", or, for one trial, which has no standard error, "(1 trial, no
// standard error)" (before: "+- 0.00 (2 s.e., 1 trials)").
std::string SpreadText(double two_se, int trials, const char* se_label) {
  if (trials == 1) return "(1 trial, no standard error)";
  return absl::StrCat("+- ", FormatReward(two_se), " (", se_label, trials, " trials)");
}

// --csv_in runs nothing: a flag of a run given with it would have no effect, so it is refused
// (before, --env=foo --trials=0 --plot_policy=p.png were all ignored and p.png never written).
// Judged by the command line, so a flag given at its default value counts too.
absl::Status CheckOnlyPlotFlags() {
  static const absl::flat_hash_set<absl::string_view> kPlotFlags = {
      "csv_in", "labels", "plot", "plot_x", "title", "malloc_retain_mib"};
  const auto all = absl::GetAllFlags();
  std::vector<std::string> ignored;
  for (const std::string& given : GivenFlags()) {
    std::string name = given;
    if (all.find(name) == all.end() && absl::StartsWith(name, "no")) name = name.substr(2);
    const auto it = all.find(name);
    if (it != all.end() && absl::StrContains(it->second->Filename(), "reps_experiment_main") &&
        !kPlotFlags.contains(name)) {
      ignored.push_back(absl::StrCat("--", name));
    }
  }
  if (ignored.empty()) return absl::OkStatus();
  std::sort(ignored.begin(), ignored.end());
  return absl::InvalidArgumentError(absl::StrCat(
      "--csv_in plots CSVs and runs nothing, so ", absl::StrJoin(ignored, ", "),
      ignored.size() == 1 ? " has" : " have",
      " no effect here; leave ", ignored.size() == 1 ? "it" : "them",
      " out (with --csv_in: --labels, --plot, --plot_x, --title)"));
}

int PlotCsvs(const std::vector<std::string>& files, std::vector<std::string> labels,
             CurveAxis axis) {
  if (absl::Status s = CheckOnlyPlotFlags(); !s.ok()) return Fail(s);
  const std::string out = absl::GetFlag(FLAGS_plot);
  if (out.empty()) return Fail(absl::InvalidArgumentError("--csv_in needs --plot=FILE.png"));
  if (!labels.empty() && labels.size() != files.size()) {
    return Fail(absl::InvalidArgumentError(
        absl::StrCat("--labels has ", labels.size(), " entries but --csv_in has ", files.size())));
  }
  for (size_t i = 0; i < labels.size(); ++i) {
    if (labels[i].empty()) {
      return Fail(absl::InvalidArgumentError(absl::StrCat(
          "--labels: label ", i + 1, " (for ", files[i], ") is empty; give each curve a name")));
    }
  }
  std::vector<CurveSummary> curves;
  for (size_t i = 0; i < files.size(); ++i) {
    absl::StatusOr<std::vector<IterationRecord>> records = ReadExperimentCsv(files[i]);
    if (!records.ok()) return Fail(records.status());
    absl::StatusOr<CurveSummary> c =
        SummarizeCurve(*records, labels.empty() ? BaseName(files[i]) : labels[i]);
    if (!c.ok()) return Fail(c.status());
    std::printf("%s: %d iterations; final mean %s %s\n", c->label.c_str(), c->iterations.back(),
                FormatReward(c->mean.back()).c_str(),
                SpreadText(c->two_se.back(), c->trials.back(), "2 s.e., ").c_str());
    // Said, not refused: a curve over trials that stop at different iterations, or iterations
    // that mix runs of other protocols, averages what it has.
    const auto [fewest, most] = std::minmax_element(c->trials.begin(), c->trials.end());
    if (*fewest != *most) {
      const size_t k = static_cast<size_t>(fewest - c->trials.begin());
      std::printf("  note: %s: not every trial has every iteration (iteration %d: %d of %d "
                  "trials); each point is the mean over the trials that have it\n",
                  files[i].c_str(), c->iterations[k], *fewest, *most);
    }
    std::map<int, std::pair<int, int>> rollouts;  // iteration -> (fewest, most) roll-outs
    for (const IterationRecord& r : *records) {
      auto [it, fresh] = rollouts.emplace(r.iteration, std::make_pair(r.rollouts, r.rollouts));
      it->second.first = std::min(it->second.first, r.rollouts);
      it->second.second = std::max(it->second.second, r.rollouts);
    }
    for (const auto& [iteration, range] : rollouts) {
      if (range.first != range.second) {
        std::printf("  note: %s: iteration %d has trials with %d and with %d roll-outs (runs of "
                    "different protocols?); --plot_x=rollouts plots their mean\n",
                    files[i].c_str(), iteration, range.first, range.second);
        break;
      }
    }
    curves.push_back(*std::move(c));
  }
  CurvePlotOptions po;
  po.x = axis;
  po.title = absl::GetFlag(FLAGS_title);
  if (absl::Status s = WriteLearningCurvePlot(curves, po, out); !s.ok()) return Fail(s);
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

// Which Sec. 2.6 searches run and what is fixed, for the header line.
std::string SearchesText(const LearnerOptions& l) {
  const auto list = [](const std::vector<double>& v) {
    return v.empty() ? std::string("median heuristic") : absl::StrJoin(v, ",");
  };
  const std::string l_c = l.hyper.embedding_regularizer > 0
                              ? absl::StrCat(l.hyper.embedding_regularizer)
                              : std::string("default");
  const std::string embedding =
      l.transition_model == TransitionModel::kSamples
          ? std::string("none (samples: the observed successors)")
      : l.optimize_embedding
          ? absl::StrCat(l.separate_embedding_state_bandwidths ? "yes (own state bandwidths"
                                                               : "yes (V's state bandwidths",
                         l.max_action_bandwidth_half_ranges > 0
                             ? absl::StrCat(", action bandwidths <= ",
                                            l.max_action_bandwidth_half_ranges, " half ranges")
                             : std::string(),
                         ")")
          : absl::StrCat("no (action bandwidth ", list(l.hyper.action_bandwidths), ", l_C ", l_c,
                         ")");
  const std::string value =
      l.optimize_value_bandwidths
          ? absl::StrCat("yes (criterion ", ValueCvCriterionName(l.value_cv), ", ",
                         l.value_cv_folds,
                         l.value_cv_by_transition ? " folds by transition" : " folds by roll-out",
                         l.value_cv_scored_folds > 0 && l.value_cv_scored_folds < l.value_cv_folds
                             ? absl::StrCat(", ", l.value_cv_scored_folds, " of them scored")
                             : std::string(),
                         l.value_bandwidth_common_scale ? ", one common scale" : "",
                         l.value_bandwidths_from_policy
                             ? "; from the 2nd update the previous policy bandwidths"
                             : "",
                         ")")
          : absl::StrCat("no (", list(l.hyper.value_bandwidths),
                         l.value_bandwidths_from_policy
                             ? "; from the 2nd update the previous policy bandwidths"
                             : "",
                         ")");
  const std::string prior_cap =
      l.max_policy_prior_half_ranges > 0
          ? absl::StrCat("prior sd <= ", l.max_policy_prior_half_ranges, " half ranges")
          : std::string();
  const int folds = l.policy_cv_folds >= 2            ? l.policy_cv_folds
                    : FitsSparseGpPolicy(l.method) ? kSparsePolicyCvFolds
                                                   : 0;
  std::string policy_notes = prior_cap;
  auto add_note = [&policy_notes](const std::string& note) {
    policy_notes = policy_notes.empty() ? note : absl::StrCat(policy_notes, ", ", note);
  };
  if (folds >= 2) add_note(absl::StrCat(folds, " folds by roll-out"));
  if (l.method == LearnerMethod::kSparseRegression && l.optimize_policy) {
    add_note("the l_2 factor searched");
  }
  std::string policy = "no";
  if (l.optimize_policy && l.optimize_policy_bandwidths) {
    policy = policy_notes.empty() ? "yes" : absl::StrCat("yes (", policy_notes, ")");
  } else if (l.optimize_policy) {
    policy = absl::StrCat("prior and noise (bandwidths ", list(l.hyper.policy_bandwidths),
                          policy_notes.empty() ? "" : ", ", policy_notes, ")");
  }
  const std::string basis =
      l.pca ? absl::StrCat("PCA ", l.pca_min_ratio)
      : l.update_value_basis_ratio > 0
          ? absl::StrCat(l.value_basis_ratio, " for V's search, ", l.update_value_basis_ratio,
                         " for the update")
          : absl::StrCat(l.value_basis_ratio);
  return absl::StrCat("embedding ", embedding, ", V bandwidths ", value, ", policy ", policy,
                      l.max_periodic_bandwidth > 0
                          ? absl::StrCat(", periodic bandwidths <= ", l.max_periodic_bandwidth)
                          : std::string(),
                      l.policy_noise_in_sample ? ", policy noise by in-sample weighted ML"
                                               : "",
                      l.value_range_from_window ? ", V's range around each window's medians"
                                                : "",
                      "; V basis ratio ", basis);
}

int Run() {
  absl::StatusOr<CurveAxis> axis = ParseCurveAxis(absl::GetFlag(FLAGS_plot_x));
  if (!axis.ok()) return Fail(axis.status());
  if (!absl::GetFlag(FLAGS_csv_in).empty()) {
    return PlotCsvs(absl::GetFlag(FLAGS_csv_in), absl::GetFlag(FLAGS_labels), *axis);
  }
  const std::string env = absl::GetFlag(FLAGS_env);
  absl::StatusOr<ExperimentOptions> defaults =
      DefaultExperimentOptions(env, absl::GetFlag(FLAGS_init));
  if (!defaults.ok()) return Fail(defaults.status());
  ExperimentOptions o = *std::move(defaults);
  o.eval_init = absl::GetFlag(FLAGS_eval_init);  // checked by ExperimentOptions::Validate
  const std::string method = absl::GetFlag(FLAGS_method);
  {
    absl::StatusOr<LearnerMethod> m = ParseLearnerMethod(method);
    if (!m.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--", m.status().message())));
    o.learner.method = *m;
  }
  // Each map's L: its own flag (a diagnostic) where set, else --features; the learner
  // range-checks every count.
  const int features = absl::GetFlag(FLAGS_features);
  for (const auto& [flag, count] : {std::pair{&FLAGS_value_features, &o.learner.num_features_value},
                                    std::pair{&FLAGS_embedding_features,
                                              &o.learner.num_features_embedding},
                                    std::pair{&FLAGS_policy_features,
                                              &o.learner.num_features_policy}}) {
    const int own = absl::GetFlag(*flag);
    *count = own != 0 ? own : features;
  }
  o.learner.subsample_transitions = features;
  o.learner.grid_points = absl::GetFlag(FLAGS_grid_points);
  o.learner.epsilon = absl::GetFlag(FLAGS_epsilon);
  if (!absl::GetFlag(FLAGS_search)) {
    o.learner.optimize_embedding = o.learner.optimize_value_bandwidths = o.learner.optimize_policy =
        false;
  }
  if (absl::Status st =
          ApplyValueBandwidthSpec(absl::GetFlag(FLAGS_value_bandwidth), &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  if (absl::Status st =
          ApplyPolicyBandwidthSpec(absl::GetFlag(FLAGS_policy_bandwidth), &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  if (const double r = absl::GetFlag(FLAGS_value_basis_ratio); r != 0.0) {
    o.learner.value_basis_ratio = r;  // checked by LearnerOptions::Validate
  }
  if (const double r = absl::GetFlag(FLAGS_pca_min_ratio); r != 0.0) {
    if (!o.learner.pca) {
      return Fail(absl::InvalidArgumentError(absl::StrCat(
          "--pca_min_ratio=", r, " applies only with the PCA projection (--env=robot from "
          "vision); this experiment's dual has none (--value_basis_ratio cuts its basis)")));
    }
    o.learner.pca_min_ratio = r;  // checked by LearnerOptions::Validate
  }
  o.learner.value_basis_components = absl::GetFlag(FLAGS_value_basis_components);
  o.learner.update_value_basis_ratio = absl::GetFlag(FLAGS_update_value_basis_ratio);
  if (const double l2 = absl::GetFlag(FLAGS_alpha_l2); l2 != -1.0) {
    o.learner.alpha_l2 = l2;  // checked by LearnerOptions::Validate
  }
  o.learner.max_action_bandwidth_half_ranges = absl::GetFlag(FLAGS_max_action_bandwidth);
  o.learner.max_periodic_bandwidth = absl::GetFlag(FLAGS_max_periodic_bandwidth);
  o.learner.max_policy_prior_half_ranges = absl::GetFlag(FLAGS_max_policy_prior);
  o.learner.search_sweeps = absl::GetFlag(FLAGS_search_sweeps);
  o.learner.search_step_limit = absl::GetFlag(FLAGS_search_step_limit);
  o.learner.search_range = absl::GetFlag(FLAGS_search_range);
  o.learner.max_exact_transitions = absl::GetFlag(FLAGS_max_exact_transitions);
  o.learner.separate_embedding_state_bandwidths =
      absl::GetFlag(FLAGS_separate_embedding_bandwidths);
  // The options chosen by name; the first error (naming the flag and the valid names) stops.
  using NamedOption = absl::Status (*)(const std::string&, LearnerOptions*);
  const std::pair<NamedOption, std::string> named[] = {
      {ApplyTransitionModel, absl::GetFlag(FLAGS_transition_model)},
      {ApplyValueCvCriterion, absl::GetFlag(FLAGS_value_cv)},
      {ApplyValueRange, absl::GetFlag(FLAGS_value_range)},
      {ApplyPolicyNoiseEstimate, absl::GetFlag(FLAGS_policy_noise)},
      {ApplyValueFeatureDraw, absl::GetFlag(FLAGS_value_feature_draw)},
      {ApplyEmbeddingFeatureDraw, absl::GetFlag(FLAGS_embedding_feature_draw)},
  };
  for (const auto& [apply, name] : named) {
    if (absl::Status st = apply(name, &o.learner); !st.ok()) return Fail(st);
  }
  o.learner.value_cv_folds = absl::GetFlag(FLAGS_value_cv_folds);  // checked by Validate
  o.learner.value_cv_scored_folds = absl::GetFlag(FLAGS_value_cv_scored_folds);
  o.learner.value_cv_by_transition = absl::GetFlag(FLAGS_value_cv_by_transition);
  o.learner.value_bandwidths_from_policy = absl::GetFlag(FLAGS_value_bandwidth_from_policy);
  o.learner.value_bandwidth_common_scale = absl::GetFlag(FLAGS_value_bandwidth_common_scale);
  o.learner.fit_policy_to_draws = !absl::GetFlag(FLAGS_fit_applied_actions);
  o.learner.censored_policy_cv = absl::GetFlag(FLAGS_censored_policy_cv);
  o.learner.policy_cv_weighted_noise = absl::GetFlag(FLAGS_policy_cv_weighted_noise);
  o.learner.policy_cv_folds = absl::GetFlag(FLAGS_policy_cv_folds);
  if (absl::Status st =
          ApplyMinPolicyNoiseStd(absl::GetFlag(FLAGS_min_policy_noise_std), &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  if (absl::Status st = ApplyPolicyVarianceSpec(absl::GetFlag(FLAGS_policy_noise_std),
                                                absl::GetFlag(FLAGS_policy_prior_std), &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  if (absl::Status st =
          ApplyPolicyRidgeFactor(absl::GetFlag(FLAGS_policy_ridge_factor), &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  if (absl::Status st = ApplyEmbeddingSpec(absl::GetFlag(FLAGS_action_bandwidth),
                                           absl::GetFlag(FLAGS_embedding_regularizer),
                                           &o.learner);
      !st.ok()) {
    return Fail(st);
  }
  o.trials = absl::GetFlag(FLAGS_trials);
  o.first_trial = absl::GetFlag(FLAGS_first_trial);
  o.iterations = absl::GetFlag(FLAGS_iterations);
  o.seed = absl::GetFlag(FLAGS_seed);
  o.eval_seed = absl::GetFlag(FLAGS_eval_seed);
  if (absl::GetFlag(FLAGS_exploration_std) != 0.0) {
    o.exploration_std = absl::GetFlag(FLAGS_exploration_std);
  }
  if (absl::Status st = ApplyExplorationSpec(absl::GetFlag(FLAGS_exploration),
                                             absl::GetFlag(FLAGS_exploration_bandwidth), &o,
                                             absl::GetFlag(FLAGS_exploration_hold));
      !st.ok()) {
    return Fail(st);
  }
  o.initial_rollouts = absl::GetFlag(FLAGS_initial_rollouts);
  o.rollouts_per_iteration = absl::GetFlag(FLAGS_rollouts_per_iteration);
  o.window_rollouts = absl::GetFlag(FLAGS_window_rollouts);
  o.eval_rollouts = absl::GetFlag(FLAGS_eval_rollouts);
  o.eval_mean_policy = absl::GetFlag(FLAGS_eval_mean);
  o.eval_mean_noise_std = absl::GetFlag(FLAGS_eval_mean_noise_std);
  if (absl::Status s = o.Validate(); !s.ok()) return Fail(s);
  absl::StatusOr<std::vector<double>> noisy_reference =
      ParseReferenceNoiseStds(absl::GetFlag(FLAGS_reference_noise_std));
  if (!noisy_reference.ok()) return Fail(noisy_reference.status());
  if (!noisy_reference->empty() && env != "reaching") {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--reference_noise_std '", absl::GetFlag(FLAGS_reference_noise_std),
        "': only reaching has a noisy reference controller; --env is '", env, "'")));
  }
  const std::string plot_policy = absl::GetFlag(FLAGS_plot_policy);
  const int policy_trial_flag = absl::GetFlag(FLAGS_plot_policy_trial);
  const int policy_trial = policy_trial_flag < 0 ? o.first_trial : policy_trial_flag;
  if (!plot_policy.empty()) {
    if (env != "pendulum" && env != "puddle" && env != "reaching") {
      return Fail(absl::InvalidArgumentError(absl::StrCat(
          "--plot_policy draws the pendulum's, the reaching task's or the puddle world's "
          "policy; --env is '", env, "'")));
    }
    if (policy_trial < o.first_trial || policy_trial >= o.first_trial + o.trials) {
      return Fail(absl::InvalidArgumentError(
          absl::StrCat("--plot_policy_trial must be -1 or in [", o.first_trial, ", ",
                       o.first_trial + o.trials - 1, "] (the trials run), got ", policy_trial)));
    }
  }

  // The outputs are written after the run: a path that cannot be written fails now, not after
  // hours of trials.
  const std::pair<const char*, std::string> outputs[] = {
      {"csv", absl::GetFlag(FLAGS_csv)}, {"plot", absl::GetFlag(FLAGS_plot)},
      {"plot_policy", plot_policy}};
  for (const auto& [flag, path] : outputs) {
    if (path.empty()) continue;
    for (const auto& [other_flag, other_path] : outputs) {
      // "run.png" and "./run.png" are one file (absolute first: weakly_canonical leaves a
      // relative path whose first part does not exist as it is).
      const auto normal = [](const std::string& p) {
        std::error_code ec;
        return std::filesystem::weakly_canonical(std::filesystem::absolute(p, ec), ec);
      };
      if (other_flag != flag && !other_path.empty() &&
          normal(other_path) == normal(path)) {  // the later one would overwrite
        return Fail(absl::InvalidArgumentError(absl::StrCat(
            "--", flag, " and --", other_flag, " name the same file '", path, "'")));
      }
    }
    const bool png = flag != std::string("csv");
    if (absl::Status s = png ? plot::CheckWritablePng(path) : plot::CheckWritable(path); !s.ok()) {
      return Fail(absl::FailedPreconditionError(absl::StrCat("--", flag, ": ", s.message())));
    }
  }

  const std::string init_name =
      (o.init.empty() ? std::string("default") : o.init) +
      (o.eval_init.empty() ? std::string() : absl::StrCat(", evaluated from ", o.eval_init));
  // " L=500", or each map's count where --value/embedding/policy_features set them apart.
  const LearnerOptions& lo = o.learner;
  const std::string features_text =
      lo.method == LearnerMethod::kExact ? std::string()
      : lo.method == LearnerMethod::kSubsample
          ? absl::StrCat(" of ", lo.subsample_transitions, " transitions per update")
      : lo.method == LearnerMethod::kRbfGrid
          ? absl::StrCat(" ", lo.grid_points, "^", lo.state_dim, " (V) / ", lo.grid_points, "^",
                         lo.state_dim + lo.action_dim(), " (embedding) grid centres, policy L=",
                         lo.num_features_policy)
      : lo.num_features_value == lo.num_features_embedding &&
              lo.num_features_embedding == lo.num_features_policy
          ? absl::StrCat(" L=", lo.num_features_value)
          : absl::StrCat(" L=", lo.num_features_value, " (V) / ", lo.num_features_embedding,
                         " (embedding) / ", lo.num_features_policy, " (policy)");
  // Named only where a map draws its frequencies other than the paper's way.
  const bool halton_value = lo.value_feature_draw == FeatureDraw::kHaltonPaired;
  const bool halton_embedding = lo.embedding_feature_draw == FeatureDraw::kHaltonPaired;
  // (Validate refuses Halton-paired draws for nystrom-dual and rbf-grid; exact and subsample
  // have no random frequencies to draw.)
  const std::string draw_text =
      lo.method == LearnerMethod::kExact || lo.method == LearnerMethod::kSubsample ||
              !(halton_value || halton_embedding)
          ? std::string()
      : absl::StrCat(" (Halton-paired frequencies: ",
                     halton_value && halton_embedding ? "V and embedding"
                     : halton_value                   ? "V"
                                                      : "embedding",
                     ")");
  const std::string description =
      absl::StrFormat("%s (init %s), %s%s, eps %g, exploration %s%s std %g, %d trials%s x %d "
                      "iterations",
                      env, init_name, method, features_text + draw_text,
                      o.learner.epsilon, o.exploration,
                      o.exploration == "held"
                          ? absl::StrCat(" (hold ", ExplorationHold(o), " steps)")
                          : "",
                      o.exploration_std, o.trials,
                      o.first_trial == 0
                          ? std::string()
                          : absl::StrCat(" (", o.first_trial, "..",
                                         o.first_trial + o.trials - 1, ")"),
                      o.iterations);
  std::printf(
      "reps-experiment: %s; %d initial + %d per iteration roll-outs, window %d, "
      "%d evaluation roll-outs (seed %llu); searched: %s\n",
      description.c_str(), o.initial_rollouts, o.rollouts_per_iteration, o.window_rollouts,
      o.eval_rollouts, static_cast<unsigned long long>(o.eval_seed),
      SearchesText(o.learner).c_str());
  if (absl::StatusOr<Evaluation> ref = EvaluateReference(o); ref.ok()) {
    std::printf(
        "reference controller (hand-written, not learned; what the task allows): eval %s | %s\n",
        FormatReward(ref->mean_reward).c_str(), FormatMetrics(ref->metrics).c_str());
  } else if (!absl::IsNotFound(ref.status())) {
    return Fail(ref.status());
  }
  for (double sd : *noisy_reference) {
    absl::StatusOr<Evaluation> ref = EvaluateReference(o, sd);
    if (!ref.ok()) return Fail(ref.status());
    std::printf("reference controller with action noise sd %g: eval %s | %s\n", sd,
                FormatReward(ref->mean_reward).c_str(), FormatMetrics(ref->metrics).c_str());
  }
  std::fflush(stdout);

  const std::string csv = absl::GetFlag(FLAGS_csv);
  const bool print_hyper = absl::GetFlag(FLAGS_print_hyper);
  std::vector<IterationRecord> records;
  absl::Status csv_status;
  const auto start = Clock::now();
  absl::StatusOr<std::vector<TrialResult>> trials = RunExperiment(o, [&](const IterationRecord& r) {
    std::printf("%s\n", FormatProgress(r, o.iterations).c_str());
    if (print_hyper && r.iteration > 0) {
      std::printf("  hyper: %s | V basis %d of %d transitions\n", FormatHyper(r.hyper).c_str(),
                  r.dual_dimension, r.transitions);
    }
    std::fflush(stdout);
    records.push_back(r);
    if (csv.empty()) return;
    // A failed write is said at once and retried after every iteration, and the run goes on: its
    // other outputs are still written, and the exit status says 1 (before, the first failure
    // was only reported at the end, and the plots and the summary were dropped).
    absl::Status s = WriteExperimentCsv(csv, records);
    if (!s.ok() && csv_status.ok()) {
      std::fprintf(stderr,
                   "reps-experiment: %s; the run goes on, and the CSV is written again after "
                   "every iteration\n",
                   std::string(s.message()).c_str());
    } else if (s.ok() && !csv_status.ok()) {
      std::fprintf(stderr, "reps-experiment: wrote %s again (%zu rows)\n", csv.c_str(),
                   records.size());
    }
    csv_status = std::move(s);
  });
  if (!trials.ok()) return Fail(trials.status());
  const double wall = SecondsSince(start);

  // Summary: the initial (random exploratory) and the final policies, over trials.
  absl::StatusOr<CurveSummary> curve = SummarizeCurve(records, description);
  if (!curve.ok()) return Fail(curve.status());
  double update_total = 0;
  int updates = 0, infeasible = 0;
  for (const IterationRecord& r : records) {
    if (r.iteration == 0) continue;
    update_total += r.update_seconds;
    ++updates;
    infeasible += !r.policy_updated;
  }
  std::printf("summary: exploratory (random) policy %s%s", FormatReward(curve->mean.front()).c_str(),
              curve->trials.front() > 1
                  ? absl::StrCat(" +- ", FormatReward(curve->two_se.front())).c_str()
                  : "");
  std::printf(" -> iteration %d: %s %s\n", curve->iterations.back(),
              FormatReward(curve->mean.back()).c_str(),
              SpreadText(curve->two_se.back(), curve->trials.back(), "mean +- 2 s.e. over ")
                  .c_str());
  std::vector<TaskMetrics> initial_of_trials, final_of_trials, final_mean_policy;
  double mean_policy_sum = 0.0;
  for (const TrialResult& t : *trials) {
    const IterationRecord& last = t.records.back();
    const std::string m = FormatMetrics(last.metrics);
    std::printf("  trial %d final: eval %s%s%s", last.trial,
                FormatReward(last.eval_mean_reward).c_str(), m.empty() ? "" : " | ", m.c_str());
    if (o.eval_mean_policy) {
      const std::string mm = FormatMetrics(last.mean_policy_metrics);
      std::printf(" | mean policy%s: eval %s%s%s",
                  reps::MeanPolicyNoiseLabel(o.eval_mean_noise_std).c_str(),
                  FormatReward(last.mean_policy_eval_reward).c_str(), mm.empty() ? "" : ", ",
                  mm.c_str());
      mean_policy_sum += last.mean_policy_eval_reward;
      final_mean_policy.push_back(last.mean_policy_metrics);
    }
    std::printf("\n");
    initial_of_trials.push_back(t.records.front().metrics);
    final_of_trials.push_back(last.metrics);
  }
  const TaskMetrics initial_metrics = MeanTaskMetrics(initial_of_trials);
  const TaskMetrics final_metrics = MeanTaskMetrics(final_of_trials);
  if (!FormatMetrics(final_metrics).empty()) {
    std::printf("  mean over trials: exploratory (random) policy: %s\n",
                FormatMetrics(initial_metrics).c_str());
    std::printf("  mean over trials: final policy: %s\n", FormatMetrics(final_metrics).c_str());
  }
  if (o.eval_mean_policy && !trials->empty()) {
    const std::string mm = FormatMetrics(MeanTaskMetrics(final_mean_policy));
    std::printf("  mean over trials: final policy's mean (%s): eval %s%s%s\n",
                o.eval_mean_noise_std > 0.0
                    ? absl::StrCat("noise sd ", o.eval_mean_noise_std).c_str()
                    : "no noise",
                FormatReward(mean_policy_sum / static_cast<double>(trials->size())).c_str(),
                mm.empty() ? "" : ", ", mm.c_str());
  }
  std::printf(
      "  %d updates, %d with an infeasible dual (previous policy kept), mean update "
      "%.2f s; wall time %.1f s\n",
      updates, infeasible, updates > 0 ? update_total / updates : 0.0, wall);
  if (!csv.empty() && csv_status.ok()) std::printf("wrote %s\n", csv.c_str());
  // Every output that can be written is, and then the first failure decides the exit status.
  absl::Status failure;
  const auto note = [&failure](const absl::Status& s) {
    if (s.ok()) return;
    std::fprintf(stderr, "reps-experiment: %s\n", std::string(s.message()).c_str());
    if (failure.ok()) failure = s;
  };
  note(csv_status);  // said when it failed; said again here, where the run ends

  const std::string plot = absl::GetFlag(FLAGS_plot);
  if (!plot.empty()) {
    CurvePlotOptions po;
    po.x = *axis;
    po.title = absl::GetFlag(FLAGS_title);
    if (po.title.empty()) {
      po.title = absl::StrFormat("%s (%s), %s%s, eps %g: mean over %d trials", env, init_name,
                                 method, features_text,
                                 o.learner.epsilon, o.trials);
    }
    CurveSummary c = *curve;
    c.label = absl::StrFormat("NP-REPS eps %g", o.learner.epsilon);
    if (absl::Status s = WriteLearningCurvePlot({c}, po, plot); !s.ok()) {
      note(s);
    } else {
      std::printf("wrote %s\n", plot.c_str());
    }
  }
  // RunExperiment returns the trials run in order, the first being o.first_trial.
  const Policy* plotted =
      plot_policy.empty() ? nullptr : (*trials)[policy_trial - o.first_trial].final_policy.get();
  if (!plot_policy.empty() && env == "puddle") {
    PuddlePolicyPlotOptions po;
    po.title = absl::StrFormat("Policy mean, trial %d", policy_trial);
    absl::StatusOr<PuddlePolicyPlotSummary> s =
        WritePuddlePolicyPlot(*plotted, o.env_options.puddle, po, plot_policy);
    if (s.ok()) {
      std::printf("wrote %s: %d of %d noise-free mean-policy trajectories end in the goal\n",
                  plot_policy.c_str(), s->reached_goal, s->trajectories);
    }
    note(s.status());
  } else if (!plot_policy.empty() && env == "reaching") {
    ReachingPolicyPlotOptions po;
    po.title =
        absl::StrFormat("Reaching, trial %d: end-effector distance over time", policy_trial);
    EnvironmentOptions eo = o.env_options;
    eo.init = o.init;  // the period of --init=stretched:DT
    absl::StatusOr<ReachingOptions> task = ReachingOptionsFor(eo);
    if (!task.ok()) return Fail(task.status());
    absl::StatusOr<ReachingPolicyPlotSummary> s =
        WriteReachingPolicyPlot(*plotted, *task, po, plot_policy);
    if (s.ok()) {
      std::printf(
          "wrote %s: distance over the last half of %d steps of %g s without resets: mean "
          "action %.3f, with its noise (sd %.3g) %.3f; reference controller %.3f, with that "
          "noise %.3f\n",
          plot_policy.c_str(), po.steps, task->dt, s->mean_policy_last_half, s->noise_std,
          s->stochastic_last_half, s->reference_last_half, s->noisy_reference_last_half);
    }
    note(s.status());
  } else if (!plot_policy.empty()) {
    PendulumPolicyPlotOptions po;
    // Learned from --init's starts; its 15 trajectories start from rest around the circle,
    // whatever --eval_init is (before, the title read "down, evaluated from uniform starts").
    po.title = absl::StrFormat("Policy mean, learned from %s starts, trial %d",
                               o.init.empty() ? std::string("default") : o.init, policy_trial);
    absl::StatusOr<PendulumPolicyPlotSummary> s =
        WritePendulumPolicyPlot(*plotted, po, plot_policy);
    if (s.ok()) {
      std::printf(
          "wrote %s: %d of %d noise-free mean-policy trajectories from rest end upright (the "
          "first starts there)\n",
          plot_policy.c_str(), s->reached_upright, s->trajectories);
    }
    note(s.status());
  }
  return failure.ok() ? 0 : 1;
}

}  // namespace
}  // namespace reps

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Runs the NP-REPS paper's offline protocol (Sec. 3.1) on a simulator and writes the "
      "learning curve.\n"
      "  reps-experiment --env=pendulum --init=down --trials=10 --iterations=20 \\\n"
      "      --csv=down.csv --plot=down.png --plot_policy=down_policy.png\n"
      "  reps-experiment --csv_in=a.csv,b.csv --labels='eps 0.05,eps 0.5' --plot=eps.png\n"
      "Flag names use underscores; dashes are accepted too (--plot-policy=FILE).\n"
      "Exit status: 0 every trial ran and its outputs were written; 1 an error, also a bad flag "
      "value or an output path that cannot be written (the message names it); 2 a bad "
      "--malloc_retain_mib. The flag parser itself exits 1 on an unknown or malformed flag and "
      "after --help.");
  reps::LimitHelpToFlagsFrom({"reps_experiment_main"}, "reps-experiment");
  // --env=robot: the bridge's offline robot environment (robot_bridge/ may not be a dependency
  // of sim/'s libraries, so the binary registers it).
  if (absl::Status s = reps::RegisterRobotEnvironment(); !s.ok()) {
    std::fprintf(stderr, "reps-experiment: %s\n", s.ToString().c_str());
    return 1;
  }
  std::vector<std::string> args = reps::NormalizeFlagNames(argc, argv);
  std::vector<char*> cargs;
  for (std::string& a : args) cargs.push_back(a.data());
  reps::ParseFlagsOnly(static_cast<int>(cargs.size()), cargs.data(), "reps-experiment", 1);
  if (absl::Status s = reps::KeepFreedMemoryForReuse(absl::GetFlag(FLAGS_malloc_retain_mib));
      !s.ok() && !absl::IsUnimplemented(s)) {
    std::fprintf(stderr, "reps-experiment: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  return reps::Run();
}
