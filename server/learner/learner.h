// One NP-REPS iteration (Algorithm 2, paper Sec. 2) on a window of roll-outs: features or
// kernels, the transition embedding (Eq. 9-10), resets (Eq. 14), the dual (Eq. 11-12) by
// coordinate descent, the sample weights, the generalising policy (Eq. 15 or Eq. 16-17) and the
// hyper-parameter searches of Sec. 2.6. Pure maths: no gRPC, no storage, no threads of its own.
// A Learner keeps warm-start state (the previous eta and hyper-parameters) between updates;
// it is not thread-safe (one learner thread per experiment). Deterministic: the same options,
// seed and sequence of windows give bit-identical policies.
#ifndef REPS_SERVER_LEARNER_LEARNER_H_
#define REPS_SERVER_LEARNER_LEARNER_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/policy.h"
#include "client/runtime/rollout.h"
#include "server/learner/dual.h"

namespace reps {

class LearnerPath;      // server/learner/paths.h
struct TransitionData;  // server/learner/window.h

enum class LearnerMethod {
  kFeatures,  // random Fourier features throughout (Sec. 2.7); what the service ships
  kExact,     // exact kernels (Sec. 2.2-2.5), O(n^3): the reference and the small-n path
  // Random features for the Sec. 2.6 searches and the policy (so the policy is the feature
  // policy workers run), exact kernels for the update's own dual: V's basis the kernel
  // functions at the window's states and the embedding's exact conditional operator (Eq.
  // 9-14), one O(n^3) build per update instead of one per search evaluation. Should the dual
  // be infeasible there, the update falls back to the features' design with the search's cut.
  kFeaturesExactDual,
  // Sec. 3.3's sub-sampling baseline: kExact on subsample_transitions transitions drawn from the
  // window at random (without replacement, anew at every update); the states of the others are
  // ignored (TransitionData::CompactSubset). Its policy is the exact GP over the subset, so it
  // runs offline only (reps-experiment --method=subsample).
  kSubsample,
  // The sparsifications of Sec. 2.7 for the dual: V's basis and the embedding's psi(s, a) are
  // Nystrom features (nystrom.h) at num_features_value window states and num_features_embedding
  // window state-actions drawn at random (anew each update), instead of random Fourier
  // features: the effective kernel k_m(x)^T K_mm^{-1} k_m(x'), a basis where the data is. The
  // searches and the dual run on them as on kFeatures; the policy is kFeatures' (random
  // features, so workers run it).
  kNystromDual,
  // Sec. 3.2's feature-based REPS with fixed basis functions (Peters et al. 2010), the baseline
  // of Fig. 2a: kNystromDual's path with the inducing inputs on a regular grid of grid_points
  // per dimension instead of at window points, and fixed for the learner's life: V's centres
  // over the state space, psi(s, a)'s over the state-action space. A periodic dim's grid covers
  // the circle, an action's its bounds, another state dim the range of the first window's
  // states (as the search ranges' scales, state_scale_). Offline only, as kNystromDual.
  kRbfGrid,
  // The sparse GP policies of Sec. 2.7 / 3.3 (Fig. 5's 'SPGP', 'LPV' and 'Sparse'):
  // kNystromDual's dual (V's and the embedding's Nystrom features at window points, the
  // effective kernel of these sparsifications), and the policy a SparseGpPolicy
  // (sparse_policy.h) at num_features_policy window states drawn at random anew each update, its
  // bandwidths, prior and noise searched by two-fold CV by roll-out (Sec. 3.7; policy_cv_folds
  // sets another count) with the policy options' ranges. Offline only: the policy is not a
  // feature policy.
  kSpgp,              // Snelson and Ghahramani's pseudo-input GP, with the reward weighting
  kPlv,               // Seeger et al.'s projected latent variables, with the reward weighting
  kSparseRegression,  // the regression-based sparse GP (pseudo-outputs by weighted regression)
};
// Every LearnerMethod, in declaration order: the one list Validate and the --method parsers
// check against.
inline constexpr LearnerMethod kAllLearnerMethods[] = {
    LearnerMethod::kFeatures, LearnerMethod::kExact, LearnerMethod::kFeaturesExactDual,
    LearnerMethod::kSubsample, LearnerMethod::kNystromDual, LearnerMethod::kRbfGrid,
    LearnerMethod::kSpgp, LearnerMethod::kPlv, LearnerMethod::kSparseRegression};
// "rff", "exact", "rff-exact-dual", "subsample", "nystrom-dual", "rbf-grid", "spgp", "plv",
// "sparse-gp" (reps-experiment's --method values).
const char* LearnerMethodName(LearnerMethod m);
// The method of that name; InvalidArgument naming `name` and the valid names otherwise.
absl::StatusOr<LearnerMethod> ParseLearnerMethod(std::string_view name);
// Whether the method's policy is a sparse GP policy (kSpgp, kPlv, kSparseRegression; their
// policy CV has kSparsePolicyCvFolds folds unless policy_cv_folds says otherwise).
bool FitsSparseGpPolicy(LearnerMethod m);
// The sparse GP policies' own policy-CV folds by roll-out: Sec. 3.7's two (a sparse fit has no
// cheap leave-one-roll-out downdate).
inline constexpr int kSparsePolicyCvFolds = 2;
// Whether the method builds n x n exact kernel matrices, so that max_exact_transitions applies:
// kExact, kFeaturesExactDual, kSubsample (on its subset). Inline: the service's config check
// uses it without linking the learner.
inline bool BuildsExactKernels(LearnerMethod m) {
  return m == LearnerMethod::kExact || m == LearnerMethod::kFeaturesExactDual ||
         m == LearnerMethod::kSubsample;
}

// The held-out criterion of V's bandwidth search (Sec. 2.6: two folds by roll-out, the dual
// solved on one, scored on the other).
enum class ValueCvCriterion {
  // The paper's: mean squared TD error with V at the observed next state s'. Its mean square
  // also holds gamma^2 Var[V(s') | s, a], the transition noise seen through V, which grows with
  // V's slope along the noisy directions (double sampling).
  kSampledTdError,
  // Mean squared TD error with the training fold's embedding prediction E[V(s') | s, a] at the
  // held-out (s, a) (Algorithm 2's Bellman error): no variance term.
  kPredictedTdError,
  // The dual g(eta, alpha) of Eq. 11 at the training fold's (eta, alpha) on the held-out
  // Bellman errors (predicted next values): the objective the dual's V minimises, held out.
  kHeldOutDual,
  // Not the dual's V at all: a least-squares fit (with an intercept) of the V basis to the
  // training fold's Monte-Carlo returns, scored by its mean squared error on the held-out
  // returns. With resets of probability 1 - gamma after every step, the undiscounted sum of a
  // roll-out's rewards from step t to its reset is an unbiased sample of the discounted value
  // V^pi(s_t) of the policy that collected it, so this asks which bandwidths represent the
  // behaviour policy's value function, without bootstrapping and without the TD error's
  // variance term.
  kMonteCarloReturn,
  // Not the dual's V either: the LSTD fixed point of the V basis on the training fold (Parr et
  // al., 2008, the feature-selection reading of Sec. 2.6's "(residual) TD error"), with the
  // observed next states as LSTD's instruments need, the reset term of Eq. 14 and an
  // average-reward offset, scored by its mean squared TD error on the held-out fold (observed
  // next states). Bootstrapped like the TD error, so without the returns' variance.
  kLstdTdError,
  // The paper's TD error of the dual's V (observed s'), scored by its mean absolute value
  // instead of its mean square. The squared error is ruled by the largest rewards: with the
  // pendulum's reward, states past horizontal on the far side (theta near 1.5 pi) cost up to
  // 222 per step against at most 99 elsewhere, so a few transitions there decide V's bandwidths.
  kAbsoluteTdError,
};
// "td", "td-predicted", "dual", "returns", "lstd", "td-abs".
const char* ValueCvCriterionName(ValueCvCriterion c);

// What the Bellman errors of Eq. 12/14 take as the expected next value E[y(s') | s_i, a_i].
enum class TransitionModel {
  // The paper's: the conditional embedding of Eq. 9-10 (learned, with l_C and the action
  // bandwidths set by the embedding CV of Sec. 2.6).
  kEmbedding,
  // The observed successor y(s'_i) itself: the sample-based model of Sec. 3.4 / Fig. 1, exact
  // for a deterministic system ("the sample-based model is optimal and provides an upper
  // bound"), a one-sample estimate otherwise. No embedding, so no embedding search; V's CV
  // must use the observed s' (value_cv td, td-abs, returns or lstd). The update's reported
  // hyper-parameters (UpdateDiagnostics::hyper) then have no embedding ones (empty action
  // bandwidths, l_C 0).
  kSamples,
};
// "embedding", "samples".
const char* TransitionModelName(TransitionModel m);

// Kernel and model hyper-parameters. Bandwidths are per bandwidth group (state dims tied
// together by LearnerOptions::bandwidth_groups) or per action dim. A value <= 0 (or an empty
// vector) means "initialise from the data" (median heuristic); see LearnerOptions::optimize_*.
struct HyperParameters {
  std::vector<double> value_bandwidths;   // k_s: V (and the state part of psi(s, a) when tied)
  // The state part of psi(s, a), the embedding's input kernel, when it has its own bandwidths
  // (LearnerOptions::separate_embedding_state_bandwidths); empty: V's (tied).
  std::vector<double> embedding_state_bandwidths;
  std::vector<double> action_bandwidths;  // k_a: the action part of psi(s, a)
  double embedding_regularizer = 0.0;     // l_C of Eq. 10 (<= 0: default 0.1)
  std::vector<double> policy_bandwidths;  // the policy's state kernel
  double policy_prior_variance = 0.0;     // 1/alpha of Eq. 15: prior variance of the weights
  double policy_noise_variance = 0.0;     // 1/beta of Eq. 15 (l of Eq. 16-17)
  // kSparseRegression's l_2 (Sec. 2.7) as a multiple of l / prior variance: used by that method
  // only, searched with the policy when optimize_policy (within [search_range^-8,
  // search_range^4]), fixed otherwise. Must be > 0 (unlike the fields above, 0 is refused);
  // 1 by default.
  double policy_ridge_factor = 1.0;
};

struct LearnerOptions {
  // The problem: state layout and action bounds.
  int state_dim = 0;
  std::vector<bool> periodic;         // per state dim (angles in radians)
  std::vector<int> bandwidth_groups;  // per state dim, ids 0..G-1; empty: one group per dim
  ActionBounds action_bounds;

