#include "sim/experiment.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <tuple>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/environments.h"
#include "sim/experiment_csv.h"
#include "sim/pendulum.h"
#include "sim/reaching.h"
#include "sim/rollout_loop.h"
#include "tests/sim/test_policies.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_sim::ConstantPolicy;

ExperimentOptions Defaults(const std::string& env, const std::string& init = "") {
  absl::StatusOr<ExperimentOptions> o = DefaultExperimentOptions(env, init);
  EXPECT_TRUE(o.ok()) << o.status();
  return *o;
}

// A pendulum run small enough for a unit test: tiny windows, few features, few evaluations.
ExperimentOptions Tiny() {
  ExperimentOptions o = Defaults("pendulum");
  o.trials = 2;
  o.iterations = 2;
  o.initial_rollouts = 4;
  o.rollouts_per_iteration = 2;
  o.window_rollouts = 4;
  o.eval_rollouts = 5;
  o.learner.num_features_value = o.learner.num_features_embedding = o.learner.num_features_policy =
      20;
  o.learner.search_sweeps = 1;
  return o;
}

TEST(ExperimentOptionsTest, DefaultsOfEveryEnvironmentValidate) {
  for (const std::string env : {"pendulum", "reaching", "puddle"}) {
    const ExperimentOptions o = Defaults(env);
    EXPECT_TRUE(o.Validate().ok()) << env << ": " << o.Validate();
    EXPECT_EQ(o.learner.num_features_value, 500) << env;
    EXPECT_DOUBLE_EQ(o.learner.epsilon, 0.5) << env;
    EXPECT_GT(o.exploration_std, 0.0) << env;
  }
  EXPECT_TRUE(Defaults("pendulum", "down").Validate().ok());
}

TEST(ExperimentOptionsTest, DefaultsFollowThePaperPerEnvironment) {
  const ExperimentOptions pendulum = Defaults("pendulum");
  EXPECT_EQ(pendulum.init, "uniform");
  EXPECT_DOUBLE_EQ(pendulum.exploration_std, 30.0);
  EXPECT_DOUBLE_EQ(pendulum.learner.gamma, 0.98);
  EXPECT_EQ(pendulum.learner.periodic, (std::vector<bool>{true, false}));
  EXPECT_TRUE(pendulum.learner.optimize_value_bandwidths);
  EXPECT_TRUE(pendulum.learner.optimize_policy);
  const ExperimentOptions reaching = Defaults("reaching");
  EXPECT_DOUBLE_EQ(reaching.learner.gamma, 0.96);
  EXPECT_EQ(reaching.learner.periodic, (std::vector<bool>{true, true, false, false}));
  const ExperimentOptions puddle = Defaults("puddle");
  EXPECT_EQ(puddle.learner.state_dim, 400);
  EXPECT_EQ(puddle.learner.num_groups(), 1);
  // V's bandwidth is searched (the paper's fixed 0.5 per pixel leaves the dual unbounded here).
  EXPECT_TRUE(puddle.learner.hyper.value_bandwidths.empty());
  EXPECT_TRUE(puddle.learner.optimize_value_bandwidths);
  EXPECT_DOUBLE_EQ(puddle.learner.alpha_l2, 1e-9);
}

