#include "sim/rollout_loop.h"

#include <cmath>
#include <vector>

#include "client/runtime/gaussian_policy.h"
#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/pendulum.h"
#include "sim/puddle_world.h"
#include "tests/sim/test_policies.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_sim::ConstantPolicy;
using testing_sim::FunctionPolicy;

// Observation = [number of steps taken]; reward of step t = t + action; 1-D action in [-1, 1].
class CountingEnvironment : public Environment {
 public:
  CountingEnvironment(double gamma, Termination termination)
      : gamma_(gamma), termination_(termination) {}
  std::string name() const override { return "counting"; }
  int observation_dim() const override { return 1; }
  std::vector<bool> periodic() const override { return {false}; }
  ActionBounds action_bounds() const override {
    return {Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
  }
  double gamma() const override { return gamma_; }
  Termination termination() const override { return termination_; }
  Eigen::VectorXd Reset(Rng&) override {
    count_ = 0;
    return Eigen::VectorXd::Constant(1, 0.0);
  }
  StepResult Step(const Eigen::VectorXd& action, Rng&) override {
    StepResult r;
    r.reward = count_ + action(0);
    ++count_;
    r.observation = Eigen::VectorXd::Constant(1, count_);
    return r;
  }
  std::unique_ptr<Environment> Clone() const override {
    return std::make_unique<CountingEnvironment>(*this);
  }

 private:
  double gamma_;
  Termination termination_;
  int count_ = 0;
};

ActionBounds Unit() {
  return {Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
}

std::unique_ptr<Pendulum> MakePendulum() { return *Pendulum::Create({}); }

GaussianPolicy Exploratory(const Environment& env, double stddev) {
  auto p = GaussianPolicy::Exploratory(env.observation_dim(), env.action_bounds(), stddev);
  EXPECT_TRUE(p.ok()) << p.status();
  return *std::move(p);
}

TEST(RolloutLoopTest, RecordsInitialStateObservationsActionsAndRewards) {
  CountingEnvironment env(0.9, {Termination::Kind::kFixedLength, 5});
  const FunctionPolicy policy(
      1, Unit(), [](const Eigen::VectorXd& s) { return Eigen::VectorXd::Constant(1, 0.1 * s(0)); });
  Rng rng(1);
  auto r = RunRollout(env, policy, rng);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->steps(), 5);
  ASSERT_EQ(r->observations.rows(), 6);
  for (int t = 0; t <= 5; ++t) EXPECT_EQ(r->observations(t, 0), t);  // row 0: initial state
  for (int t = 0; t < 5; ++t) {
    EXPECT_DOUBLE_EQ(r->actions(t, 0), 0.1 * t);  // chosen in observation row t
    EXPECT_DOUBLE_EQ(r->rewards(t), t + 0.1 * t);
    EXPECT_EQ(r->clipped[t], 0);
  }
  EXPECT_TRUE(r->ended_by_reset);
  EXPECT_TRUE(r->Validate(1, 1).ok());
}

TEST(RolloutLoopTest, RecordsTheClippedActionAndFlagsTheClip) {
  auto env = MakePendulum();
  const GaussianPolicy policy = Exploratory(*env, 60.0);  // mostly beyond +-30
  Rng rng(2);
  auto rollouts = RunRollouts(*env, policy, rng, 20);
  ASSERT_TRUE(rollouts.ok()) << rollouts.status();
  int clipped = 0, total = 0;
  for (const Rollout& r : *rollouts) {
    ASSERT_EQ(r.clipped.size(), static_cast<size_t>(r.steps()));
    ASSERT_EQ(r.raw_actions.rows(), r.steps());
    ASSERT_EQ(r.raw_actions.cols(), 1);
    for (int t = 0; t < r.steps(); ++t) {
      const double a = r.actions(t, 0);
      ASSERT_LE(std::abs(a), 30.0);
      EXPECT_EQ(r.clipped[t] == 1, std::abs(a) == 30.0) << a;
      // The Gaussian draw behind it: the applied action is the draw clipped.
      EXPECT_EQ(a, std::clamp(r.raw_actions(t, 0), -30.0, 30.0));
      EXPECT_EQ(r.clipped[t] == 1, std::abs(r.raw_actions(t, 0)) > 30.0);
      clipped += r.clipped[t];
      ++total;
    }
  }
  // P(|N(0, 60^2)| > 30) = 0.617.
  EXPECT_NEAR(clipped / static_cast<double>(total), 0.617, 0.05);
}

// Roll-out lengths are geometric with p = 1 - gamma: mean 1/p, standard deviation
// sqrt(1 - p)/p. With n roll-outs the mean is within 4 standard errors with probability
// 0.99994; the seeds are fixed, so the test is deterministic.
TEST(RolloutLoopTest, MeanRolloutLengthIsOneOverOneMinusGamma) {
  for (double gamma : {0.98, 0.96}) {
    CountingEnvironment env(gamma, {});
    const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.0);
    Rng rng(3);
    const int n = 4000;
    double sum = 0.0;
    int ones = 0;
    for (int i = 0; i < n; ++i) {
      auto r = RunRollout(env, policy, rng);
      ASSERT_TRUE(r.ok());
      ASSERT_TRUE(r->ended_by_reset);
      sum += r->steps();
      ones += r->steps() == 1;
    }
    const double p = 1.0 - gamma;
    const double se = std::sqrt(1.0 - p) / p / std::sqrt(static_cast<double>(n));
    EXPECT_NEAR(sum / n, 1.0 / p, 4.0 * se) << "gamma " << gamma;
    // And the shape: P(T = 1) = p.
    EXPECT_NEAR(ones / static_cast<double>(n), p, 4.0 * std::sqrt(p * (1 - p) / n));
  }
}