  LearnerMethod method = LearnerMethod::kFeatures;
  double gamma = 0.98;           // 1 - reset probability (Sec. 2.3, Eq. 14), in (0, 1]
  double epsilon = 0.5;          // the KL bound of Eq. 4, > 0
  double alpha_l2 = 0.0;         // optional l2 term alpha_l2 |alpha|^2 added to Eq. 11 (Sec. 3.6)
  // V lives in the principal components of its features (of its kernel functions on the exact
  // path) with eigenvalue >= value_basis_ratio x the largest. The weaker directions are not
  // determined by a window of ~1500 samples: keeping them lets the dual's V fit noise, and its
  // held-out TD error (the Sec. 2.6 criterion for V's bandwidths) then favours bandwidths so
  // wide that V is constant. 1e-3 was measured on the pendulum; 1e-2 and 1e-4 did not learn
  // measurably differently (README, pendulum results).
  double value_basis_ratio = 1e-3;
  // > 0: keep at most this many of those components (the leading ones), so that V's capacity
  // does not jump with its bandwidths during their search; 0: no cap (the default). Measured
  // on the pendulum at 30 and 60: no better, V's bandwidths searched as smooth (README).
  int value_basis_components = 0;
  // > 0: the update's own dual (and the weights and policy fitted from it) uses V's basis cut
  // at this ratio instead, while the TD-error CV of V's bandwidths keeps value_basis_ratio.
  // The cut keeps that search from choosing a constant V, but with V's bandwidths set by hand
  // a finer basis learns better (README); this separates the two. If the finer dual has no
  // acceptable solution (small windows, the exact method), the update falls back to
  // value_basis_ratio's cut (UpdateDiagnostics::update_basis_fallback). 0: off. The default, 1e-16,
  // keeps every direction above rounding: measured with max_policy_prior_half_ranges = 1 on
  // every experiment of the protocol table (README). Ignored with pca (Sec. 3.8's cut,
  // pca_min_ratio, is the dual's own).
  double update_value_basis_ratio = 1e-16;
  bool pca = false;              // Sec. 3.8: use pca_min_ratio instead (a much coarser basis)
  double pca_min_ratio = 0.05;   // the paper's 5% of the largest eigenvalue