TEST(ExperimentOptionsTest, ValueBandwidthSpecFixesSearchesOrRefuses) {
  LearnerOptions o = Defaults("pendulum").learner;  // two groups: theta, theta_dot
  ASSERT_TRUE(ApplyValueBandwidthSpec("", &o).ok());
  EXPECT_TRUE(o.optimize_value_bandwidths);  // untouched
  ASSERT_TRUE(ApplyValueBandwidthSpec("0.5,3", &o).ok());
  EXPECT_EQ(o.hyper.value_bandwidths, (std::vector<double>{0.5, 3.0}));
  EXPECT_FALSE(o.optimize_value_bandwidths);
  ASSERT_TRUE(ApplyValueBandwidthSpec("2", &o).ok());
  EXPECT_EQ(o.hyper.value_bandwidths, (std::vector<double>{2.0, 2.0}));
  ASSERT_TRUE(ApplyValueBandwidthSpec("0", &o).ok());
  EXPECT_TRUE(o.hyper.value_bandwidths.empty());
  EXPECT_TRUE(o.optimize_value_bandwidths);
  const std::pair<const char*, const char*> bad[] = {
      {"0.5,3,1", "has 3 values; the environment has 2 bandwidth groups"},
      {"0.5,x", "'x' is not a finite number >= 0"},
      {"-1", "'-1' is not a finite number >= 0"},
      {"nan", "'nan' is not a finite number >= 0"},
      {"0,3", "0 (search) is only valid alone"},
  };
  for (const auto& [spec, message] : bad) {
    LearnerOptions before = o;
    const absl::Status st = ApplyValueBandwidthSpec(spec, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << spec;
    EXPECT_THAT(std::string(st.message()), HasSubstr(message)) << spec;
    EXPECT_EQ(o.hyper.value_bandwidths, before.hyper.value_bandwidths) << spec;
  }
}

TEST(ExperimentOptionsTest, EmbeddingSpecFixesActionBandwidthAndRegularizerTogether) {
  LearnerOptions o = Defaults("pendulum").learner;  // one action dim
  ASSERT_TRUE(ApplyEmbeddingSpec("", "", &o).ok());
  EXPECT_TRUE(o.optimize_embedding);  // untouched
  ASSERT_TRUE(ApplyEmbeddingSpec("10", "0.1", &o).ok());
  EXPECT_EQ(o.hyper.action_bandwidths, (std::vector<double>{10.0}));
  EXPECT_DOUBLE_EQ(o.hyper.embedding_regularizer, 0.1);
  EXPECT_FALSE(o.optimize_embedding);
  LearnerOptions reaching = Defaults("reaching").learner;  // two action dims
  ASSERT_TRUE(ApplyEmbeddingSpec("5", "0.01", &reaching).ok());
  EXPECT_EQ(reaching.hyper.action_bandwidths, (std::vector<double>{5.0, 5.0}));
  const std::tuple<const char*, const char*, const char*> bad[] = {
      {"10", "", "give both or neither"},
      {"", "0.1", "give both or neither"},
      {"10,3", "0.1", "has 2 values; the environment has 1 action dims"},
      {"0", "0.1", "--action_bandwidth '0': '0' is not a finite number > 0"},
      {"10", "-1", "--embedding_regularizer '-1' is not a finite number > 0"},
      {"10", "inf", "--embedding_regularizer 'inf' is not a finite number > 0"},
  };
  for (const auto& [abw, lc, message] : bad) {
    LearnerOptions fresh = Defaults("pendulum").learner;
    const absl::Status st = ApplyEmbeddingSpec(abw, lc, &fresh);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << abw << " " << lc;
    EXPECT_THAT(std::string(st.message()), HasSubstr(message)) << abw << " " << lc;
    EXPECT_TRUE(fresh.optimize_embedding);  // unchanged on error
    EXPECT_TRUE(fresh.hyper.action_bandwidths.empty());
  }
}

TEST(ExperimentOptionsTest, PolicyBandwidthSpecFixesOnlyTheBandwidthsOrRefuses) {
  LearnerOptions o = Defaults("pendulum").learner;
  ASSERT_TRUE(ApplyPolicyBandwidthSpec("", &o).ok());
  EXPECT_TRUE(o.optimize_policy_bandwidths);  // untouched
  ASSERT_TRUE(ApplyPolicyBandwidthSpec("0.5,3", &o).ok());
  EXPECT_EQ(o.hyper.policy_bandwidths, (std::vector<double>{0.5, 3.0}));
  EXPECT_FALSE(o.optimize_policy_bandwidths);
  EXPECT_TRUE(o.optimize_policy);  // prior and noise still searched
  ASSERT_TRUE(ApplyPolicyBandwidthSpec("2", &o).ok());
  EXPECT_EQ(o.hyper.policy_bandwidths, (std::vector<double>{2.0, 2.0}));
  for (const auto& [spec, message] : std::vector<std::pair<std::string, std::string>>{
           {"0.5,3,1", "has 3 values; the environment has 2 bandwidth groups"},
           {"0", "'0' is not a finite number > 0"},
           {"1,inf", "'inf' is not a finite number > 0"}}) {
    const absl::Status st = ApplyPolicyBandwidthSpec(spec, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << spec;
    EXPECT_THAT(std::string(st.message()), HasSubstr("--policy_bandwidth '" + spec + "'"));
    EXPECT_THAT(std::string(st.message()), HasSubstr(message)) << spec;
    EXPECT_EQ(o.hyper.policy_bandwidths, (std::vector<double>{2.0, 2.0})) << spec;
  }
}

TEST(ExperimentOptionsTest, FormatHyperShowsTheEmbeddingStateBandwidthsOnlyWhenSeparate) {
  HyperParameters h;
  h.value_bandwidths = {0.5, 3};
  h.action_bandwidths = {10};
  h.embedding_regularizer = 0.1;
  h.policy_bandwidths = {0.4, 2};
  h.policy_prior_variance = 100;
  h.policy_noise_variance = 9;
  EXPECT_EQ(FormatHyper(h),
            "V bw [0.5 3] | a bw [10] l_C 0.1 | policy bw [0.4 2] prior var 100 noise var 9");
  h.embedding_state_bandwidths = {0.7, 4.5};
  EXPECT_EQ(FormatHyper(h), "V bw [0.5 3] | s bw [0.7 4.5] a bw [10] l_C 0.1 | policy bw "
                            "[0.4 2] prior var 100 noise var 9");
  // The sample-based model reports no embedding (empty action bandwidths).
  h.embedding_state_bandwidths.clear();
  h.action_bandwidths.clear();
  h.embedding_regularizer = 0;
  EXPECT_EQ(FormatHyper(h), "V bw [0.5 3] | no embedding (samples) | policy bw [0.4 2] prior "
                            "var 100 noise var 9");
  // The regression-based sparse GP's l_2 factor, only when it is not its default 1.
  h.policy_ridge_factor = 0.25;
  EXPECT_EQ(FormatHyper(h), "V bw [0.5 3] | no embedding (samples) | policy bw [0.4 2] prior "
                            "var 100 noise var 9 ridge factor 0.25");
}

TEST(ExperimentOptionsTest, ValueCvCriterionParsesEveryNameAndRefusesOthers) {
  LearnerOptions o;
  for (ValueCvCriterion c : {ValueCvCriterion::kHeldOutDual, ValueCvCriterion::kSampledTdError,
                             ValueCvCriterion::kPredictedTdError,
                             ValueCvCriterion::kMonteCarloReturn,
                             ValueCvCriterion::kLstdTdError,
                             ValueCvCriterion::kAbsoluteTdError}) {
    ASSERT_TRUE(ApplyValueCvCriterion(ValueCvCriterionName(c), &o).ok());
    EXPECT_EQ(o.value_cv, c);
  }
  EXPECT_EQ(std::string(ValueCvCriterionName(ValueCvCriterion::kPredictedTdError)),
            "td-predicted");
  ASSERT_TRUE(ApplyValueCvCriterion("td-predicted", &o).ok());
  const absl::Status st = ApplyValueCvCriterion("TD", &o);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--value_cv 'TD' is not valid"));
  EXPECT_EQ(o.value_cv, ValueCvCriterion::kPredictedTdError);  // unchanged
}

TEST(ExperimentOptionsTest, TransitionModelParsesBothNamesAndRefusesOthers) {
  LearnerOptions o;
  ASSERT_TRUE(ApplyTransitionModel("samples", &o).ok());
  EXPECT_EQ(o.transition_model, TransitionModel::kSamples);
  const absl::Status st = ApplyTransitionModel("sample", &o);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()),
              HasSubstr("--transition_model 'sample' is not valid; valid: embedding, samples"));
  EXPECT_EQ(o.transition_model, TransitionModel::kSamples);  // unchanged
  ASSERT_TRUE(ApplyTransitionModel("embedding", &o).ok());
  EXPECT_EQ(o.transition_model, TransitionModel::kEmbedding);
}

TEST(ExperimentOptionsTest, OnOffFlagsHaveTheirEnvironmentsDefaultAndParseTheirNames) {
  // --policy_noise (the pendulum's and reaching's default in-sample) and --value_range (the
  // pendulum's window):
  // "" keeps the experiment's default, the two names set it, anything else is refused with the
  // flag, the value and the valid names, and changes nothing.
  struct Flag {
    absl::Status (*apply)(const std::string&, LearnerOptions*);
    bool LearnerOptions::*field;
    std::vector<std::string> on_envs;  // the first is tested below
    const char* off;
    const char* on;
    const char* bad;
    const char* message;
  };
  const Flag flags[] = {
      {ApplyPolicyNoiseEstimate, &LearnerOptions::policy_noise_in_sample,
       {"reaching", "pendulum"}, "cv", "in-sample", "insample",
       "--policy_noise 'insample' is not valid; valid: cv, in-sample"},
      {ApplyValueRange, &LearnerOptions::value_range_from_window, {"pendulum"}, "first",
       "window", "windows", "--value_range 'windows' is not valid; valid: first, window"},
  };
  for (const Flag& f : flags) {
    for (const char* env : {"pendulum", "reaching", "puddle"}) {
      const bool on = std::find(f.on_envs.begin(), f.on_envs.end(), env) != f.on_envs.end();
      EXPECT_EQ(Defaults(env).learner.*f.field, on) << env << " " << f.on;
    }
    LearnerOptions o = Defaults(f.on_envs.front()).learner;
    ASSERT_TRUE(f.apply("", &o).ok());  // the experiment's default stays
    EXPECT_TRUE(o.*f.field) << f.on;
    ASSERT_TRUE(f.apply(f.off, &o).ok());
    EXPECT_FALSE(o.*f.field) << f.off;
    const absl::Status st = f.apply(f.bad, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(st.message()), HasSubstr(f.message));
    EXPECT_FALSE(o.*f.field) << "unchanged by " << f.bad;
    ASSERT_TRUE(f.apply(f.on, &o).ok());
    EXPECT_TRUE(o.*f.field) << f.on;
  }
}