// ExpectedRolloutSteps and RolloutStepsStddev against the loop: the mean and sd of capped
// roll-outs' lengths (gamma 0.9, cap 15, so the cap binds in about a fifth of them), and the
// plain sums of P(T >= k) = gamma^(k-1) and of (2k - 1) gamma^(k-1) = E[T^2].
TEST(RolloutLoopTest, ExpectedRolloutStepsIsTheCappedLoopsMean) {
  const double gamma = 0.9;
  const int cap = 15;
  double reference = 0.0;
  for (int k = 1; k <= cap; ++k) reference += std::pow(gamma, k - 1);
  EXPECT_NEAR(ExpectedRolloutSteps(gamma, cap), reference, 1e-12);
  CountingEnvironment env(gamma, {});
  const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.0);
  Rng rng(6);
  RolloutOptions options;
  options.max_steps = cap;
  const int n = 4000;
  double sum = 0.0, sum2 = 0.0;
  for (int i = 0; i < n; ++i) {
    auto r = RunRollout(env, policy, rng, options);
    ASSERT_TRUE(r.ok());
    sum += r->steps();
    sum2 += static_cast<double>(r->steps()) * r->steps();
  }
  const double mean = sum / n;
  const double sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, ExpectedRolloutSteps(gamma, cap), 4.0 * sd / std::sqrt(n));
  EXPECT_NEAR(sd, RolloutStepsStddev(gamma, cap), 0.1 * sd);  // about 4 s.e. of an sd
  double second = 0.0;
  for (int k = 1; k <= cap; ++k) second += (2.0 * k - 1.0) * std::pow(gamma, k - 1);
  EXPECT_NEAR(RolloutStepsStddev(gamma, cap), std::sqrt(second - reference * reference), 1e-9);
  EXPECT_NEAR(RolloutStepsStddev(0.98, 0), std::sqrt(0.98) / 0.02, 1e-9);  // no cap
  EXPECT_NEAR(RolloutStepsStddev(0.98, 100000), std::sqrt(0.98) / 0.02, 1e-6);
  EXPECT_EQ(RolloutStepsStddev(1.0, 50), 0.0);
  EXPECT_NEAR(ExpectedRolloutSteps(0.98, 0), 50.0, 1e-9);        // no cap: 1 / (1 - gamma)
  EXPECT_NEAR(ExpectedRolloutSteps(0.98, 100000), 50.0, 1e-9);
  EXPECT_EQ(ExpectedRolloutSteps(1.0, 50), 50.0);                // no resets: the cap
}

