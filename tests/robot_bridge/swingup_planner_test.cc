#include "robot_bridge/swingup_planner.h"

#include <cmath>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "robot_bridge/safety_feedback.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

RobotEnvironmentOptions EnvelopeOptions() {
  RobotEnvironmentOptions o;
  absl::StatusOr<SafetyFeedbackOptions> f = FeedbackPreset("sim-envelope");
  EXPECT_TRUE(f.ok()) << f.status();
  o.feedback = *f;
  return o;
}

// The sim-envelope preset leaves room for the task: from the first learning start angle a
// fault-free 50-step plan exists that ends within 0.3 rad of upright for its last 10 steps. The
// plan is replayed step by step through a fresh environment (the slow reference) and must do
// what the planner reported.
TEST(SwingUpPlannerTest, UnderTheEnvelopeAFaultFreeSwingUpAndHoldExists) {
  const RobotEnvironmentOptions o = EnvelopeOptions();
  const double start = o.start_angles.front();
  absl::StatusOr<SwingUpPlan> plan = PlanSwingUp(o, start, /*timing_seed=*/5, {});
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->increments.size(), 50u);
  EXPECT_TRUE(plan->ends_upright(10)) << "tail " << plan->upright_tail << " faulted "
                                      << plan->faulted << " closest " << plan->closest;

  RobotEnvironmentOptions replay_options = o;
  replay_options.observation = ObservationKind::kJoints;
  replay_options.start_angles = {start};
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env =
      RobotEnvironment::Create(replay_options);
  ASSERT_TRUE(env.ok());
  Rng rng(5);
  Eigen::VectorXd s = (*env)->Reset(rng);
  EXPECT_NEAR(s(0), start, 1e-12);
  int tail = 0;
  double fastest = 0.0;
  for (int t = 0; t < 50; ++t) {
    ASSERT_LE(std::abs(plan->increments[t]), 1.0);
    Eigen::VectorXd u(1);
    u(0) = plan->increments[t];
    s = (*env)->Step(u, rng).observation;
    fastest = std::max(fastest, std::abs(s(1)));
    if (t >= 40 && std::abs(s(0)) < 0.3) ++tail;
  }
  EXPECT_EQ(tail, plan->upright_tail);
  EXPECT_EQ((*env)->fault_count(), 0);
  EXPECT_LT(fastest, 4.2);
  EXPECT_EQ(plan->upright_draws, 1);

  // CountUprightReplays replays the same way: under the search's own timing the plan ends
  // upright, and the count over several timings is the number of those that do (each checked
  // by the step-by-step replay above, written out again for two other timings).
  absl::StatusOr<int> same = CountUprightReplays(o, start, plan->increments, {5}, {});
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_EQ(*same, 1);
  int expected = 1;
  for (const uint64_t seed : {11u, 12u}) {
    absl::StatusOr<std::unique_ptr<RobotEnvironment>> fresh =
        RobotEnvironment::Create(replay_options);
    ASSERT_TRUE(fresh.ok());
    Rng timing(seed);
    (*fresh)->Reset(timing);
    int upright_tail = 0;
    for (int t = 0; t < 50; ++t) {
      Eigen::VectorXd u(1);
      u(0) = plan->increments[t];
      const double theta = (*fresh)->Step(u, timing).observation(0);
      if (t >= 40 && std::abs(theta) < 0.3) ++upright_tail;
    }
    expected += upright_tail == 10 && (*fresh)->fault_count() == 0;
  }
  absl::StatusOr<int> three = CountUprightReplays(o, start, plan->increments, {5, 11, 12}, {});
  ASSERT_TRUE(three.ok()) << three.status();
  EXPECT_EQ(*three, expected);
}

// Scored on several frame timings, the objective is their mean: a plan found that way ends
// upright in as many of those timings as CountUprightReplays counts for them.
TEST(SwingUpPlannerTest, SeveralTimingDrawsScoreThePlanOnEach) {
  const RobotEnvironmentOptions o = EnvelopeOptions();
  const double start = o.start_angles.front();
  SwingUpPlannerOptions p;
  p.iterations = 3;
  p.population = 20;
  p.elites = 4;
  p.timing_draws = 3;
  absl::StatusOr<SwingUpPlan> plan = PlanSwingUp(o, start, 5, p);
  ASSERT_TRUE(plan.ok()) << plan.status();
  absl::StatusOr<int> count = CountUprightReplays(o, start, plan->increments, {5, 6, 7}, p);
  ASSERT_TRUE(count.ok()) << count.status();
  EXPECT_EQ(plan->upright_draws, *count);
  EXPECT_GE(plan->upright_draws, 0);
  EXPECT_LE(plan->upright_draws, 3);
}

TEST(SwingUpPlannerTest, RejectsBadOptionsNamingThem) {
  SwingUpPlannerOptions p;
  p.elites = 0;
  EXPECT_THAT(PlanSwingUp(EnvelopeOptions(), -3.0, 1, p).status().message(),
              HasSubstr("elites 0"));
  p = {};
  p.last_steps = 51;
  EXPECT_THAT(PlanSwingUp(EnvelopeOptions(), -3.0, 1, p).status().message(),
              HasSubstr("last_steps 51"));
  p = {};
  p.timing_draws = 0;
  EXPECT_THAT(PlanSwingUp(EnvelopeOptions(), -3.0, 1, p).status().message(),
              HasSubstr("timing_draws 0"));
  EXPECT_THAT(CountUprightReplays(EnvelopeOptions(), -3.0, {0.0, 0.0}, {1}, {}).status().message(),
              HasSubstr("increments has 2 steps"));
  // A start angle the environment refuses (inside the upper feedback region).
  EXPECT_FALSE(PlanSwingUp(EnvelopeOptions(), 1.0, 1, {}).ok());
}

}  // namespace
}  // namespace reps
