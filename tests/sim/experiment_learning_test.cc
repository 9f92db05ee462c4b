// The short learning tests of issue 3: a few NP-REPS iterations on the pendulum and on the
// image puddle world must clearly improve on the exploratory policy. Fixed seeds; no timing
// assertions. Long runs are in deploy/run-experiments.sh, not here.
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "sim/experiment.h"

namespace reps {
namespace {

// Trial 0 of `env`'s default protocol with `seed`, `iterations` updates (default 5), L
// features for every kernel (0: the default), its progress lines printed.
absl::StatusOr<TrialResult> FiveUpdates(const std::string& env, const std::string& init,
                                        uint64_t seed, int features, int iterations = 5) {
  absl::StatusOr<ExperimentOptions> o = DefaultExperimentOptions(env, init);
  if (!o.ok()) return o.status();
  o->trials = 1;
  o->iterations = iterations;
  o->seed = seed;
  if (features > 0) {
    o->learner.num_features_value = o->learner.num_features_embedding =
        o->learner.num_features_policy = features;
  }
  return RunTrial(*o, 0, [&](const IterationRecord& r) {
    std::printf("%s\n", FormatProgress(r, o->iterations).c_str());
  });
}

TEST(ExperimentLearningTest, PendulumImprovesClearlyOnTheExploratoryPolicyInFiveIterations) {
  absl::StatusOr<TrialResult> trial = FiveUpdates("pendulum", "uniform", 7, 200);
  ASSERT_TRUE(trial.ok()) << trial.status();
  ASSERT_EQ(trial->records.size(), 6u);
  const double initial = trial->records.front().eval_mean_reward;
  const double final_reward = trial->records.back().eval_mean_reward;
  // Scale (issue 3, uniform starts): random torque about -89, optimum -12.6. "Clearly" here
  // means at least a fifth of that gap, 15 reward units per step, after five updates.
  EXPECT_GT(final_reward, initial + 15.0)
      << "exploratory policy " << initial << ", after 5 updates " << final_reward;
}

// From hanging (the default held exploration), ten updates get past the lean: holding the
// pendulum as far from hanging as the torque allows earns -62.6 per step (README), a swing-up
// more. Seed 7 as above; with --exploration=white the same trial ends at -62.0, the lean.
TEST(ExperimentLearningTest, PendulumFromHangingGetsPastTheLeanInTenIterations) {
  absl::StatusOr<TrialResult> trial = FiveUpdates("pendulum", "down", 7, 200, 10);
  ASSERT_TRUE(trial.ok()) << trial.status();
  ASSERT_EQ(trial->records.size(), 11u);
  const double final_reward = trial->records.back().eval_mean_reward;
  EXPECT_GT(final_reward, -50.0) << "after 10 updates from hanging: " << final_reward;
}

TEST(ExperimentLearningTest, PuddleWorldFromImagesFindsTheGoalInFiveIterations) {
  // From 400-pixel images, the protocol's settings and its first trial (seed 1, as
  // deploy/run-experiments.sh). The random exploratory policy reaches the goal in a few per
  // cent of the evaluation roll-outs; "clearly" here: at least a fifth of them and three times
  // the exploratory share after five updates. Not every trial gets there: with seed 7 (the
  // pendulum test's) the first windows hold almost no goal transitions, the reward is -10 on
  // three quarters of them, the dual's greedy weights stay within the KL bound and eta sits
  // at its floor, so nothing but the puddles is learned in five updates (about 1 trial in 10
  // of the 10-trial runs does that; README, puddle world).
  absl::StatusOr<TrialResult> trial = FiveUpdates("puddle", "", 1, 0);
  ASSERT_TRUE(trial.ok()) << trial.status();
  ASSERT_EQ(trial->records.size(), 6u);
  const double initial = trial->records.front().metrics.goal_fraction;
  const double final_share = trial->records.back().metrics.goal_fraction;
  EXPECT_GE(final_share, 0.2) << "exploratory " << initial << ", after 5 updates " << final_share;
  EXPECT_GE(final_share, 3.0 * initial)
      << "exploratory " << initial << ", after 5 updates " << final_share;
  EXPECT_GT(trial->records.back().eval_mean_reward, trial->records.front().eval_mean_reward);
}

}  // namespace
}  // namespace reps