TEST(RolloutLoopTest, ExpectedWindowSizeScalesTheRolloutsMomentsByTheWindow) {
  const WindowSize random = ExpectedWindowSize(30, 0.98, 2000, 0);
  EXPECT_EQ(random.steps, ExpectedRolloutSteps(0.98, 2000));
  EXPECT_EQ(random.steps_sd, RolloutStepsStddev(0.98, 2000));
  EXPECT_NEAR(random.mean, 30 * random.steps, 1e-9);
  EXPECT_NEAR(random.sd, std::sqrt(30.0) * random.steps_sd, 1e-9);
  EXPECT_NEAR(random.MeanPlus3Sd(), random.mean + 3 * random.sd, 1e-9);
  const WindowSize fixed = ExpectedWindowSize(30, 0.98, 2000, 50);  // gamma plays no part
  EXPECT_EQ(fixed.steps, 50.0);
  EXPECT_EQ(fixed.sd, 0.0);
  EXPECT_EQ(fixed.MeanPlus3Sd(), 1500.0);
  EXPECT_EQ(ExpectedWindowSize(30, 0.98, 40, 50).steps, 40.0);  // cut at max_steps
}

TEST(RolloutLoopTest, PendulumRolloutsAverageFiftySteps) {
  auto env = MakePendulum();
  const GaussianPolicy policy = Exploratory(*env, 10.0);
  Rng rng(4);
  const int n = 1000;
  auto rollouts = RunRollouts(*env, policy, rng, n);
  ASSERT_TRUE(rollouts.ok());
  const double se = std::sqrt(0.98) / 0.02 / std::sqrt(static_cast<double>(n));
  EXPECT_NEAR(CountTransitions(*rollouts) / static_cast<double>(n), 50.0, 4.0 * se);
}

TEST(RolloutLoopTest, MaxStepsCutsTheRolloutWithoutAReset) {
  CountingEnvironment env(0.999999, {});
  const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.5);
  Rng rng(5);
  RolloutOptions options;
  options.max_steps = 37;
  auto r = RunRollout(env, policy, rng, options);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->steps(), 37);
  EXPECT_EQ(r->observations.rows(), 38);
  EXPECT_FALSE(r->ended_by_reset);
  EXPECT_TRUE(r->Validate(1, 1, 37).ok());
}

TEST(RolloutLoopTest, FixedLengthEndsByResetEvenWhenItEqualsTheCap) {
  CountingEnvironment env(0.5, {Termination::Kind::kFixedLength, 50});
  const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.0);
  Rng rng(6);
  RolloutOptions options;
  options.max_steps = 50;
  for (int i = 0; i < 3; ++i) {
    auto r = RunRollout(env, policy, rng, options);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->steps(), 50);  // gamma = 0.5 is ignored for a fixed length
    EXPECT_TRUE(r->ended_by_reset);
  }
}