  // The methods that BuildsExactKernels() names build n x n kernel matrices on the window's n
  // transitions (kSubsample: on its subset) and factorise them: 8 n^2 bytes each, O(n^3) time
  // (kExact: in every search evaluation, kFeaturesExactDual: once per update). An update on a
  // window with more transitions is refused (InvalidArgument, naming this field) instead of running
  // for hours or exhausting memory (configs check their window's mean + 3 sd before any data); 0:
  // no cap. kFeatures and kNystromDual ignore it. 4000 is 2.7 times the paper's ~1500 (Sec. 3.1);
  // measured with kExact on the pendulum (README): 3158 transitions 57 s and 0.7 GB per update,
  // 6409 transitions 801 s and 2.3 GB.
  int max_exact_transitions = 4000;
  // kSubsample: the transitions each update keeps, in [2, 100000] (every one when the window
  // has no more). kSubsample's max_exact_transitions check counts these, not the window.
  int subsample_transitions = 500;
  // kRbfGrid: centres per dimension, in [2, 100]; V's grid has grid_points^state_dim centres,
  // psi(s, a)'s grid_points^(state_dim + action_dim), each at most kMaxGridCentres. The paper's
  // pendulum grid is 10 x 10 x 10 (Sec. 3.5). num_features_value / _embedding do not apply
  // (Validate still range-checks them). The cap is max_exact_transitions' default: a Nystrom map
  // factorises its m x m K_ZZ at every search evaluation, O(m^3) (pendulum: 1000 centres 2.3 s
  // per update, 3375 centres 40 s).
  int grid_points = 10;
  static constexpr int kMaxGridCentres = 4000;
  // L of each map (kFeatures, kFeaturesExactDual, kNystromDual and the sparse GP policies:
  // V's and psi's inducing inputs; kSpgp, kPlv, kSparseRegression: the policy's).
  int num_features_value = 500;      // V
  int num_features_embedding = 500;  // psi(s, a)
  int num_features_policy = 500;     // the policy
  uint64_t seed = 1;                 // seeds every feature map and every random split
  // How V's and the embedding's maps draw their frequencies (not kExact; FeatureDraw in
  // client/runtime/feature_map.h). The policy's map is always kIid: workers rebuild it.
  FeatureDraw value_feature_draw = FeatureDraw::kIid;
  FeatureDraw embedding_feature_draw = FeatureDraw::kIid;

