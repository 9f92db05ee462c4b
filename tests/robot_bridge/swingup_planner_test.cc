#include "robot_bridge/swingup_planner.h"

#include <algorithm>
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

// The slow reference for every replay below: one 50-step roll-out written out step by step in a
// fresh joint-observation environment from `start` under Rng(seed), controller(observation, t)
// giving each increment.
struct WrittenOut {
  double start_theta = 0.0;  // the observation after Reset
  int tail = 0;              // upright steps (|theta| < 0.3) among the last 10
  int64_t faults = 0;
  double fastest = 0.0;      // max |theta_dot|
  bool ends_upright() const { return tail == 10 && faults == 0; }
};

template <typename Controller>
WrittenOut RunWrittenOut(RobotEnvironmentOptions options, double start, uint64_t seed,
                         const Controller& controller) {
  options.observation = ObservationKind::kJoints;
  options.start_angles = {start};
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  WrittenOut out;
  if (!env.ok()) return out;
  Rng timing(seed);
  Eigen::VectorXd s = (*env)->Reset(timing);
  out.start_theta = s(0);
  for (int t = 0; t < 50; ++t) {
    Eigen::VectorXd u(1);
    u(0) = controller(s, t);
    s = (*env)->Step(u, timing).observation;
    out.fastest = std::max(out.fastest, std::abs(s(1)));
    if (t >= 40 && std::abs(s(0)) < 0.3) ++out.tail;
  }
  out.faults = (*env)->fault_count();
  return out;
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

  for (const double u : plan->increments) ASSERT_LE(std::abs(u), 1.0);
  const auto open_loop = [&](const Eigen::VectorXd&, int t) { return plan->increments[t]; };
  const WrittenOut replay = RunWrittenOut(o, start, 5, open_loop);
  EXPECT_NEAR(replay.start_theta, start, 1e-12);
  EXPECT_EQ(replay.tail, plan->upright_tail);
  EXPECT_EQ(replay.faults, 0);
  EXPECT_LT(replay.fastest, 4.2);
  EXPECT_EQ(plan->upright_draws, 1);

  // CountUprightReplays replays the same way: under the search's own timing the plan ends
  // upright, and the count over several timings is the number of those that do (each checked
  // by the step-by-step replay above, written out again for two other timings).
  absl::StatusOr<int> same = CountUprightReplays(o, start, plan->increments, {5}, {});
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_EQ(*same, 1);
  int expected = 1;
  for (const uint64_t seed : {11u, 12u}) {
    expected += RunWrittenOut(o, start, seed, open_loop).ends_upright();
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

// A feedback of the learner's form, run from three start angles under two frame timings, written
// out step by step (the slow reference), against CountUprightFeedback's count; and the increment
// against the feature formula written out.
TEST(SwingUpPlannerTest, FeedbackReplayCountsWhatAWrittenOutLoopCounts) {
  RobotEnvironmentOptions o = EnvelopeOptions();
  o.observation = ObservationKind::kJoints;
  o.start_angles = {-0.05, 0.05, -3.0};
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> probe = RobotEnvironment::Create(o);
  ASSERT_TRUE(probe.ok()) << probe.status();
  const std::vector<double> bandwidths = {0.5, 1.5, 1.0};
  FeedbackPlan plan;
  absl::StatusOr<FeatureMap> map = FeatureMap::Create({(*probe)->periodic(), bandwidths, 20, 3});
  ASSERT_TRUE(map.ok()) << map.status();
  plan.features = *map;
  plan.weights.resize(20);
  Rng draw(9);
  for (int l = 0; l < 20; ++l) plan.weights(l) = 0.3 * draw.Normal();

  // z_l(s) = sqrt(2/L) cos(sum_j omega_lj s~_j / b_source(j) + phase_l), u = clip(z^T w, +-1).
  const Eigen::Vector3d s(-2.0, 1.5, 0.4);
  Eigen::VectorXd t(plan.features.transformed_dim());
  plan.features.TransformInput(s.data(), t.data());
  double dot = 0.0;
  for (int l = 0; l < 20; ++l) {
    double arg = plan.features.phase()(l);
    for (int j = 0; j < t.size(); ++j) {
      arg += plan.features.omega()(l, j) * t(j) / bandwidths[plan.features.transformed_source()[j]];
    }
    dot += plan.weights(l) * plan.features.amplitude() * std::cos(arg);
  }
  EXPECT_NEAR(FeedbackIncrement(plan, s, 1.0), std::clamp(dot, -1.0, 1.0), 1e-12);
  EXPECT_NEAR(FeedbackIncrement(plan, s, 1e-3), std::clamp(dot, -1e-3, 1e-3), 1e-15);

  // Two feedbacks: these random weights, and zero weights (the torque stays where it starts,
  // which near upright the envelope turns into a hold).
  const Eigen::VectorXd random_weights = plan.weights;
  int upright_in_all = 0;
  for (const double scale : {1.0, 0.0}) {
    plan.weights = scale * random_weights;
    int expected = 0;
    const auto feedback = [&](const Eigen::VectorXd& obs, int) {
      return std::clamp(plan.features.Features(obs).dot(plan.weights), -1.0, 1.0);
    };
    for (const double start : o.start_angles) {
      for (const uint64_t seed : {1u, 2u}) {
        expected += RunWrittenOut(o, start, seed, feedback).ends_upright();
      }
    }
    absl::StatusOr<int> count = CountUprightFeedback(o, plan, {1, 2}, {});
    ASSERT_TRUE(count.ok()) << count.status();
    EXPECT_EQ(*count, expected) << "weights scaled by " << scale;
    upright_in_all += expected;
  }
  // Not a count of nothing: some of these roll-outs end upright, some do not (from -3.0).
  EXPECT_GT(upright_in_all, 0);
  EXPECT_LT(upright_in_all, 12);

  // The search's own count for its best weights is the replay's on the search's timings.
  FeedbackPlannerOptions fo;
  fo.iterations = 2;
  fo.population = 6;
  fo.elites = 2;
  fo.num_features = 20;
  fo.timing_draws = 2;
  RobotEnvironmentOptions near = o;
  near.start_angles = {0.05};
  absl::StatusOr<FeedbackPlan> found = PlanFeedbackSwingUp(near, 40, fo);
  ASSERT_TRUE(found.ok()) << found.status();
  EXPECT_EQ(found->rollouts, 2);
  absl::StatusOr<int> again = CountUprightFeedback(near, *found, {40, 41}, fo);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(found->upright, *again);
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
  FeedbackPlannerOptions fo;
  fo.bandwidths = {0.5, 1.5};
  EXPECT_THAT(PlanFeedbackSwingUp(EnvelopeOptions(), 1, fo).status().message(),
              HasSubstr("2 bandwidths"));
  fo = {};
  fo.num_features = 0;
  EXPECT_THAT(PlanFeedbackSwingUp(EnvelopeOptions(), 1, fo).status().message(),
              HasSubstr("num_features 0"));
  FeedbackPlan wrong;
  absl::StatusOr<FeatureMap> map =
      FeatureMap::Create({{false, false, false}, {1.0, 1.0, 1.0}, 4, 1});
  ASSERT_TRUE(map.ok());
  wrong.features = *map;
  wrong.weights = Eigen::VectorXd::Zero(3);
  EXPECT_THAT(CountUprightFeedback(EnvelopeOptions(), wrong, {1}, {}).status().message(),
              HasSubstr("3 weights for a map of 4 features"));
  // A start angle the environment refuses (inside the upper feedback region).
  EXPECT_FALSE(PlanSwingUp(EnvelopeOptions(), 1.0, 1, {}).ok());
}

}  // namespace
}  // namespace reps