// The experiment's resets override the environment's: its gamma (here 0.5 on an environment of
// 0.98: mean length 2) or its fixed steps (exactly 7); the same gamma as the environment's draws
// the same roll-outs, bit for bit (before, workers used the environment's constants only).
TEST(RolloutLoopTest, TheExperimentsGammaOrFixedStepsOverrideTheEnvironments) {
  CountingEnvironment env(0.98, {});
  const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.0);
  RolloutOptions half;
  half.gamma = 0.5;
  Rng rng(8);
  const int n = 4000;
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    auto r = RunRollout(env, policy, rng, half);
    ASSERT_TRUE(r.ok());
    ASSERT_TRUE(r->ended_by_reset);
    sum += r->steps();
  }
  const double se = std::sqrt(0.5) / 0.5 / std::sqrt(static_cast<double>(n));
  EXPECT_NEAR(sum / n, 2.0, 4.0 * se);
  RolloutOptions fixed;
  fixed.fixed_steps = 7;
  for (int i = 0; i < 3; ++i) {
    auto r = RunRollout(env, policy, rng, fixed);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->steps(), 7);
    EXPECT_TRUE(r->ended_by_reset);
  }
  RolloutOptions same;
  same.gamma = 0.98;
  Rng a(9), b(9);
  for (int i = 0; i < 20; ++i) {
    auto x = RunRollout(env, policy, a), y = RunRollout(env, policy, b, same);
    ASSERT_TRUE(x.ok() && y.ok());
    EXPECT_EQ(x->steps(), y->steps()) << i;
  }
  RolloutOptions bad;
  bad.gamma = 1.0;
  EXPECT_THAT(std::string(bad.Validate().message()), HasSubstr("rollout gamma must be in [0, 1)"));
}

TEST(RolloutLoopTest, StepHookSeesEveryStepAndCanStopTheRollout) {
  CountingEnvironment env(0.5, {Termination::Kind::kFixedLength, 10});
  const FunctionPolicy policy = ConstantPolicy(1, Unit(), 0.25);
  Rng rng(7);
  std::vector<int> seen;
  RolloutOptions options;
  options.on_step = [&seen](const StepInfo& info) {
    seen.push_back(info.step);
    EXPECT_EQ((*info.observation)(0), info.step);
    EXPECT_EQ(info.sample->action(0), 0.25);
    EXPECT_EQ(info.result->reward, info.step + 0.25);
    return true;
  };
  auto full = RunRollout(env, policy, rng, options);
  ASSERT_TRUE(full.ok());
  EXPECT_EQ(seen, (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));

  options.on_step = [](const StepInfo& info) { return info.step < 3; };
  auto cut = RunRollout(env, policy, rng, options);
  ASSERT_TRUE(cut.ok());
  EXPECT_EQ(cut->steps(), 4);
  EXPECT_FALSE(cut->ended_by_reset);

  // Stopping at the step that ends the roll-out anyway leaves it complete.
  options.on_step = [](const StepInfo& info) { return info.step < 9; };
  auto last = RunRollout(env, policy, rng, options);
  ASSERT_TRUE(last.ok());
  EXPECT_EQ(last->steps(), 10);
  EXPECT_TRUE(last->ended_by_reset);
}

TEST(RolloutLoopTest, SameSeedGivesBitIdenticalRollouts) {
  auto env = MakePendulum();
  const GaussianPolicy policy = Exploratory(*env, 10.0);
  Rng a(8), b(8), c(9);
  auto ra = RunRollouts(*env, policy, a, 5);
  auto rb = RunRollouts(*env, policy, b, 5);
  auto rc = RunRollouts(*env, policy, c, 5);
  ASSERT_TRUE(ra.ok() && rb.ok() && rc.ok());
  bool any_difference = false;
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ((*ra)[i].observations, (*rb)[i].observations);
    EXPECT_EQ((*ra)[i].actions, (*rb)[i].actions);
    EXPECT_EQ((*ra)[i].rewards, (*rb)[i].rewards);
    EXPECT_EQ((*ra)[i].clipped, (*rb)[i].clipped);
    any_difference = any_difference || (*ra)[i].rewards.size() != (*rc)[i].rewards.size() ||
                     (*ra)[i].rewards != (*rc)[i].rewards;
  }
  EXPECT_TRUE(any_difference);
  // Consecutive roll-outs from one generator differ from each other.
  EXPECT_NE((*ra)[0].observations.row(0), (*ra)[1].observations.row(0));
}

