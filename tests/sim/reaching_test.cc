#include "sim/reaching.h"

#include <cmath>
#include <vector>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

std::unique_ptr<Reaching> MakeReaching(ReachingOptions options = {}) {
  auto env = Reaching::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return *std::move(env);
}

TEST(ReachingTest, StartsStretchedOutWithTheEndEffectorAtZeroTwo) {
  auto env = MakeReaching();
  Rng rng(1);
  const Eigen::VectorXd s = env->Reset(rng);
  ASSERT_EQ(s.size(), 4);
  EXPECT_DOUBLE_EQ(s(0), M_PI / 2.0);
  EXPECT_DOUBLE_EQ(s(1), 0.0);
  EXPECT_DOUBLE_EQ(s(2), 0.0);
  EXPECT_DOUBLE_EQ(s(3), 0.0);
  const Eigen::Vector2d x = Reaching::EndEffector(s(0), s(1));
  EXPECT_NEAR(x(0), 0.0, 1e-15);
  EXPECT_NEAR(x(1), 2.0, 1e-15);
}

TEST(ReachingTest, ForwardKinematicsAtHandComputedAngles) {
  EXPECT_TRUE(Reaching::EndEffector(0.0, 0.0).isApprox(Eigen::Vector2d(2.0, 0.0)));
  // First link along +x, second bent up by 90 degrees: [1 + 0, 0 + 1].
  EXPECT_LT((Reaching::EndEffector(0.0, M_PI / 2) - Eigen::Vector2d(1.0, 1.0)).norm(), 1e-15);
  // First link along -x, second turned a further 90 degrees: [-1 + 0, 0 - 1].
  EXPECT_LT((Reaching::EndEffector(M_PI, M_PI / 2) - Eigen::Vector2d(-1.0, -1.0)).norm(), 1e-15);
  // Folded back completely: the end-effector is at the base.
  EXPECT_LT(Reaching::EndEffector(0.3, M_PI).norm(), 1e-15);
}

TEST(ReachingTest, RewardMatchesHandComputedValues) {
  // At the start x = [0, 2]: |x - [0.5, 0]|^2 = 0.25 + 4; |a|^2 = 100 + 400.
  EXPECT_NEAR(Reaching::Reward(Eigen::Vector2d(M_PI / 2, 0.0), Eigen::Vector2d(10.0, -20.0)),
              -0.05 - 4.25, 1e-12);
  // An exact reach of the target (x = [0.5, 0]: cos t2 = (0.25 - 2) / 2) costs only the action.
  const double t2 = std::acos(-0.875);
  const double t1 = -std::atan2(std::sin(t2), 1.0 + std::cos(t2)) + std::atan2(0.0, 0.5);
  ASSERT_LT((Reaching::EndEffector(t1, t2) - Reaching::Target()).norm(), 1e-12);
  EXPECT_NEAR(Reaching::Reward(Eigen::Vector2d(t1, t2), Eigen::Vector2d(50.0, 50.0)), -0.5, 1e-12);
}

TEST(ReachingTest, StepIntegratesTheHeldAccelerationExactly) {
  ReachingOptions options;
  options.dt = 0.05;
  auto env = MakeReaching(options);
  Rng rng(2);
  env->Reset(rng);
  const StepResult r1 = env->Step(Eigen::Vector2d(50.0, -50.0), rng);
  // theta += a dt^2 / 2 = 0.0625, theta' += a dt = 2.5.
  EXPECT_NEAR(r1.observation(0), M_PI / 2 + 0.0625, 1e-15);
  EXPECT_NEAR(r1.observation(1), -0.0625, 1e-15);
  EXPECT_NEAR(r1.observation(2), 2.5, 1e-15);
  EXPECT_NEAR(r1.observation(3), -2.5, 1e-15);
  EXPECT_NEAR(r1.reward,
              Reaching::Reward(Eigen::Vector2d(M_PI / 2, 0.0), Eigen::Vector2d(50.0, -50.0)),
              1e-15);
  const StepResult r2 = env->Step(Eigen::Vector2d(0.0, 0.0), rng);
  EXPECT_NEAR(r2.observation(0), M_PI / 2 + 0.0625 + 0.125, 1e-15);
  EXPECT_NEAR(r2.observation(2), 2.5, 1e-15);
}

TEST(ReachingTest, ClipsAccelerationsAtFifty) {
  auto a = MakeReaching();
  auto b = MakeReaching();
  Rng rng(3);
  a->Reset(rng);
  b->Reset(rng);
  const StepResult x = a->Step(Eigen::Vector2d(500.0, -80.0), rng);
  const StepResult y = b->Step(Eigen::Vector2d(50.0, -50.0), rng);
  EXPECT_EQ(x.observation, y.observation);
  EXPECT_EQ(x.reward, y.reward);
}

TEST(ReachingTest, IsDeterministicWhateverTheSeed) {
  auto a = MakeReaching();
  auto b = MakeReaching();
  Rng ra(4), rb(999);
  EXPECT_EQ(a->Reset(ra), b->Reset(rb));
  for (int t = 0; t < 30; ++t) {
    const Eigen::Vector2d act(20.0 * std::sin(0.3 * t), -35.0 * std::cos(0.2 * t));
    ASSERT_EQ(a->Step(act, ra).observation, b->Step(act, rb).observation);
  }
}