  HyperParameters hyper;  // initial values, or the fixed values where not optimised
  bool optimize_embedding = true;         // l_C and action bandwidths: 2-fold CV (Sec. 2.6)
  // Sec. 2.6 sets "the hyper-parameters of the kernels over s and a" of the conditional
  // operator's input by the embedding CV, and only k_s of the predicted s' (V's) by the TD
  // error. false: the input's state kernel is V's (tied; one bandwidth set for both). true: it
  // has its own bandwidths (hyper.embedding_state_bandwidths), searched with the action
  // bandwidths and l_C when optimize_embedding, starting from V's.
  bool separate_embedding_state_bandwidths = false;
  bool optimize_value_bandwidths = true;  // V's state bandwidths: K-fold CV of the TD error
  ValueCvCriterion value_cv = ValueCvCriterion::kSampledTdError;  // that CV's criterion
  TransitionModel transition_model = TransitionModel::kEmbedding;
  // That CV's folds by roll-out (>= 2; capped at the window's roll-out count). The paper's is
  // two: each fold's dual then sees half the window, and a V fitted to 15 roll-outs already
  // overfits at bandwidths where one fitted to the 30 the update uses does not, so two folds
  // lean towards smooth V. k folds train on (k - 1)/k of the window, at about k/2 times the
  // cost of V's search (or more: with 10, the robot's joint-state config's updates took about
  // three times as long, 10.6-17.5 s, in 2026-12-18's run). 10 measured better than 2 from
  // uniform pendulum starts on three seed sets and no worse on the other experiments, but is
  // not the default because of that cost (README, results/STUDIES.md).
  int value_cv_folds = 2;
  // Of those folds, score only the first value_cv_scored_folds = m (0: all). Each scored
  // fold's dual still trains on (k - 1)/k of the window, and V's search costs about m/k of all
  // k folds'; the held-out error is then a mean over m k-ths of the window, not all of it.
  // Measured from uniform pendulum starts with k = 10, m = 3: part of ten folds' gain (not on
  // every seed set) at 2.2 times the default's update (ten folds: 3.8); m = 2 worse than the
  // default. So the training size is not all of ten folds' gain (README). Off by default.
  int value_cv_scored_folds = 0;
  // How that CV's folds are drawn. Sec. 2.6 says "every roll-out is used as separate fold"
  // only of the policy's CV, not of the TD error's. false (the default): by roll-out, roll-out
  // r in fold r mod value_cv_folds, so V is scored on roll-outs it never saw. true: by
  // transition, transition i in fold i mod value_cv_folds, so consecutive steps alternate
  // folds and V is scored on held-out rewards and Bellman consistency at states next to its
  // training states, which is where the update uses it (the dual evaluates V only at the
  // window's own samples). Not with value_cv = kMonteCarloReturn (returns need whole
  // roll-outs).
  bool value_cv_by_transition = false;
  // That search varies one common factor of all V's bandwidth groups instead of each group
  // (their ratios stay those of the median heuristic, or of the fixed or warm-started start):
  // one degree of freedom for the CV to fit instead of one per group. Measured on the
  // pendulum: no gain, the factor still goes up to 3 (README). Off by default.
  bool value_bandwidth_common_scale = false;
  // From the second update on, V's bandwidths (and the embedding's state kernel tied to them)
  // are the policy bandwidths the previous update's weighted-likelihood search chose, and V's
  // own search is skipped; the first update searches V as above. The reasoning: V's features
  // are the stationarity constraints of the new state distribution (Eq. 11), and constraints
  // finer than the policy can resolve, or coarser than it does, do not match the distribution
  // the policy fit then realises. Needs optimize_policy and optimize_policy_bandwidths. Off by
  // default (README: measured on the pendulum).
  bool value_bandwidths_from_policy = false;
  bool optimize_policy = true;            // policy bandwidths, prior, noise (, l_2): weighted CV
  // With optimize_policy: false keeps hyper.policy_bandwidths fixed (V's when empty) while the
  // prior and noise variances are still searched.
  bool optimize_policy_bandwidths = true;
  // What the policy (and its CV) is fitted to: true, the Gaussian draws before clipping where
  // the roll-outs carry them (Rollout::raw_actions; Sec. 2.4's weights are over the draws of
  // the Gaussian policy q, and clipping belongs to the system), false, the applied (clipped)
  // actions. A Gaussian fitted to clipped draws has its mean pulled inside the bounds and its
  // variance shrunk (N(0, 30^2) clipped at +-30 has sd 21.5), every update. The transition
  // model always uses the applied actions.
  bool fit_policy_to_draws = true;
  // The policy search's held-out likelihood with the system's clipping as censoring: a clipped
  // step contributes the probability that the policy's draw lands beyond the bound it was
  // clipped to (what the system executes), an unclipped one the draw's density. Draws beyond a
  // bound all apply the same action, so their spread says nothing about the policy's noise.
  // Needs the roll-outs' raw_actions (without them nothing counts as clipped). Measured on the
  // pendulum: the final noise a little lower, the learning no better (README); off.
  bool censored_policy_cv = false;
  // The policy search's held-out likelihood read as the weighted GP's own (Eq. 16-17 with
  // D_ii = 1/w_i): a held-out step j is a draw with noise variance l / w_j, scored unweighted,
  // -log N(a_j; mu_j, sigma_f,j^2 + l / w_j), instead of w_j x -log N(a_j; mu_j, sigma_f,j^2 + l)
  // (the likelihood raised to the power w_j, Sec. 2.4). The two agree on the noise l for a
  // fixed mean; they differ in how much a high-weight step's epistemic variance sigma_f^2
  // costs. Not with censored_policy_cv. Off by default.
  bool policy_cv_weighted_noise = false;
  // The policy search's folds by roll-out: 0, the method's own (one fold per roll-out as Sec.
  // 2.6 says, on rff, exact and the other kernel or feature policies; two for the sparse GP
  // policies, as Sec. 3.7 trained them); k >= 2, k folds, roll-out r in fold r mod k (capped at
  // the window's roll-out count). Fewer folds hold out more of the window per fit.
  int policy_cv_folds = 0;
  // After the policy search, the noise variance re-estimated by weighted maximum likelihood in
  // sample: sum_i w_i |a_i - mu(s_i)|^2 / (A sum_i w_i) of the fitted mean mu, with the prior
  // variance scaled by the same factor so that the mean (which depends on their ratio only) is
  // the one the search chose. The held-out likelihood's noise also covers the mean's error at
  // unseen roll-outs; this one is the spread of the weighted actions about the mean, the
  // variance of REPS's own weighted fit (Sec. 2.4). Only with optimize_policy: a hand-set
  // noise stays as set. Off by default.
  bool policy_noise_in_sample = false;
  int search_sweeps = 1;                  // coordinate sweeps of each search (warm-started)
  // Search ranges: bandwidths within [s / search_range, s * search_range] of the first window's
  // data scale s (median distances), the policy prior's variance within a factor search_range^2
  // of the mean squared action, fixed at the first update so that a window that has narrowed
  // onto the learned behaviour cannot drag the kernels to degenerate widths; regulariser l_C in
  // [1e-6, 1e3], the regression-based sparse GP's l_2 factor within [search_range^-8,
  // search_range^4]. 3 since 2026-12-21 (10 before): it keeps the policy's angle bandwidth from
  // narrowing to 0.15 rad, finer than 500 random features resolve, and V's from growing as far;
  // measured better on every pendulum seed set and from `down`, no worse elsewhere (README).
  double search_range = 3.0;
  // V's bandwidth range around the current window's median distances instead of the first
  // window's (the other searches keep the first window's). As good behaviour narrows the
  // window, V's TD-error CV drifts to bandwidths far wider than the data's spread (pendulum:
  // theta' to 21 where the window's states need 4-8; results/STUDIES.md, 2026-12-22); this keeps
  // V's range at the data's scale. Where the moved range and the step limit around the
  // warm-started value miss each other, the range alone bounds that update. Off by default;
  // reps-experiment's pendulum default (better on its three seed sets and from `down`, worse
  // on reaching).
  bool value_range_from_window = false;
  // Warm-started searches move each value by at most this factor per update (> 1), so that
  // hyper-parameters follow the data gradually instead of jumping with the CV noise.
  double search_step_limit = 2.0;
  // Upper bound on the searched action bandwidths as a multiple of half the action range
  // (bounds high - low, over 2), per action dim; 0: none (only search_range). The embedding CV
  // tends to widen k_a until the model hardly depends on the action (reaching: 227 over a
  // range of +-50), and a model that cannot tell actions apart gives no advantage to choose
  // by. At 1 the two ends of the range still differ by a factor exp(-2) in the kernel.
  double max_action_bandwidth_half_ranges = 0.0;
  // Upper bound on every searched state bandwidth (V's, the policy's, the embedding's own) of
  // a group whose dims are all periodic; 0: none. Periodic dims are measured on (cos, sin),
  // where no two angles are further apart than 2, so a bandwidth well above 2 all but ignores
  // the angle (2: the kernel varies by a factor exp(-1/2) over the whole circle).
  double max_periodic_bandwidth = 0.0;
  // Upper bound on the searched policy prior's standard deviation as a multiple of half the
  // action range (the largest over action dims); 0: none (only search_range around the
  // actions' mean square). With the policy fitted to the Gaussian draws, whose weighted
  // extremes lie beyond the bounds, the search can raise the prior far past the range
  // (pendulum: sd 45-57 N m over +-30) and pair it with narrow bandwidths; a prior of the
  // range's size says a priori that the mean stays inside the bounds. The default, 1, was
  // measured with update_value_basis_ratio = 1e-16: better on every pendulum seed set, the
  // same on the puddle world and reaching (README).
  double max_policy_prior_half_ranges = 1.0;
  // Lower bound on the policy noise variance 1/beta (a floor on exploration): > 0 as given, or
  // 0 (the default) for 1e-4 x min(1, h^2) with h the largest half action range (bounds high -
  // low, over 2): sd 0.01 where the widest action dim spans +-1 or more, and the same share of
  // a narrower one (one floor for all dims, set by the widest). Before 2026-12-25 the default
  // was 1e-4 whatever the range, so actions in small units (+-5e-6) had a floor 4e6 times their
  // range squared and a mean crushed to 0.
  double min_policy_noise_variance = 0.0;
  // The floor in use: min_policy_noise_variance, or its default as above.
  double PolicyNoiseFloor() const;
  // min(1, h^2) for the largest half action range h: the factor by which the learner's floors
  // on action variances (the default noise floor, the actions' mean square) shrink for action
  // ranges narrower than +-1, so that actions in small units are not swamped by them.
  double NarrowActionRangeFactor() const;
  // max over action dims of (high - low) / 2.
  double LargestHalfActionRange() const;