TEST(ExperimentOptionsTest, PolicyVarianceSpecFixesNoiseAndPriorAndNeedsFixedBandwidths) {
  LearnerOptions o = Defaults("pendulum").learner;
  ASSERT_TRUE(ApplyPolicyVarianceSpec(0.0, 0.0, &o).ok());
  EXPECT_TRUE(o.optimize_policy);
  // The search of the policy's bandwidths is still on: refused, nothing changed.
  absl::Status st = ApplyPolicyVarianceSpec(10.0, 30.0, &o);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--policy_bandwidth"));
  EXPECT_TRUE(o.optimize_policy);
  ASSERT_TRUE(ApplyPolicyBandwidthSpec("0.5,3", &o).ok());
  for (auto [noise, prior, flag] : {std::tuple{10.0, 0.0, "--policy_prior_std is 0"},
                                    std::tuple{-1.0, 30.0, "--policy_noise_std is -1"},
                                    std::tuple{10.0, HUGE_VAL, "--policy_prior_std is inf"}}) {
    st = ApplyPolicyVarianceSpec(noise, prior, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << flag;
    EXPECT_THAT(std::string(st.message()), HasSubstr(flag));
    EXPECT_TRUE(o.optimize_policy);
  }
  ASSERT_TRUE(ApplyPolicyVarianceSpec(10.0, 30.0, &o).ok());
  EXPECT_FALSE(o.optimize_policy);
  EXPECT_EQ(o.hyper.policy_noise_variance, 100.0);
  EXPECT_EQ(o.hyper.policy_prior_variance, 900.0);
}

TEST(ExperimentOptionsTest, PolicyRidgeFactorIsSparseGpsOnly) {
  LearnerOptions o = Defaults("pendulum").learner;
  ASSERT_TRUE(ApplyPolicyRidgeFactor(0.0, &o).ok());
  EXPECT_EQ(o.hyper.policy_ridge_factor, 1.0);
  absl::Status st = ApplyPolicyRidgeFactor(30.0, &o);  // the default method, rff
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--method=sparse-gp only; the method is 'rff'"));
  EXPECT_EQ(o.hyper.policy_ridge_factor, 1.0);
  o.method = LearnerMethod::kSparseRegression;
  for (double bad : {-1.0, std::nan(""), HUGE_VAL}) {
    st = ApplyPolicyRidgeFactor(bad, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(std::string(st.message()), HasSubstr("--policy_ridge_factor is ")) << bad;
    EXPECT_EQ(o.hyper.policy_ridge_factor, 1.0);
  }
  ASSERT_TRUE(ApplyPolicyRidgeFactor(30.0, &o).ok());
  EXPECT_EQ(o.hyper.policy_ridge_factor, 30.0);
}

TEST(ExperimentOptionsTest, MinPolicyNoiseStdSetsTheVarianceFloor) {
  LearnerOptions o = Defaults("pendulum").learner;
  const double before = o.min_policy_noise_variance;
  ASSERT_TRUE(ApplyMinPolicyNoiseStd(0.0, &o).ok());
  EXPECT_EQ(o.min_policy_noise_variance, before);
  ASSERT_TRUE(ApplyMinPolicyNoiseStd(5.0, &o).ok());
  EXPECT_EQ(o.min_policy_noise_variance, 25.0);
  for (double bad : {-1.0, std::nan(""), HUGE_VAL}) {
    const absl::Status st = ApplyMinPolicyNoiseStd(bad, &o);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(std::string(st.message()), HasSubstr("--min_policy_noise_std is ")) << bad;
    EXPECT_EQ(o.min_policy_noise_variance, 25.0);
  }
}

TEST(ExperimentOptionsTest, RejectsBadValuesNamingTheField) {
  struct Case {
    void (*mutate)(ExperimentOptions&);
    const char* message;
  };
  const Case cases[] = {
      {[](ExperimentOptions& o) { o.trials = 0; }, "trials must be in [1, 10000], got 0"},
      {[](ExperimentOptions& o) { o.first_trial = -1; },
       "first_trial must be in [0, 1000000], got -1"},
      {[](ExperimentOptions& o) { o.iterations = -1; }, "iterations must be in"},
      {[](ExperimentOptions& o) { o.initial_rollouts = 1; }, "initial_rollouts must be in [2"},
      {[](ExperimentOptions& o) { o.rollouts_per_iteration = 0; }, "rollouts_per_iteration"},
      {[](ExperimentOptions& o) { o.window_rollouts = 1; }, "window_rollouts must be in [2"},
      {[](ExperimentOptions& o) { o.eval_rollouts = 0; }, "eval_rollouts must be in [1"},
      {[](ExperimentOptions& o) { o.exploration_std = -1; }, "exploration_std must be >= 0"},
      {[](ExperimentOptions& o) { o.exploration_std = NAN; }, "exploration_std"},
      // Their squares are variances (before: "GaussianPolicy.noise_variance must be positive").
      {[](ExperimentOptions& o) { o.exploration_std = 1e-300; },
       "exploration_std is 1e-300; its square, a policy's noise variance, is 0"},
      {[](ExperimentOptions& o) { o.exploration_std = 1e300; },
       "exploration_std is 1e+300; its square, a policy's noise variance, is not a finite"},
      {[](ExperimentOptions& o) { o.eval_mean_noise_std = 1e-200; }, "eval_mean_noise_std is 1e-200; its square"},
      {[](ExperimentOptions& o) { o.exploration_std = 1e-160; },
       "exploration_std is 1e-160; its square, a policy's noise variance, is below the smallest "
       "normal double; expected 1e-150 to 1e150"},
      {[](ExperimentOptions& o) { o.eval_mean_noise_std = -2; },
       "eval_mean_noise_std must be >= 0 and finite (0: no noise), got -2"},
      {[](ExperimentOptions& o) { o.env = "cartpole"; }, "environment 'cartpole' is unknown"},
      {[](ExperimentOptions& o) { o.init = "sideways"; }, "sideways"},
      {[](ExperimentOptions& o) { o.eval_init = "sideways"; }, "eval_init 'sideways'"},
      {[](ExperimentOptions& o) { o.learner.epsilon = 0; }, "epsilon"},
      {[](ExperimentOptions& o) {
         o.env = "reaching";
         o.init = "";
       },
       "learner.state_dim is 2 but environment 'reaching' has observation_dim 4"},
      {[](ExperimentOptions& o) { o.learner.action_bounds.high(0) = 10; }, "learner.action_bounds"},
      // The pendulum's roll-outs have 50 +- 49.5 steps (max_steps 2000 hardly cuts them): 58 of
      // them are 2900 +- 377 transitions, whose mean + 3 sd is above the default cap of 4000.
      {[](ExperimentOptions& o) {
         o.learner.method = LearnerMethod::kExact;
         o.window_rollouts = 58;
       },
       "window_rollouts 58 (roll-outs of 50.0 +- 49.5 steps: 2900 +- 377 transitions per window; "
       "its mean + 3 sd): 4031 transitions, more than max_exact_transitions = 4000: method = "
       "exact"},
      {[](ExperimentOptions& o) {
         o.learner.method = LearnerMethod::kFeaturesExactDual;
         o.window_rollouts = 60;
         o.learner.max_exact_transitions = 2000;
       },
       "method = rff-exact-dual"},
      {[](ExperimentOptions& o) { o.learner.max_exact_transitions = -5; },
       "max_exact_transitions must be >= 0"},
  };
  for (const Case& c : cases) {
    ExperimentOptions o = Defaults("pendulum");
    c.mutate(o);
    const absl::Status s = o.Validate();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.message;
    EXPECT_THAT(s.message(), HasSubstr(c.message));
  }
}

TEST(ExperimentOptionsTest, TheExactCapBindsOnlyTheExactMethodsAndZeroLiftsIt) {
  ExperimentOptions o = Defaults("pendulum");
  o.window_rollouts = 58;  // mean + 3 sd: 4031 transitions
  EXPECT_TRUE(o.Validate().ok()) << "rff: no cap";
  o.learner.method = LearnerMethod::kExact;
  EXPECT_FALSE(o.Validate().ok());
  o.learner.max_exact_transitions = 0;
  EXPECT_TRUE(o.Validate().ok()) << "0: no cap";
  o.learner.max_exact_transitions = 4000;
  o.window_rollouts = 57;  // mean + 3 sd: 3971, under the cap
  EXPECT_TRUE(o.Validate().ok());
}

TEST(ExperimentOptionsTest, UnknownEnvironmentHasNoDefaults) {
  // "robot" is unknown to sim/ until robot_bridge/ registers it (not in this test binary).
  EXPECT_THAT(DefaultExperimentOptions("robot").status().message(),
              HasSubstr("environment 'robot' is unknown"));
  EXPECT_FALSE(DefaultExperimentOptions("cartpole").ok());
  EXPECT_DOUBLE_EQ(DefaultExplorationStd("cartpole"), 0.0);
}

// A registered environment is made by MakeEnvironment and listed; names cannot be taken twice.
TEST(EnvironmentRegistryTest, RegisteredEnvironmentsAreMadeAndListed) {
  ASSERT_TRUE(RegisterEnvironment("test-reaching-twin", [](const EnvironmentOptions& o) {
                return MakeEnvironment("reaching", o);
              }).ok());
  EXPECT_EQ(EnvironmentNames().back(), "test-reaching-twin");
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("test-reaching-twin");
  ASSERT_TRUE(env.ok()) << env.status();
  EXPECT_EQ((*env)->name(), "reaching");
  const auto again = [](const EnvironmentOptions& o) { return MakeEnvironment("puddle", o); };
  EXPECT_TRUE(absl::IsAlreadyExists(RegisterEnvironment("test-reaching-twin", again)));
  EXPECT_TRUE(absl::IsAlreadyExists(RegisterEnvironment("pendulum", again)));
  EXPECT_THAT(MakeEnvironment("nope").status().message(), HasSubstr("test-reaching-twin"));
}

TEST(EvaluatePolicyTest, IsRepeatableWithTheFixedEvaluationSeed) {
  ExperimentOptions o = Defaults("pendulum");
  o.eval_rollouts = 20;
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("pendulum");
  ASSERT_TRUE(env.ok());
  const auto policy = ConstantPolicy(2, (*env)->action_bounds(), 0.0, 5.0);
  absl::StatusOr<Evaluation> a = EvaluatePolicy(**env, policy, o);
  absl::StatusOr<Evaluation> b = EvaluatePolicy(**env, policy, o);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->mean_reward, b->mean_reward);
  EXPECT_EQ(a->transitions, b->transitions);
  EXPECT_TRUE(std::isnan(a->metrics.goal_fraction));
  EXPECT_TRUE(std::isnan(a->metrics.reaching_distance));
  o.eval_seed = 99;
  absl::StatusOr<Evaluation> c = EvaluatePolicy(**env, policy, o);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(a->mean_reward, c->mean_reward);
}

TEST(EvaluatePolicyTest, ReachingDistanceOfAStillArmIsItsStartDistance) {
  ExperimentOptions o = Defaults("reaching");
  o.eval_rollouts = 10;
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("reaching");
  ASSERT_TRUE(env.ok());
  const auto still = ConstantPolicy(4, (*env)->action_bounds(), 0.0);
  absl::StatusOr<Evaluation> e = EvaluatePolicy(**env, still, o);
  ASSERT_TRUE(e.ok()) << e.status();
  // Stretched out at [0, 2]; x_des = [0.5, 0].
  EXPECT_NEAR(e->metrics.reaching_distance, std::sqrt(0.25 + 4.0), 1e-9);
  EXPECT_NEAR(e->metrics.reaching_distance_per_rollout, std::sqrt(0.25 + 4.0), 1e-9);
  EXPECT_TRUE(std::isnan(e->metrics.goal_fraction));
}

// Slow reference for both distance metrics: replay the evaluation's roll-outs by hand (same
// seed, same roll-out loop) and average the last-half distances both ways.
TEST(EvaluatePolicyTest, ReachingDistancePoolsTheLastHalfStepsAndAlsoAveragesPerRollout) {
  ExperimentOptions o = Defaults("reaching");
  o.eval_rollouts = 40;
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("reaching");
  ASSERT_TRUE(env.ok());
  const ReachingReferencePolicy policy(0.1, /*stddev=*/5.0);
  absl::StatusOr<Evaluation> e = EvaluatePolicy(**env, policy, o);
  ASSERT_TRUE(e.ok()) << e.status();

  Rng rng(o.eval_seed);
  RolloutOptions ro;
  ro.max_steps = o.max_steps;
  double pooled = 0.0, per_rollout = 0.0;
  int pooled_steps = 0;
  for (int i = 0; i < o.eval_rollouts; ++i) {
    RolloutTrace trace;
    absl::StatusOr<Rollout> r = RunRollout(**env, policy, rng, ro, &trace);
    ASSERT_TRUE(r.ok());
    std::vector<double> last_half;
    for (int t = r->steps() / 2; t < r->steps(); ++t) {
      last_half.push_back(
          (Reaching::EndEffector(trace.states(t, 0), trace.states(t, 1)) - Reaching::Target())
              .norm());
    }
    double sum = 0.0;
    for (double d : last_half) sum += d;
    pooled += sum;
    pooled_steps += static_cast<int>(last_half.size());
    per_rollout += sum / static_cast<double>(last_half.size());
  }
  EXPECT_NEAR(e->metrics.reaching_distance, pooled / pooled_steps, 1e-12);
  EXPECT_NEAR(e->metrics.reaching_distance_per_rollout, per_rollout / o.eval_rollouts, 1e-12);
  // Short roll-outs never get near the target, so averaging per roll-out weighs them more.
  EXPECT_GT(e->metrics.reaching_distance_per_rollout, e->metrics.reaching_distance);
}

// The task's target (distance < 0.1) is reachable at the default control period: the
// hand-written reference controller gets there on the evaluation protocol.
TEST(EvaluateReferenceTest, TheReachingReferenceControllerMeetsTheDistanceTarget) {
  ExperimentOptions o = Defaults("reaching");
  absl::StatusOr<Evaluation> e = EvaluateReference(o);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_LT(e->metrics.reaching_distance, 0.1);
  EXPECT_GT(e->mean_reward, -1.0);
  EXPECT_TRUE(absl::IsNotFound(EvaluateReference(Defaults("pendulum")).status()));
}

// With action noise the reference controller scores worse the more noise (the yardstick for
// a learned stochastic policy); noise 0 is the deterministic controller; bad stds are refused.
TEST(EvaluateReferenceTest, NoisyReachingReferenceDegradesWithTheNoise) {
  ExperimentOptions o = Defaults("reaching");
  o.eval_rollouts = 40;
  const absl::StatusOr<Evaluation> none = EvaluateReference(o);
  const absl::StatusOr<Evaluation> zero = EvaluateReference(o, 0.0);
  const absl::StatusOr<Evaluation> some = EvaluateReference(o, 10.0);
  const absl::StatusOr<Evaluation> more = EvaluateReference(o, 25.0);
  ASSERT_TRUE(none.ok() && zero.ok() && some.ok() && more.ok());
  EXPECT_EQ(zero->metrics.reaching_distance, none->metrics.reaching_distance);
  EXPECT_GT(some->metrics.reaching_distance, none->metrics.reaching_distance + 0.02);
  EXPECT_GT(more->metrics.reaching_distance, some->metrics.reaching_distance + 0.05);
  EXPECT_LT(more->mean_reward, some->mean_reward);
  EXPECT_EQ(EvaluateReference(o, -1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EvaluateReference(Defaults("puddle"), 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<std::vector<double>> stds = ParseReferenceNoiseStds("0, 2.5,10");
  ASSERT_TRUE(stds.ok()) << stds.status();
  EXPECT_EQ(*stds, (std::vector<double>{0.0, 2.5, 10.0}));
  EXPECT_TRUE(ParseReferenceNoiseStds("")->empty());
  EXPECT_THAT(std::string(ParseReferenceNoiseStds("1,-2").status().message()),
              HasSubstr("--reference_noise_std '1,-2': '-2' is not a finite number >= 0"));
}

// The puddle world's "goal in most roll-outs" is reachable too: heading straight for the goal
// corner gets there in most evaluation roll-outs despite the 0.04 per-step reset.
TEST(EvaluateReferenceTest, ThePuddleReferenceControllerReachesTheGoalInMostRollouts) {
  ExperimentOptions o = Defaults("puddle");
  absl::StatusOr<Evaluation> e = EvaluateReference(o);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_GT(e->metrics.goal_fraction, 0.5);
  EXPECT_GT(e->mean_reward, -6.0);  // random: about -14.4
}

TEST(EvaluatePolicyTest, PuddleGoalFractionSeparatesHeadingForTheGoalFromStandingStill) {
  ExperimentOptions o = Defaults("puddle");
  o.eval_rollouts = 30;
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("puddle");
  ASSERT_TRUE(env.ok());
  const auto towards = ConstantPolicy(400, (*env)->action_bounds(), 1.0);
  const auto still = ConstantPolicy(400, (*env)->action_bounds(), 0.0);
  absl::StatusOr<Evaluation> go = EvaluatePolicy(**env, towards, o);
  absl::StatusOr<Evaluation> stay = EvaluatePolicy(**env, still, o);
  ASSERT_TRUE(go.ok() && stay.ok());
  EXPECT_GT(go->metrics.goal_fraction, 0.5);
  EXPECT_LT(stay->metrics.goal_fraction, 0.1);
  EXPECT_GT(go->mean_reward, stay->mean_reward);
}

TEST(RunTrialTest, RecordsFollowTheProtocol) {
  const ExperimentOptions o = Tiny();
  int calls = 0;
  absl::StatusOr<TrialResult> r = RunTrial(o, 0, [&](const IterationRecord&) { ++calls; });
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->records.size(), 3u);
  EXPECT_EQ(calls, 3);
  const IterationRecord& first = r->records[0];
  EXPECT_EQ(first.iteration, 0);
  EXPECT_EQ(first.rollouts, 0);
  EXPECT_EQ(first.transitions, 0);
  EXPECT_TRUE(std::isnan(first.eta));
  EXPECT_EQ(first.update_seconds, 0.0);
  // Iteration 1 learns from the initial roll-outs; iteration 2 after 2 more (window of 4).
  EXPECT_EQ(r->records[1].rollouts, 4);
  EXPECT_EQ(r->records[2].rollouts, 6);
  for (int k = 1; k <= 2; ++k) {
    const IterationRecord& rec = r->records[k];
    EXPECT_EQ(rec.trial, 0);
    EXPECT_EQ(rec.iteration, k);
    EXPECT_GT(rec.transitions, 0);
    EXPECT_TRUE(std::isfinite(rec.eval_mean_reward));
    EXPECT_GT(rec.update_seconds, 0.0);
    if (rec.policy_updated) {
      EXPECT_GT(rec.eta, 0.0);
      EXPECT_GT(rec.ess, 0.0);
    } else {
      EXPECT_FALSE(rec.dual_message.empty());
    }
  }
  ASSERT_NE(r->final_policy, nullptr);
  EXPECT_FALSE(FormatProgress(r->records[1], o.iterations).empty());
}

TEST(FormatProgressTest, SaysWhenTheUpdateFellBackToTheSearchBasis) {
  IterationRecord r;
  r.iteration = 1;
  r.policy_updated = true;
  EXPECT_THAT(FormatProgress(r, 5),
              ::testing::Not(HasSubstr(UpdateDiagnostics::kUpdateBasisFallbackNote)));
  r.update_basis_fallback = true;
  EXPECT_THAT(FormatProgress(r, 5), HasSubstr(UpdateDiagnostics::kUpdateBasisFallbackNote));
}

TEST(FormatRewardTest, TwoDecimalsUnlessASmallNonzeroValueWouldPrintAsZero) {
  EXPECT_EQ(FormatReward(-19.3217), "-19.32");
  EXPECT_EQ(FormatReward(-101.0), "-101.00");
  EXPECT_EQ(FormatReward(0.0), "0.00");
  EXPECT_EQ(FormatReward(0.0123), "0.01");
  EXPECT_EQ(FormatReward(1.234e-4), "0.00012");
  EXPECT_EQ(FormatReward(-0.0049), "-0.0049");
  // The progress line uses it: the robot's rewards of about 1e-4 per step.
  IterationRecord r;
  r.iteration = 0;
  r.eval_mean_reward = 2.5e-4;
  EXPECT_THAT(FormatProgress(r, 5), HasSubstr("eval 0.00025 | exploratory policy"));
  r.iteration = 1;
  r.policy_updated = true;
  r.window_mean_reward = -3.1e-5;
  EXPECT_THAT(FormatProgress(r, 5), HasSubstr("(reward -3.1e-05) | eval 0.00025"));
}

TEST(RunTrialTest, MeanPolicyEvaluationIsTheMeansOwnAndLeavesTheProtocolUnchanged) {
  ExperimentOptions o = Tiny();
  o.trials = 1;
  absl::StatusOr<TrialResult> plain = RunTrial(o, 0);
  o.eval_mean_policy = true;
  absl::StatusOr<TrialResult> with_mean = RunTrial(o, 0);
  ASSERT_TRUE(plain.ok() && with_mean.ok()) << plain.status() << with_mean.status();
  ASSERT_EQ(plain->records.size(), with_mean->records.size());
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("pendulum");
  ASSERT_TRUE(env.ok());
  for (size_t k = 0; k < plain->records.size(); ++k) {
    const IterationRecord& a = plain->records[k];
    const IterationRecord& b = with_mean->records[k];
    // The stochastic evaluation, the learning and the CSV row are untouched.
    EXPECT_EQ(a.eval_mean_reward, b.eval_mean_reward) << k;
    if (k > 0) {
      EXPECT_EQ(a.eta, b.eta) << k;  // NaN at iteration 0
    }
    EXPECT_TRUE(std::isnan(a.mean_policy_eval_reward));
    EXPECT_TRUE(std::isfinite(b.mean_policy_eval_reward));
    EXPECT_THAT(FormatProgress(b, o.iterations), HasSubstr("mean policy: eval"));
    EXPECT_THAT(FormatProgress(a, o.iterations), ::testing::Not(HasSubstr("mean policy")));
  }
  // It is the evaluation of the final policy's mean, written out.
  absl::StatusOr<Evaluation> direct =
      EvaluatePolicy(**env, MeanPolicy(with_mean->final_policy), o);
  ASSERT_TRUE(direct.ok());
  EXPECT_EQ(with_mean->records.back().mean_policy_eval_reward, direct->mean_reward);
  // The exploratory policy (iteration 0) has mean 0 and noise: its mean is a different policy.
  EXPECT_NE(with_mean->records[0].mean_policy_eval_reward, with_mean->records[0].eval_mean_reward);
}

TEST(RunTrialTest, MeanPolicyWithNoiseIsTheMeanScoredWithThatNoise) {
  ExperimentOptions o = Tiny();
  o.trials = 1;
  o.eval_mean_policy = true;
  absl::StatusOr<TrialResult> noiseless = RunTrial(o, 0);
  o.eval_mean_noise_std = 7.0;
  absl::StatusOr<TrialResult> noisy = RunTrial(o, 0);
  ASSERT_TRUE(noiseless.ok() && noisy.ok()) << noiseless.status() << noisy.status();
  const IterationRecord& last = noisy->records.back();
  // The learning and the protocol's evaluation are untouched; the mean's score changes.
  EXPECT_EQ(last.eval_mean_reward, noiseless->records.back().eval_mean_reward);
  EXPECT_NE(last.mean_policy_eval_reward, noiseless->records.back().mean_policy_eval_reward);
  EXPECT_THAT(FormatProgress(last, o.iterations), HasSubstr("mean policy with noise sd 7: eval"));
  // Written out: the final policy's mean with variance 49 at every state.
  absl::StatusOr<std::unique_ptr<Environment>> env = MakeEnvironment("pendulum");
  ASSERT_TRUE(env.ok());
  absl::StatusOr<Evaluation> direct =
      EvaluatePolicy(**env, FixedVariancePolicy(noisy->final_policy, 49.0), o);
  ASSERT_TRUE(direct.ok());
  EXPECT_EQ(last.mean_policy_eval_reward, direct->mean_reward);
  Eigen::VectorXd mean;
  double variance = 0.0;
  FixedVariancePolicy(noisy->final_policy, 49.0).Evaluate(Eigen::Vector2d(0.3, -1.0), &mean,
                                                          &variance);
  EXPECT_EQ(variance, 49.0);
}

TEST(RunTrialTest, EvalInitScoresFromItsOwnStartsAndLeavesTheLearningAlone) {
  ExperimentOptions o = Tiny();
  o.init = "uniform";
  absl::StatusOr<TrialResult> uniform = RunTrial(o, 0);
  o.eval_init = "down";
  absl::StatusOr<TrialResult> uniform_eval_down = RunTrial(o, 0);
  o.init = "down";
  o.eval_init = "";
  absl::StatusOr<TrialResult> down = RunTrial(o, 0);
  ASSERT_TRUE(uniform.ok() && uniform_eval_down.ok() && down.ok());
  // Iteration 0 scores the same exploratory policy: from down starts as a down run does.
  EXPECT_EQ(uniform_eval_down->records[0].eval_mean_reward, down->records[0].eval_mean_reward);
  EXPECT_NE(uniform_eval_down->records[0].eval_mean_reward, uniform->records[0].eval_mean_reward);
  // The learning is the uniform run's: the same windows, the same updates.
  for (size_t k = 1; k < uniform->records.size(); ++k) {
    EXPECT_EQ(uniform_eval_down->records[k].eta, uniform->records[k].eta) << k;
    EXPECT_EQ(uniform_eval_down->records[k].transitions, uniform->records[k].transitions) << k;
  }
}

TEST(RunExperimentTest, SameSeedGivesIdenticalRows) {
  const ExperimentOptions o = Tiny();
  absl::StatusOr<std::vector<TrialResult>> a = RunExperiment(o);
  absl::StatusOr<std::vector<TrialResult>> b = RunExperiment(o);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status() << b.status();
  std::vector<IterationRecord> ra = AllRecords(*a), rb = AllRecords(*b);
  ASSERT_EQ(ra.size(), 6u);
  ASSERT_EQ(ra.size(), rb.size());
  for (size_t i = 0; i < ra.size(); ++i) {
    ra[i].update_seconds = rb[i].update_seconds = 0;  // wall time is the only difference
    EXPECT_EQ(ExperimentCsvRow(ra[i]), ExperimentCsvRow(rb[i])) << "row " << i;
  }
  // Trials differ from each other, and another seed changes the learned curves.
  EXPECT_NE(ra[1].eval_mean_reward, ra[4].eval_mean_reward);
  ExperimentOptions other = o;
  other.seed = 2;
  other.trials = 1;
  absl::StatusOr<std::vector<TrialResult>> c = RunExperiment(other);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(AllRecords(*c)[1].eval_mean_reward, ra[1].eval_mean_reward);
  // The exploratory policy's evaluation uses the fixed evaluation seed only.
  EXPECT_EQ(AllRecords(*c)[0].eval_mean_reward, ra[0].eval_mean_reward);
  EXPECT_EQ(ra[3].eval_mean_reward, ra[0].eval_mean_reward);
}

TEST(RunExperimentTest, FirstTrialRerunsALaterTrialExactly) {
  const ExperimentOptions o = Tiny();  // trials 0 and 1
  absl::StatusOr<std::vector<TrialResult>> both = RunExperiment(o);
  ExperimentOptions second = o;
  second.first_trial = 1;
  second.trials = 1;
  absl::StatusOr<std::vector<TrialResult>> alone = RunExperiment(second);
  ASSERT_TRUE(both.ok() && alone.ok()) << both.status() << alone.status();
  ASSERT_EQ(alone->size(), 1u);
  std::vector<IterationRecord> ra = (*both)[1].records, rb = (*alone)[0].records;
  ASSERT_EQ(ra.size(), rb.size());
  for (size_t i = 0; i < ra.size(); ++i) {
    EXPECT_EQ(rb[i].trial, 1);
    ra[i].update_seconds = rb[i].update_seconds = 0;  // wall time
    EXPECT_EQ(ExperimentCsvRow(ra[i]), ExperimentCsvRow(rb[i])) << "iteration " << i;
  }
  // Not trial 0's curve (that one is the first of `both`).
  EXPECT_NE((*both)[0].records[1].eval_mean_reward, rb[1].eval_mean_reward);
}

TEST(ExplorationTest, WhiteIsZeroMeanWithTheExplorationStd) {
  const ExperimentOptions o = Defaults("pendulum");
  auto env = MakeEnvironment("pendulum", {});
  ASSERT_TRUE(env.ok());
  Rng rng(3);
  auto p = DrawExploratoryPolicy(o, **env, rng);
  ASSERT_TRUE(p.ok()) << p.status();
  Eigen::VectorXd mean;
  double variance = 0;
  (*p)->Evaluate(Eigen::Vector2d(1.0, -2.0), &mean, &variance);
  EXPECT_EQ(mean(0), 0.0);
  EXPECT_DOUBLE_EQ(variance, 30.0 * 30.0);
}

TEST(ExplorationTest, FeedbackDrawsSmoothRandomFunctionsOfTheStatedSpread) {
  ExperimentOptions o = Defaults("pendulum");
  ASSERT_TRUE(ApplyExplorationSpec("feedback", "", &o).ok());
  auto env = MakeEnvironment("pendulum", {});
  ASSERT_TRUE(env.ok());
  Rng rng(5);
  // Across draws, f at a fixed state has mean 0 and standard deviation ~30 (the RFF draw's
  // z^T z is ~1, not exactly: 15 % slack over 400 draws); the noise is 15 (a quarter of the
  // variance); f is smooth: a nearby state (0.05 rad, 0.2 rad/s away, far inside the
  // bandwidths 1 and 4) moves it by a small fraction of the spread, and a state across the
  // circle is nearly independent of it.
  const Eigen::Vector2d s0(0.3, 1.0), near(0.35, 1.2), far(0.3 + M_PI, -3.0);
  double sum = 0, sum_sq = 0, near_sq = 0, far_prod = 0;
  const int draws = 400;
  for (int k = 0; k < draws; ++k) {
    auto p = DrawExploratoryPolicy(o, **env, rng);
    ASSERT_TRUE(p.ok()) << p.status();
    Eigen::VectorXd m0, m1, m2;
    double v = 0;
    (*p)->Evaluate(s0, &m0, &v);
    EXPECT_DOUBLE_EQ(v, 15.0 * 15.0);
    (*p)->Evaluate(near, &m1, &v);
    (*p)->Evaluate(far, &m2, &v);
    sum += m0(0);
    sum_sq += m0(0) * m0(0);
    near_sq += (m1(0) - m0(0)) * (m1(0) - m0(0));
    far_prod += m0(0) * m2(0);
  }
  const double sd = std::sqrt(sum_sq / draws);
  EXPECT_NEAR(sd, 30.0, 0.15 * 30.0);
  EXPECT_LT(std::abs(sum / draws), 4 * 30.0 / std::sqrt(draws));
  EXPECT_LT(std::sqrt(near_sq / draws), 0.15 * sd);
  EXPECT_LT(std::abs(far_prod / draws), 0.25 * sd * sd);
}

TEST(ExplorationTest, FeedbackTrialsAreRepeatablePerSeedAndDrawsDiffer) {
  ExperimentOptions white = Tiny();
  white.trials = 1;
  white.iterations = 1;
  ExperimentOptions feedback = white;
  ASSERT_TRUE(ApplyExplorationSpec("feedback", "1,4", &feedback).ok());
  auto a = RunTrial(white, 0), b = RunTrial(feedback, 0), c = RunTrial(feedback, 0);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok()) << a.status() << b.status() << c.status();
  // Another exploratory policy: another iteration-0 evaluation; repeatable per seed.
  EXPECT_NE(a->records[0].eval_mean_reward, b->records[0].eval_mean_reward);
  EXPECT_EQ(b->records[0].eval_mean_reward, c->records[0].eval_mean_reward);
  EXPECT_EQ(b->records[1].eval_mean_reward, c->records[1].eval_mean_reward);
  // Successive draws from one stream are different functions.
  auto env = MakeEnvironment("pendulum", {});
  ASSERT_TRUE(env.ok());
  Rng rng(11);
  auto p1 = DrawExploratoryPolicy(feedback, **env, rng);
  auto p2 = DrawExploratoryPolicy(feedback, **env, rng);
  ASSERT_TRUE(p1.ok() && p2.ok());
  EXPECT_NE((*p1)->MeanAction(Eigen::Vector2d(M_PI, 0.0))(0),
            (*p2)->MeanAction(Eigen::Vector2d(M_PI, 0.0))(0));
}

// With feedback exploration each initial roll-out draws its own random policy; the policy in
// force stays the one iteration 0 evaluated, so a run of no updates ends with it (before, with the
// last draw, which --plot_policy drew for --iterations=0).
TEST(ExplorationTest, TheFinalPolicyOfARunWithoutUpdatesIsTheOneEvaluated) {
  ExperimentOptions o = Tiny();
  o.trials = 1;
  o.iterations = 0;
  ASSERT_TRUE(ApplyExplorationSpec("feedback", "1,4", &o).ok());
  auto t = RunTrial(o, 0);
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->records.size(), 1u);
  auto env = MakeEnvironment("pendulum", {});
  ASSERT_TRUE(env.ok());
  absl::StatusOr<Evaluation> again = EvaluatePolicy(**env, *t->final_policy, o);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->mean_reward, t->records[0].eval_mean_reward);
}

