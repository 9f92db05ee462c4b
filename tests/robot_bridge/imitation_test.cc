// robot_bridge/imitation.h: the privileged teacher acts on the true state, every label is the
// teacher's increment at the state its step was taken in, and the learner's policy fitted to a
// smooth teacher on the robot's joints reproduces it on states it was not fitted on.
#include "robot_bridge/imitation.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "client/runtime/gaussian_policy.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "robot_bridge/robot_environment.h"
#include "robot_bridge/safety_feedback.h"
#include "sim/experiment.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

// x' = x + a on a line, 6 steps per roll-out. The observation is blind (always 0); the true
// state is [x, 2x, -x] (three entries, as the robot's joint state), or none with no_state.
class BlindLine : public Environment {
 public:
  explicit BlindLine(bool no_state = false, int action_dims = 1)
      : no_state_(no_state), action_dims_(action_dims) {}
  std::string name() const override { return "blind-line"; }
  int observation_dim() const override { return 1; }
  std::vector<bool> periodic() const override { return {false}; }
  ActionBounds action_bounds() const override {
    return {Eigen::VectorXd::Constant(action_dims_, -1.0),
            Eigen::VectorXd::Constant(action_dims_, 1.0)};
  }
  double gamma() const override { return 0.9; }
  Termination termination() const override {
    return {Termination::Kind::kFixedLength, 6};
  }
  Eigen::VectorXd Reset(Rng& rng) override {
    x_ = rng.Uniform(-2.0, 2.0);
    return Eigen::VectorXd::Zero(1);
  }
  StepResult Step(const Eigen::VectorXd& action, Rng& /*rng*/) override {
    x_ += action(0);
    return {Eigen::VectorXd::Zero(1), -x_ * x_};
  }
  Eigen::VectorXd state() const override {
    if (no_state_) return Eigen::VectorXd();
    return Eigen::Vector3d(x_, 2 * x_, -x_);
  }
  std::unique_ptr<Environment> Clone() const override {
    return std::make_unique<BlindLine>(*this);
  }

 private:
  bool no_state_;
  int action_dims_;
  double x_ = 0.0;
};

double HalfBack(const Eigen::VectorXd& s) { return std::clamp(-0.5 * s(0), -1.0, 1.0); }

TEST(ImitationTest, PrivilegedPolicyActsOnTheTrueStateNotTheObservation) {
  BlindLine env;
  const PrivilegedPolicy teacher(&env, HalfBack, 0.0);
  EXPECT_EQ(teacher.state_dim(), 1);
  EXPECT_EQ(teacher.action_dim(), 1);
  Rng rng(3);
  RolloutTrace trace;
  absl::StatusOr<Rollout> r = RunRollout(env, teacher, rng, {}, &trace);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->steps(), 6);
  for (int t = 0; t < r->steps(); ++t) {
    EXPECT_EQ(r->observations(t, 0), 0.0);  // blind
    EXPECT_DOUBLE_EQ(r->actions(t, 0), -0.5 * trace.states(t, 0)) << t;
    EXPECT_DOUBLE_EQ(trace.states(t + 1, 0), 0.5 * trace.states(t, 0)) << t;
  }
  // With noise the draws scatter about the teacher's mean.
  const PrivilegedPolicy noisy(&env, HalfBack, 0.3);
  Eigen::VectorXd mean;
  double variance = 0.0;
  env.Reset(rng);
  noisy.Evaluate(Eigen::VectorXd::Zero(1), &mean, &variance);
  EXPECT_DOUBLE_EQ(mean(0), HalfBack(env.state()));
  EXPECT_DOUBLE_EQ(variance, 0.09);
}