  DualSolverOptions dual;

  // Every field checked; the message names the field and the value.
  absl::Status Validate() const;
  int action_dim() const { return action_bounds.dim(); }
  int num_groups() const;
};

// What Update checks before it builds anything: OK, or InvalidArgument when the method
// builds exact kernels and `transitions` (rounded) exceeds options.max_exact_transitions. `what`
// names the count ("window" in Update; a config that bounds its window before any data says
// how).
absl::Status CheckExactTransitions(const LearnerOptions& options, double transitions,
                                   std::string_view what);

// Wall time of one update by phase, in seconds.
struct PhaseSeconds {
  double hyperparameters = 0;  // the Sec. 2.6 searches, of which:
  double search_embedding = 0;  //   l_C and action bandwidths (embedding CV)
  double search_value = 0;      //   V's bandwidths (TD-error CV)
  double search_policy = 0;     //   policy bandwidths, prior, noise (likelihood CV)
  double embedding = 0;        // V features/kernels, Eq. 9-10 and the Bellman-error design
  double dual = 0;             // Eq. 11 minimisation
  double policy = 0;           // policy features/kernels and Eq. 15 or Eq. 16-17
  double total = 0;
};

struct UpdateDiagnostics {
  int num_rollouts = 0;
  int num_transitions = 0;
  double mean_reward = 0;  // per step, over the window
  DualSolution dual;       // eta, achieved KL, ESS, g, iterations, converged, message
  int dual_dimension = 0;  // dimension of alpha after the rank reduction / PCA
  // The update's own dual (with update_value_basis_ratio the finer basis; with
  // kFeaturesExactDual the exact kernels) had no acceptable solution, so this update's dual (and
  // everything after it) used the searches' basis instead: value_basis_ratio's cut on the
  // searches' path (the features for kFeaturesExactDual).
  bool update_basis_fallback = false;
  // How progress lines and the service's iteration message say that update_basis_fallback is set.
  static constexpr const char* kUpdateBasisFallbackNote =
      "the update's own dual (finer basis or exact kernels) was infeasible: V's search basis used";
  HyperParameters hyper;   // the values used in this update
  int search_evaluations = 0;  // objective evaluations of the three searches together
  PhaseSeconds seconds;
};

struct UpdateResult {
  // The new policy, or null when the dual had no acceptable solution (see diagnostics.dual):
  // then the caller keeps its previous policy. On the kFeatures path this is a GaussianPolicy
  // (also in feature_policy, which is what the service ships); on kExact and kSubsample a kernel
  // GP policy, on kSpgp, kPlv and kSparseRegression a SparseGpPolicy (no feature_policy).
  std::shared_ptr<const Policy> policy;
  std::optional<GaussianPolicy> feature_policy;
  Eigen::VectorXd weights;  // per transition, w_i = exp(delta_i / eta) normalised to mean 1
  UpdateDiagnostics diagnostics;
};

class Learner {
 public:
  static absl::StatusOr<Learner> Create(LearnerOptions options);