TEST(ExplorationTest, HeldDrawsAreKeptForTheHoldAndClipped) {
  ExperimentOptions o = Defaults("pendulum", "down");
  ASSERT_TRUE(ApplyExplorationSpec("held", "", &o, 4).ok());
  ASSERT_TRUE(o.Validate().ok()) << o.Validate();
  EnvironmentOptions down;
  down.init = "down";
  auto env = MakeEnvironment("pendulum", down);
  ASSERT_TRUE(env.ok());
  Rng rng(3);
  auto p = DrawExploratoryPolicy(o, **env, rng);
  ASSERT_TRUE(p.ok()) << p.status();
  Rng rollout_rng(9);
  RolloutOptions ro;
  ro.max_steps = 400;
  // Roll-outs until one has at least 40 steps (gamma 0.98: most do).
  absl::StatusOr<Rollout> r;
  do {
    r = RunRollout(**env, **p, rollout_rng, ro);
    ASSERT_TRUE(r.ok()) << r.status();
  } while (r->steps() < 40);
  // The draws are piecewise constant in blocks of 4 (counted over the policy's calls, so
  // the block phase runs on across roll-outs): inside a block they are equal, and across at
  // least one of every block boundary they change; the applied action is the clipped draw.
  int changes = 0, same = 0;
  for (int t = 1; t < r->steps(); ++t) {
    if (r->raw_actions(t, 0) == r->raw_actions(t - 1, 0)) ++same;
    else ++changes;
    EXPECT_DOUBLE_EQ(r->actions(t, 0), std::clamp(r->raw_actions(t, 0), -30.0, 30.0));
    EXPECT_EQ(r->clipped[t] != 0, std::abs(r->raw_actions(t, 0)) > 30.0);
  }
  const int steps = r->steps();
  EXPECT_GE(changes, (steps - 1) / 4 - 1);
  EXPECT_LE(changes, (steps - 1) / 4 + 1);
  EXPECT_EQ(changes + same, steps - 1);

  // Across many blocks the held values are N(0, 30^2): mean 0, standard deviation 30
  // (within 4 standard errors, and 15 % for the spread).
  auto q = DrawExploratoryPolicy(o, **env, rng);
  ASSERT_TRUE(q.ok());
  double sum = 0, sum_sq = 0;
  const int blocks = 800;
  for (int b = 0; b < blocks; ++b) {
    Eigen::VectorXd first, m;
    double v = -1;
    (*q)->Evaluate(Eigen::Vector2d(M_PI, 0.0), &first, &v);
    EXPECT_EQ(v, 0.0);
    for (int k = 1; k < 4; ++k) {
      (*q)->Evaluate(Eigen::Vector2d(0.1 * k, 1.0), &m, &v);
      EXPECT_EQ(m(0), first(0));
    }
    sum += first(0);
    sum_sq += first(0) * first(0);
  }
  EXPECT_LT(std::abs(sum / blocks), 4 * 30.0 / std::sqrt(blocks));
  EXPECT_NEAR(std::sqrt(sum_sq / blocks), 30.0, 0.15 * 30.0);
}