TEST(ImitationTest, EachLabelIsTheTeachersIncrementAtTheStateItsStepWasTakenIn) {
  BlindLine env;
  // The actor pushes by +0.3 whatever happens; the teacher would pull back by half.
  const PrivilegedPolicy actor(&env, [](const Eigen::VectorXd&) { return 0.3; }, 0.0);
  Rng rng(11);
  absl::StatusOr<std::vector<Rollout>> data = LabelledRollouts(env, actor, HalfBack, 3, rng);
  ASSERT_TRUE(data.ok()) << data.status();
  ASSERT_EQ(data->size(), 3u);
  // The same roll-outs again (same seeds), with their true states.
  Rng again(11);
  for (const Rollout& r : *data) {
    RolloutTrace trace;
    absl::StatusOr<Rollout> twin = RunRollout(env, actor, again, {}, &trace);
    ASSERT_TRUE(twin.ok());
    ASSERT_EQ(r.raw_actions.rows(), r.steps());
    for (int t = 0; t < r.steps(); ++t) {
      EXPECT_DOUBLE_EQ(r.actions(t, 0), 0.3);  // applied: the actor's
      const double x = trace.states(t, 0);
      EXPECT_DOUBLE_EQ(r.raw_actions(t, 0), std::clamp(-0.5 * x, -1.0, 1.0)) << t;  // the label
    }
  }
  BlindLine stateless(/*no_state=*/true);
  const PrivilegedPolicy blind_actor(&stateless, [](const Eigen::VectorXd&) { return 0.0; }, 0.0);
  absl::StatusOr<std::vector<Rollout>> none =
      LabelledRollouts(stateless, blind_actor, HalfBack, 1, rng);
  EXPECT_EQ(none.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(none.status().message()), HasSubstr("no joint state"));
  BlindLine two_dims(false, 2);
  absl::StatusOr<std::vector<Rollout>> wide = LabelledRollouts(two_dims, actor, HalfBack, 1, rng);
  EXPECT_EQ(wide.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(wide.status().message()), HasSubstr("2 action dims"));
}

TEST(ImitationTest, TheLearnersPolicyFittedToASmoothTeacherReproducesItOnFreshRollouts) {
  RobotEnvironmentOptions o;
  o.observation = ObservationKind::kJoints;
  absl::StatusOr<SafetyFeedbackOptions> servo = FeedbackPreset("servo", o.robot.pendulum);
  ASSERT_TRUE(servo.ok());
  o.feedback = *servo;
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  ASSERT_TRUE(env.ok()) << env.status();
  const JointController teacher = [](const Eigen::VectorXd& s) {
    return std::clamp(0.8 * std::sin(s(0)) - 0.3 * s(1) - 0.2 * s(2), -1.0, 1.0);
  };
  const PrivilegedPolicy noisy(env->get(), teacher, 0.3);
  Rng rng(21);
  absl::StatusOr<std::vector<Rollout>> train = LabelledRollouts(**env, noisy, teacher, 8, rng);
  absl::StatusOr<std::vector<Rollout>> test = LabelledRollouts(**env, noisy, teacher, 4, rng);
  ASSERT_TRUE(train.ok() && test.ok()) << train.status() << test.status();
  LearnerOptions lo = DefaultLearnerOptions(**env);
  lo.num_features_value = lo.num_features_embedding = lo.num_features_policy = 200;
  absl::StatusOr<ImitationFit> fit = FitToLabels(*train, lo);
  ASSERT_TRUE(fit.ok()) << fit.status();
  ASSERT_NE(fit->update.policy, nullptr);
  // The yardstick: the labels' spread about their own mean (what a constant policy leaves).
  double sum = 0.0, square = 0.0;
  long n = 0;
  for (const Rollout& r : *test) {
    for (int t = 0; t < r.steps(); ++t, ++n) {
      sum += r.raw_actions(t, 0);
      square += r.raw_actions(t, 0) * r.raw_actions(t, 0);
    }
  }
  const double spread = std::sqrt(square / n - (sum / n) * (sum / n));
  ASSERT_GT(spread, 0.1);
  EXPECT_LT(fit->rms_error, 0.2 * spread);
  EXPECT_LT(RmsLabelError(*fit->update.policy, *test), 0.3 * spread);
  // The applied (noisy) actions are not what it fits: against them it is far worse.
  std::vector<Rollout> applied = *test;
  for (Rollout& r : applied) r.raw_actions = r.actions;
  EXPECT_GT(RmsLabelError(*fit->update.policy, applied),
            2 * RmsLabelError(*fit->update.policy, *test));
  // One roll-out is too few for the policy's cross-validation: the learner says so.
  absl::StatusOr<ImitationFit> one = FitToLabels({(*train)[0]}, lo);
  EXPECT_EQ(one.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(one.status().message()), HasSubstr("at least two"));
}

std::unique_ptr<RobotEnvironment> ServoJoints() {
  RobotEnvironmentOptions o;
  o.observation = ObservationKind::kJoints;
  absl::StatusOr<SafetyFeedbackOptions> servo = FeedbackPreset("servo", o.robot.pendulum);
  EXPECT_TRUE(servo.ok());
  if (servo.ok()) o.feedback = *servo;
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  EXPECT_TRUE(env.ok()) << env.status();
  return env.ok() ? *std::move(env) : nullptr;
}

