// The one short learning test of issue 3: a few NP-REPS iterations on the pendulum must clearly
// improve on the exploratory policy. Fixed seeds; no timing assertions. Long runs are in
// deploy/run-experiments.sh, not here.
#include <cstdio>
#include <vector>

#include "gtest/gtest.h"
#include "sim/experiment.h"

namespace reps {
namespace {

TEST(ExperimentLearningTest, PendulumImprovesClearlyOnTheExploratoryPolicyInFiveIterations) {
  absl::StatusOr<ExperimentOptions> o = DefaultExperimentOptions("pendulum", "uniform");
  ASSERT_TRUE(o.ok());
  o->trials = 1;
  o->iterations = 5;
  o->seed = 7;
  o->learner.num_features_value = o->learner.num_features_embedding =
      o->learner.num_features_policy = 200;
  absl::StatusOr<TrialResult> trial = RunTrial(*o, 0, [&](const IterationRecord& r) {
    std::printf("%s\n", FormatProgress(r, o->iterations).c_str());
  });
  ASSERT_TRUE(trial.ok()) << trial.status();
  ASSERT_EQ(trial->records.size(), 6u);
  const double initial = trial->records.front().eval_mean_reward;
  const double final_reward = trial->records.back().eval_mean_reward;
  // Scale (issue 3, uniform starts): random torque about -89, optimum -12.6. "Clearly" here
  // means at least a fifth of that gap, 15 reward units per step, after five updates.
  EXPECT_GT(final_reward, initial + 15.0)
      << "exploratory policy " << initial << ", after 5 updates " << final_reward;
}

}  // namespace
}  // namespace reps