// What held exploration is for (DefaultExplorationHold's measurement): from hanging, far more
// held roll-outs than white-noise ones of the same std come near upright.
TEST(ExplorationTest, HeldNoiseBringsMoreRolloutsFromHangingNearUpright) {
  EnvironmentOptions down;
  down.init = "down";
  auto env = MakeEnvironment("pendulum", down);
  ASSERT_TRUE(env.ok());
  auto share_near_upright = [&](const ExperimentOptions& o) {
    Rng rng(21), policy_rng(22);
    int near = 0;
    const int rollouts = 200;
    for (int i = 0; i < rollouts; ++i) {
      auto p = DrawExploratoryPolicy(o, **env, policy_rng);
      EXPECT_TRUE(p.ok());
      auto r = RunRollout(**env, **p, rng);
      EXPECT_TRUE(r.ok());
      double closest = 10.0;
      for (int t = 0; t <= r->steps(); ++t) {
        closest = std::min(closest, std::abs(WrapPendulumAngle(r->observations(t, 0))));
      }
      if (closest < 0.5) ++near;
    }
    return static_cast<double>(near) / rollouts;
  };
  ExperimentOptions white = Defaults("pendulum", "down");
  ASSERT_TRUE(ApplyExplorationSpec("white", "", &white).ok());
  ExperimentOptions held = white;
  ASSERT_TRUE(ApplyExplorationSpec("held", "", &held).ok());
  const double w = share_near_upright(white), h = share_near_upright(held);
  EXPECT_LT(w, 0.15);
  EXPECT_GT(h, 0.25);
  EXPECT_GT(h, 3.0 * w);
  // hold 1 is white noise drawn one step at a time: the white share, not the held one.
  ExperimentOptions held1 = white;
  ASSERT_TRUE(ApplyExplorationSpec("held", "", &held1, 1).ok());
  EXPECT_LT(share_near_upright(held1), 0.15);
}