TEST(ImitationTest, WithJointObservationsSplitLearningIsTheLearnersOwnIteration) {
  // Observing the joints, the split is no split: the dual's learner and the policy's see the
  // same window, so the fitted policy must be the one a plain learner's Update gives on the
  // same roll-outs (FitPolicy with Update's weights is Update's policy step, warm starts too).
  std::unique_ptr<RobotEnvironment> env = ServoJoints();
  std::unique_ptr<RobotEnvironment> twin = ServoJoints();
  ASSERT_TRUE(env && twin);
  LearnerOptions lo = DefaultLearnerOptions(*env);
  lo.num_features_value = lo.num_features_embedding = lo.num_features_policy = 40;
  lo.epsilon = 0.8;
  SplitLearningOptions so;
  so.initial_rollouts = 4;
  so.rollouts_per_iteration = 2;
  so.window_rollouts = 4;
  so.iterations = 2;
  absl::StatusOr<Learner> dual = Learner::Create(lo);
  absl::StatusOr<Learner> policy = Learner::Create(lo);
  absl::StatusOr<Learner> plain = Learner::Create(lo);
  ASSERT_TRUE(dual.ok() && policy.ok() && plain.ok());
  std::vector<SplitIteration> seen;
  Rng rng(7);
  const absl::Status run = LearnWithJointDual(*env, *dual, *policy, so, rng,
                                              [&](const SplitIteration& it) {
                                                seen.push_back(it);
                                                return absl::OkStatus();
                                              });
  ASSERT_TRUE(run.ok()) << run;
  ASSERT_EQ(seen.size(), 2u);
  EXPECT_EQ(dual->updates(), 2);
  EXPECT_EQ(policy->updates(), 0);
  // The slow reference: the protocol by hand with a plain learner.
  Rng again(7);
  absl::StatusOr<GaussianPolicy> exploratory =
      GaussianPolicy::Exploratory(3, twin->action_bounds(), 1.0);
  ASSERT_TRUE(exploratory.ok());
  std::shared_ptr<const Policy> current = std::make_shared<GaussianPolicy>(*exploratory);
  std::deque<Rollout> window;
  for (int k = 1; k <= 2; ++k) {
    for (int i = 0; i < (k == 1 ? 4 : 2); ++i) {
      absl::StatusOr<Rollout> r = RunRollout(*twin, *current, again);
      ASSERT_TRUE(r.ok());
      window.push_back(*r);
    }
    while (window.size() > 4) window.pop_front();
    absl::StatusOr<UpdateResult> u = plain->Update({window.begin(), window.end()});
    ASSERT_TRUE(u.ok()) << u.status();
    ASSERT_NE(u->policy, nullptr);
    current = u->policy;
    const SplitIteration& it = seen[k - 1];
    EXPECT_EQ(it.iteration, k);
    // Equal up to rounding: FitPolicy normalises the weights in another order than Update, so
    // the second batch's actions (and so its rewards) may differ in the last bits.
    EXPECT_NEAR(it.window_reward, u->diagnostics.mean_reward, 1e-12) << k;
    ASSERT_EQ(it.policy.hyper.policy_bandwidths.size(), 3u);
    for (int g = 0; g < 3; ++g) {
      EXPECT_NEAR(it.policy.hyper.policy_bandwidths[g], u->diagnostics.hyper.policy_bandwidths[g],
                  1e-9 * u->diagnostics.hyper.policy_bandwidths[g])
          << k;
    }
    for (double th : {-3.0, -2.0, -0.5}) {
      const Eigen::Vector3d s(th, 0.4, -0.3);
      EXPECT_NEAR(it.current->MeanAction(s)(0), u->policy->MeanAction(s)(0), 1e-9) << k;
    }
  }
  // An environment without a joint state is refused before any roll-out.
  BlindLine stateless(/*no_state=*/true);
  const absl::Status blind = LearnWithJointDual(stateless, *dual, *policy, so, rng,
                                                [](const SplitIteration&) {
                                                  return absl::OkStatus();
                                                });
  EXPECT_EQ(blind.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(blind.message()), HasSubstr("no joint state"));
  // Bad options are refused by name before anything runs.
  so.window_rollouts = 1;
  const absl::Status bad = LearnWithJointDual(*env, *dual, *policy, so, rng,
                                              [](const SplitIteration&) {
                                                return absl::OkStatus();
                                              });
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.message()), HasSubstr("window_rollouts 1"));
}

}  // namespace
}  // namespace reps