  // One iteration on `window` (oldest first). Errors (InvalidArgument) for an empty window,
  // NaN/Inf anywhere, dimensions that do not match the options, or a window with fewer
  // roll-outs than a cross-validation search needs (two).
  absl::StatusOr<UpdateResult> Update(const std::vector<Rollout>& window);

  // The policy step alone, with given weights in place of the dual's: Sec. 2.6's policy search
  // (as optimize_policy and the other policy options say, within this learner's search ranges)
  // and the fit of Eq. 15 or 16-17, on `window` with one weight per transition (finite, >= 0, a
  // positive sum; any scale). Uniform weights fit the policy to the window's draws (raw_actions
  // where the roll-outs carry them and fit_policy_to_draws is on, the default; else the applied
  // actions) by plain regression: imitation of a known controller (robot_bridge/imitation.h). The
  // weights of another learner's dual fit this one's policy to them (a dual on other inputs). The
  // result's dual is empty and its weights are `weights` normalised to mean 1. Like Update, the
  // learner's first accepted window sets the search ranges' scales (and rbf-grid's grid); a
  // refused call changes nothing. The policy search starts from the previous FitPolicy's values
  // when there is one, else where Update's would (the last update's values, the options, the
  // medians), and within the step limit of its start whenever that start is a previous search's,
  // as in Update. FitPolicy changes neither Update's warm starts nor updates(). InvalidArgument
  // for bad weights, for method = subsample (it fits a subset), for a window FlattenWindow
  // refuses or one above max_exact_transitions (exact methods), for an rbf-grid grid too large,
  // and for one roll-out when the policy search is on; none of these changes the learner.
  absl::StatusOr<UpdateResult> FitPolicy(const std::vector<Rollout>& window,
                                         const Eigen::VectorXd& weights);