TEST(ExplorationTest, HeldIsThePendulumsDefaultFromHangingOnly) {
  EXPECT_EQ(Defaults("pendulum", "down").exploration, "held");
  EXPECT_EQ(Defaults("pendulum", "uniform").exploration, "white");
  EXPECT_EQ(Defaults("pendulum").exploration, "white");
  for (const char* env : {"reaching", "puddle"}) {
    EXPECT_EQ(Defaults(env).exploration, "white") << env;
  }
  // An empty mode keeps the experiment's default, and a hold goes with it only when held.
  ExperimentOptions down = Defaults("pendulum", "down");
  ASSERT_TRUE(ApplyExplorationSpec("", "", &down, 4).ok());
  EXPECT_EQ(down.exploration, "held");
  EXPECT_EQ(down.exploration_hold, 4);
  ASSERT_TRUE(ApplyExplorationSpec("white", "", &down).ok());
  EXPECT_EQ(down.exploration, "white");
  EXPECT_EQ(down.exploration_hold, 0);
  ExperimentOptions uniform = Defaults("pendulum", "uniform");
  const absl::Status st = ApplyExplorationSpec("", "", &uniform, 4);
  EXPECT_THAT(std::string(st.message()),
              HasSubstr("--exploration_hold 4 needs --exploration=held"));
  EXPECT_EQ(uniform.exploration, "white");
}