TEST(ReachingTest, AnglesStayWrappedIntoMinusPiToPi) {
  auto env = MakeReaching();
  Rng rng(5);
  env->Reset(rng);
  for (int t = 0; t < 100; ++t) {
    const Eigen::VectorXd s = env->Step(Eigen::Vector2d(50.0, -50.0), rng).observation;
    for (int d = 0; d < 2; ++d) {
      ASSERT_GE(s(d), -M_PI);
      ASSERT_LT(s(d), M_PI);
    }
  }
  EXPECT_NEAR(WrapAngle(3.0 * M_PI / 2), -M_PI / 2, 1e-15);
  EXPECT_DOUBLE_EQ(WrapAngle(M_PI), -M_PI);
}

TEST(ReachingTest, TheDefaultControlPeriodIsATenthOfASecond) {
  auto env = MakeReaching();
  Rng rng(6);
  env->Reset(rng);
  // theta' += a dt with a = 50: 5 rad/s after one 0.1 s step.
  EXPECT_NEAR(env->Step(Eigen::Vector2d(50.0, 0.0), rng).observation(2), 5.0, 1e-12);
  EXPECT_DOUBLE_EQ(env->dt(), 0.1);
}

TEST(ReachingTest, TargetAnglesPutTheEndEffectorOnTheTarget) {
  const auto solutions = Reaching::TargetAngles();
  EXPECT_GT(solutions[0](1), 0.0);
  EXPECT_LT(solutions[1](1), 0.0);
  for (const Eigen::Vector2d& q : solutions) {
    EXPECT_LT((Reaching::EndEffector(q(0), q(1)) - Reaching::Target()).norm(), 1e-12);
  }
}

// From the start the PD law drives the arm onto the target and holds it there, at rest
// (deterministic, so a long fixed roll-out must converge), and once unsaturated the dead-beat
// gains leave no error two steps later.
TEST(ReachingReferencePolicyTest, BringsTheArmToTheTargetAndHoldsIt) {
  for (double dt : {0.05, 0.1, 0.2}) {
    ReachingOptions options;
    options.dt = dt;
    auto env = MakeReaching(options);
    const ReachingReferencePolicy policy(dt);
    Rng rng(7);
    Eigen::VectorXd s = env->Reset(rng);
    double first_distance = 0.0;
    for (int t = 0; t < 200; ++t) {
      const Eigen::VectorXd a = policy.Sample(s, rng).action;
      ASSERT_LE(a.cwiseAbs().maxCoeff(), Reaching::kMaxAcceleration);
      s = env->Step(a, rng).observation;
      if (t == 0) first_distance = (Reaching::EndEffector(s(0), s(1)) - Reaching::Target()).norm();
    }
    EXPECT_LT(first_distance, std::sqrt(4.25)) << "dt " << dt;
    EXPECT_LT((Reaching::EndEffector(s(0), s(1)) - Reaching::Target()).norm(), 1e-6)
        << "dt " << dt;
    EXPECT_LT(s.tail<2>().norm(), 1e-6) << "dt " << dt;
  }
}

TEST(ReachingReferencePolicyTest, DeadBeatGainsRemoveASmallErrorInTwoSteps) {
  auto env = MakeReaching();  // dt 0.1
  const ReachingReferencePolicy policy(0.1);
  const Eigen::Vector2d q = Reaching::TargetAngles()[0];
  env->SetState(Eigen::Vector4d(q(0) + 0.05, q(1) - 0.1, 0.2, 0.0));
  Rng rng(8);
  Eigen::VectorXd s = env->state();
  for (int t = 0; t < 2; ++t) {
    const ActionSample a = policy.Sample(s, rng);
    ASSERT_FALSE(a.clipped);
    s = env->Step(a.action, rng).observation;
  }
  EXPECT_NEAR(s(0), q(0), 1e-12);
  EXPECT_NEAR(s(1), q(1), 1e-12);
  EXPECT_NEAR(s(2), 0.0, 1e-12);
  EXPECT_NEAR(s(3), 0.0, 1e-12);
}

TEST(ReachingReferencePolicyTest, FromTheTargetItAsksForNothing) {
  const ReachingReferencePolicy policy(0.1, /*stddev=*/3.0);
  for (const Eigen::Vector2d& q : Reaching::TargetAngles()) {
    Eigen::VectorXd mean;
    double variance = 0;
    policy.Evaluate(Eigen::Vector4d(q(0), q(1), 0.0, 0.0), &mean, &variance);
    EXPECT_LT(mean.norm(), 1e-9);
    EXPECT_DOUBLE_EQ(variance, 9.0);
  }
  // Away from it: pushes towards the nearer solution and against the velocity.
  Eigen::VectorXd mean;
  double variance = 0;
  const Eigen::Vector2d q = Reaching::TargetAngles()[0];
  policy.Evaluate(Eigen::Vector4d(q(0) - 0.1, q(1) + 0.2, 1.0, 0.0), &mean, &variance);
  EXPECT_NEAR(mean(0), 100.0 * 0.1 - 15.0 * 1.0, 1e-9);
  EXPECT_NEAR(mean(1), 100.0 * -0.2, 1e-9);
}

TEST(ReachingTest, LayoutHasPeriodicAnglesAndTwoActionDims) {
  auto env = MakeReaching();
  EXPECT_EQ(env->name(), "reaching");
  EXPECT_EQ(env->periodic(), (std::vector<bool>{true, true, false, false}));
  EXPECT_EQ(env->action_bounds().dim(), 2);
  EXPECT_EQ(env->action_bounds().high(1), 50.0);
  EXPECT_EQ(env->gamma(), 0.96);
  ReachingOptions bad;
  bad.dt = 0.0;
  EXPECT_THAT(Reaching::Create(bad).status().message(), ::testing::HasSubstr("dt"));
}

}  // namespace
}  // namespace reps
