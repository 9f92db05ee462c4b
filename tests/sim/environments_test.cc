#include "sim/environments.h"

#include <cmath>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/reaching.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

TEST(EnvironmentsTest, MakesEachNamedEnvironmentWithItsLayout) {
  struct Expected {
    const char* name;
    int obs;
    int act;
    double gamma;
  };
  for (const Expected& e : {Expected{"pendulum", 2, 1, 0.98}, Expected{"reaching", 4, 2, 0.96},
                            Expected{"puddle", 400, 2, 0.96}}) {
    auto env = MakeEnvironment(e.name);
    ASSERT_TRUE(env.ok()) << env.status();
    EXPECT_EQ((*env)->name(), e.name);
    EXPECT_EQ((*env)->observation_dim(), e.obs);
    EXPECT_EQ((*env)->action_bounds().dim(), e.act);
    EXPECT_EQ((*env)->gamma(), e.gamma);
    EXPECT_EQ(static_cast<int>((*env)->periodic().size()), e.obs);
    EXPECT_EQ(static_cast<int>((*env)->bandwidth_groups().size()), e.obs);
    Rng rng(1);
    EXPECT_EQ((*env)->Reset(rng).size(), e.obs);
  }
  EXPECT_EQ(EnvironmentNames(), (std::vector<std::string>{"pendulum", "reaching", "puddle"}));
}

TEST(EnvironmentsTest, PendulumInitSelectsTheInitialStateDistribution) {
  EnvironmentOptions options;
  options.init = "down";
  auto down = MakeEnvironment("pendulum", options);
  ASSERT_TRUE(down.ok());
  Rng rng(2);
  EXPECT_EQ((*down)->Reset(rng)(0), M_PI);
  options.init = "uniform";
  auto uniform = MakeEnvironment("pendulum", options);
  ASSERT_TRUE(uniform.ok());
  EXPECT_NE((*uniform)->Reset(rng)(0), M_PI);
}

TEST(EnvironmentsTest, UnknownNameIsRejectedListingTheValidOnes) {
  auto env = MakeEnvironment("cartpole");
  EXPECT_EQ(env.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(env.status().message(), HasSubstr("'cartpole'"));
  EXPECT_THAT(env.status().message(), HasSubstr("pendulum, reaching, puddle"));
}

TEST(EnvironmentsTest, UnknownInitIsRejectedNamingTheValue) {
  EnvironmentOptions options;
  options.init = "sideways";
  auto pendulum = MakeEnvironment("pendulum", options);
  EXPECT_EQ(pendulum.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(pendulum.status().message(), HasSubstr("'sideways'"));
  EXPECT_THAT(pendulum.status().message(), HasSubstr("uniform, down"));
  options.init = "down";
  auto reaching = MakeEnvironment("reaching", options);
  EXPECT_THAT(reaching.status().message(), HasSubstr("'down'"));
  EXPECT_THAT(reaching.status().message(), HasSubstr("stretched"));
  options.init = "uniform";
  EXPECT_TRUE(MakeEnvironment("puddle", options).ok());
}

TEST(EnvironmentsTest, ReachingInitCanSetTheControlPeriod) {
  EnvironmentOptions options;
  options.init = "stretched:0.2";
  auto reaching = MakeEnvironment("reaching", options);
  ASSERT_TRUE(reaching.ok()) << reaching.status();
  const auto* task = dynamic_cast<const Reaching*>(reaching->get());
  ASSERT_NE(task, nullptr);
  EXPECT_DOUBLE_EQ(task->dt(), 0.2);
  // One step of full acceleration from rest moves each joint by a dt^2 / 2.
  Rng rng(1);
  (*reaching)->Reset(rng);
  const StepResult step = (*reaching)->Step(Eigen::Vector2d(50.0, 0.0), rng);
  EXPECT_NEAR(step.observation(0) - M_PI / 2, 50.0 * 0.2 * 0.2 / 2, 1e-12);
  EXPECT_NEAR(step.observation(2), 50.0 * 0.2, 1e-12);
  options.init = "stretched";
  EXPECT_DOUBLE_EQ(dynamic_cast<const Reaching*>(MakeEnvironment("reaching", options)->get())->dt(),
                   ReachingOptions().dt);
  options.init = "stretched:fast";
  EXPECT_THAT(MakeEnvironment("reaching", options).status().message(), HasSubstr("'fast'"));
  options.init = "stretched:-1";
  EXPECT_THAT(MakeEnvironment("reaching", options).status().message(), HasSubstr("dt"));
}

TEST(EnvironmentsTest, InvalidOptionsAreReportedByField) {
  EnvironmentOptions options;
  options.puddle.noise_std = -1.0;
  EXPECT_THAT(MakeEnvironment("puddle", options).status().message(), HasSubstr("noise_std"));
}

TEST(EnvironmentsTest, CloneIsAnIndependentCopy) {
  for (const std::string& name : EnvironmentNames()) {
    auto env = MakeEnvironment(name);
    ASSERT_TRUE(env.ok());
    Rng rng(3);
    (*env)->Reset(rng);
    std::unique_ptr<Environment> copy = (*env)->Clone();
    const Eigen::VectorXd before = copy->state();
    const Eigen::VectorXd action = (*env)->action_bounds().high;
    Rng r1(4), r2(4);
    const StepResult a = (*env)->Step(action, r1);
    EXPECT_EQ(copy->state(), before) << name;  // stepping the original leaves the copy alone
    const StepResult b = copy->Step(action, r2);
    EXPECT_EQ(a.observation, b.observation) << name;
    EXPECT_EQ(a.reward, b.reward) << name;
  }
}

// Reset makes a roll-out depend only on the Rng: after 30 steps of other actions, the same Rng
// state and actions give identical roll-outs in a used and a fresh environment. (The robot
// environment, registered by robot_bridge, has the same test there.)
TEST(EnvironmentsTest, ResetLeavesNothingOfThePreviousRollout) {
  for (const std::string& name : EnvironmentNames()) {
    auto used = MakeEnvironment(name);
    auto fresh = MakeEnvironment(name);
    ASSERT_TRUE(used.ok() && fresh.ok()) << name;
    const ActionBounds& bounds = (*used)->action_bounds();
    Rng warm(5);
    (*used)->Reset(warm);
    for (int t = 0; t < 30; ++t) (*used)->Step(t % 2 ? bounds.high : bounds.low, warm);
    Rng ra(9), rb(9);
    EXPECT_EQ((*used)->Reset(ra), (*fresh)->Reset(rb)) << name;
    for (int t = 0; t < 20; ++t) {
      const Eigen::VectorXd u = 0.5 * (bounds.low + bounds.high) +
                                0.5 * std::sin(0.7 * t) * (bounds.high - bounds.low);
      const StepResult a = (*used)->Step(u, ra), b = (*fresh)->Step(u, rb);
      ASSERT_EQ(a.observation, b.observation) << name << " step " << t;
      ASSERT_EQ(a.reward, b.reward) << name << " step " << t;
    }
  }
}

}  // namespace
}  // namespace reps