// --eval_mean of the exploratory policy is its zero mean whether the draws are white or held
// (the held draws are noise, not the policy's mean); the stochastic evaluations differ.
TEST(ExplorationTest, TheMeanOfHeldExplorationIsTheWhitePolicysMean) {
  ExperimentOptions white = Tiny();
  white.trials = 1;
  white.iterations = 0;
  white.eval_mean_policy = true;
  ExperimentOptions held = white;
  ASSERT_TRUE(ApplyExplorationSpec("held", "", &held, 5).ok());
  auto a = RunTrial(white, 0), b = RunTrial(held, 0);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status() << b.status();
  EXPECT_EQ(a->records[0].mean_policy_eval_reward, b->records[0].mean_policy_eval_reward);
  EXPECT_NE(a->records[0].eval_mean_reward, b->records[0].eval_mean_reward);
}

TEST(ExplorationTest, BadSettingsAreRefusedNamingTheFlag) {
  ExperimentOptions o = Defaults("pendulum");
  absl::Status st = ApplyExplorationSpec("pink", "", &o);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--exploration 'pink' is not valid"));
  st = ApplyExplorationSpec("white", "1,4", &o);
  EXPECT_THAT(std::string(st.message()), HasSubstr("needs --exploration=feedback"));
  st = ApplyExplorationSpec("feedback", "1,-4", &o);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--exploration_bandwidth '1,-4'"));
  EXPECT_EQ(o.exploration, "white");  // unchanged by the refusals
  ASSERT_TRUE(ApplyExplorationSpec("feedback", "1,4,2", &o).ok());
  st = o.Validate();
  EXPECT_THAT(std::string(st.message()), HasSubstr("exploration_bandwidths: environment "
                                                   "'pendulum' has 2 state dims, got 3"));
  ExperimentOptions puddle = Defaults("puddle");
  puddle.exploration = "feedback";
  EXPECT_THAT(std::string(puddle.Validate().message()), HasSubstr("it has no default"));

  ExperimentOptions h = Defaults("pendulum");
  st = ApplyExplorationSpec("held", "", &h, -2);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("--exploration_hold must be >= 1"));
  st = ApplyExplorationSpec("white", "", &h, 3);
  EXPECT_THAT(std::string(st.message()),
              HasSubstr("--exploration_hold 3 needs --exploration=held"));
  st = ApplyExplorationSpec("held", "1,4", &h);
  EXPECT_THAT(std::string(st.message()), HasSubstr("needs --exploration=feedback"));
  EXPECT_EQ(h.exploration, "white");
  EXPECT_EQ(h.exploration_hold, 0);
  h.exploration_hold = 5;  // set directly, without the mode
  EXPECT_THAT(std::string(h.Validate().message()),
              HasSubstr("exploration_hold must be 0 (the default) or, with exploration 'held'"));
}