// Common random numbers: with the same seed, two different policies see the same initial
// states and the same roll-out lengths (only the chosen actions differ).
TEST(RolloutLoopTest, SameSeedGivesEveryPolicyTheSameStartsAndLengths) {
  auto env = MakePendulum();
  const GaussianPolicy noisy = Exploratory(*env, 25.0);
  const FunctionPolicy damping(2, env->action_bounds(), [](const Eigen::VectorXd& s) {
    return Eigen::VectorXd::Constant(1, -3.0 * s(1));
  });
  Rng a(10), b(10);
  auto ra = RunRollouts(*env, noisy, a, 10);
  auto rb = RunRollouts(*env, damping, b, 10);
  ASSERT_TRUE(ra.ok() && rb.ok());
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ((*ra)[i].steps(), (*rb)[i].steps());
    EXPECT_EQ((*ra)[i].observations.row(0), (*rb)[i].observations.row(0));
  }
}

TEST(RolloutLoopTest, TraceRecordsTheTrueStateBehindEachObservation) {
  auto world = *PuddleWorld::Create({});
  const FunctionPolicy policy = ConstantPolicy(400, world->action_bounds(), 1.0);
  Rng rng(11);
  RolloutTrace trace;
  auto r = RunRollout(*world, policy, rng, {}, &trace);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(trace.states.rows(), r->steps() + 1);
  ASSERT_EQ(trace.states.cols(), 2);
  for (int t = 0; t <= r->steps(); ++t) {
    const Eigen::VectorXd image = world->Render(trace.states.row(t).transpose());
    ASSERT_EQ(Eigen::VectorXd(r->observations.row(t).transpose()), image) << t;
  }
  for (int t = 0; t < r->steps(); ++t) {
    EXPECT_DOUBLE_EQ(r->rewards(t), PuddleWorld::Reward(trace.states.row(t).transpose()));
  }
}

TEST(RolloutLoopTest, RejectsPoliciesThatDoNotFitTheEnvironment) {
  auto env = MakePendulum();
  Rng rng(12);
  const FunctionPolicy wrong_state = ConstantPolicy(3, env->action_bounds(), 0.0);
  EXPECT_THAT(RunRollout(*env, wrong_state, rng).status().message(), HasSubstr("state_dim"));
  const ActionBounds two{Eigen::VectorXd::Constant(2, -1.0), Eigen::VectorXd::Constant(2, 1.0)};
  const FunctionPolicy wrong_action = ConstantPolicy(2, two, 0.0);
  EXPECT_THAT(RunRollout(*env, wrong_action, rng).status().message(), HasSubstr("action_dim"));
  const ActionBounds wide{Eigen::VectorXd::Constant(1, -50.0), Eigen::VectorXd::Constant(1, 50.0)};
  const FunctionPolicy too_wide = ConstantPolicy(2, wide, 0.0);
  EXPECT_THAT(RunRollout(*env, too_wide, rng).status().message(), HasSubstr("bounds[0]"));
  const FunctionPolicy fine = ConstantPolicy(2, env->action_bounds(), 0.0);
  RolloutOptions options;
  options.max_steps = 0;
  EXPECT_THAT(RunRollout(*env, fine, rng, options).status().message(), HasSubstr("max_steps"));
  CountingEnvironment never_resets(1.0, {});
  const FunctionPolicy unit = ConstantPolicy(1, Unit(), 0.0);
  EXPECT_THAT(RunRollout(never_resets, unit, rng).status().message(), HasSubstr("gamma"));
  EXPECT_THAT(RunRollouts(*env, fine, rng, -1).status().message(), HasSubstr("count"));
}

TEST(RolloutLoopTest, MeanRewardPerStepPoolsAllSteps) {
  Rollout a, b;
  a.rewards = Eigen::Vector3d(1.0, 2.0, 3.0);
  b.rewards = Eigen::VectorXd::Constant(1, 10.0);
  auto mean = MeanRewardPerStep({a, b});
  ASSERT_TRUE(mean.ok());
  EXPECT_DOUBLE_EQ(*mean, 16.0 / 4.0);  // not the mean of the per-roll-out means (6)
  EXPECT_THAT(MeanRewardPerStep({}).status().message(), HasSubstr("at least one step"));
}

}  // namespace
}  // namespace reps