  const LearnerOptions& options() const { return options_; }
  int updates() const { return updates_; }
  // kRbfGrid: the fixed centres of V's basis (states) and of psi(s, a) (state-actions), set by
  // the first Update or FitPolicy call that passes the window's checks (kept even if that call
  // then fails, as the search ranges' scales are); empty before it and for the other methods.
  const Eigen::MatrixXd& value_grid() const { return value_grid_; }
  const Eigen::MatrixXd& embedding_grid() const { return embedding_grid_; }

 private:
  explicit Learner(LearnerOptions options) : options_(std::move(options)) {}
  struct Prepared;     // the window as transitions, the path and the starting values
  class SearchBounds;  // the searched values' ranges in one update
  // What Update and FitPolicy share: the window checked and flattened, the path, the starting
  // hyper-parameters (warm starts, options, medians); sets the first window's scales (and
  // rbf-grid's grid). `check` runs on the flattened window before anything changes the learner.
  absl::StatusOr<Prepared> Prepare(
      const std::vector<Rollout>& window,
      const std::function<absl::Status(const TransitionData&)>& check);
  // Sec. 2.6 (3) and the policy's fit with `weights`, then the in-sample noise
  // (policy_noise_in_sample): into result's policy and its diagnostics' policy timings.
  absl::Status SearchAndFitPolicy(const LearnerPath& path, const TransitionData& data,
                                  const SearchBounds& bounds, const Eigen::VectorXd& weights,
                                  HyperParameters* h, UpdateResult* result) const;

  LearnerOptions options_;
  int updates_ = 0;
  // Warm starts carried between updates.
  std::optional<HyperParameters> last_hyper_;
  std::optional<HyperParameters> last_fit_hyper_;  // FitPolicy's own (policy fields used)
  double last_eta_ = 0.0;
  // Data scales of the first window (search ranges, see LearnerOptions::search_range).
  std::vector<double> state_scale_, action_scale_;
  double action_power_ = 0.0;
  Eigen::MatrixXd value_grid_, embedding_grid_;  // kRbfGrid's centres (value_grid())
};

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_LEARNER_H_