TEST(RunTrialTest, RejectsInvalidOptionsBeforeAnyWork) {
  ExperimentOptions o = Tiny();
  o.window_rollouts = 0;
  EXPECT_THAT(RunTrial(o, 0).status().message(), HasSubstr("window_rollouts"));
  EXPECT_THAT(RunTrial(Tiny(), -1).status().message(), HasSubstr("trial must be >= 0"));
}

// Every metric is averaged (the summary's bug: upright_fraction was left out of the sum).
TEST(MeanTaskMetricsTest, AveragesEveryMetricAndKeepsTheOnesThatDoNotApplyNaN) {
  TaskMetrics a, b;
  a.upright_fraction = 0.2;
  b.upright_fraction = 0.6;
  a.reached_fraction = 0.5;
  b.reached_fraction = 1.0;
  a.reaching_distance = 1.0;
  b.reaching_distance = 3.0;
  a.reaching_distance_per_rollout = 2.0;
  b.reaching_distance_per_rollout = 4.0;
  const TaskMetrics m = MeanTaskMetrics({a, b});
  EXPECT_DOUBLE_EQ(m.upright_fraction, 0.4);
  EXPECT_DOUBLE_EQ(m.reached_fraction, 0.75);
  EXPECT_DOUBLE_EQ(m.reaching_distance, 2.0);
  EXPECT_DOUBLE_EQ(m.reaching_distance_per_rollout, 3.0);
  EXPECT_TRUE(std::isnan(m.goal_fraction));
  EXPECT_TRUE(std::isnan(MeanTaskMetrics({}).upright_fraction));
}

TEST(FormatMetricsTest, NamesOnlyTheMetricsThatApply) {
  TaskMetrics m;
  EXPECT_EQ(FormatMetrics(m), "");
  m.goal_fraction = 0.87;
  EXPECT_EQ(FormatMetrics(m), "goal reached in 87% of evaluation roll-outs");
  m = TaskMetrics();
  m.reaching_distance = 0.0512;
  EXPECT_EQ(FormatMetrics(m), "end-effector distance to x_des (last half) 0.051");
  m.reaching_distance_per_rollout = 0.3;
  EXPECT_EQ(FormatMetrics(m),
            "end-effector distance to x_des (last half) 0.051 (per roll-out mean 0.300)");
}

}  // namespace
}  // namespace reps
