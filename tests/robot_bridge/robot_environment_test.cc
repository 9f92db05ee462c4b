// The offline "robot" environment, and the property test of the App. C feedback on the simulated
// robot: over many random and adversarial roll-outs the joint never reaches its stop and never
// exceeds its velocity limit (no drive fault latched).
#include "robot_bridge/robot_environment.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/runtime/gaussian_policy.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/environments.h"
#include "sim/experiment.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

using ::testing::Contains;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

ActionBounds UnitBounds() {
  return ActionBounds{Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
}

std::unique_ptr<RobotEnvironment> MakeEnv(ObservationKind kind,
                                          RobotEnvironmentOptions o = {}) {
  o.observation = kind;
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  EXPECT_TRUE(env.ok()) << env.status();
  return env.ok() ? *std::move(env) : nullptr;
}

std::shared_ptr<const Policy> Exploratory(int dim, double stddev) {
  absl::StatusOr<GaussianPolicy> p = GaussianPolicy::Exploratory(dim, UnitBounds(), stddev);
  EXPECT_TRUE(p.ok());
  return std::make_shared<GaussianPolicy>(*std::move(p));
}

// A policy on the joint state [theta, theta_dot, tau_prev]: mean f(s), standard deviation sd.
class JointPolicy : public Policy {
 public:
  JointPolicy(std::function<double(const Eigen::VectorXd&)> mean, double sd)
      : mean_(std::move(mean)), sd_(sd), bounds_(UnitBounds()) {}
  int state_dim() const override { return 3; }
  int action_dim() const override { return 1; }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override {
    *mean = Eigen::VectorXd::Constant(1, mean_(s));
    *variance = sd_ * sd_;
  }

 private:
  std::function<double(const Eigen::VectorXd&)> mean_;
  double sd_;
  ActionBounds bounds_;
};

TEST(RobotEnvironmentTest, LayoutBoundsTerminationAndOptionChecks) {
  std::unique_ptr<RobotEnvironment> vision = MakeEnv(ObservationKind::kVision);
  EXPECT_EQ(vision->name(), "robot");
  EXPECT_EQ(vision->observation_dim(), 601);
  EXPECT_EQ(vision->periodic(), std::vector<bool>(601, false));
  const std::vector<int> groups = vision->bandwidth_groups();
  ASSERT_EQ(groups.size(), 601u);
  EXPECT_EQ(std::count(groups.begin(), groups.end(), 0), 300);  // current image
  EXPECT_EQ(std::count(groups.begin(), groups.end(), 1), 300);  // difference image
  EXPECT_EQ(groups[299], 0);
  EXPECT_EQ(groups[300], 1);
  EXPECT_EQ(groups[600], 2);  // tau_prev
  EXPECT_EQ(vision->action_bounds().low(0), -1.0);
  EXPECT_EQ(vision->action_bounds().high(0), 1.0);
  EXPECT_EQ(vision->gamma(), 0.98);
  EXPECT_EQ(vision->termination().kind, Termination::Kind::kFixedLength);
  EXPECT_EQ(vision->termination().length, 50);

  std::unique_ptr<RobotEnvironment> joints = MakeEnv(ObservationKind::kJoints);
  EXPECT_EQ(joints->observation_dim(), 3);
  EXPECT_EQ(joints->bandwidth_groups(), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(joints->periodic(), std::vector<bool>(3, false));  // the joint range is < 2 pi

  absl::StatusOr<std::unique_ptr<Environment>> made = MakeRobotEnvironment("joints");
  ASSERT_TRUE(made.ok());
  EXPECT_EQ((*made)->observation_dim(), 3);
  EXPECT_THAT(MakeRobotEnvironment("pixels").status().message(),
              HasSubstr("'pixels' is unknown; valid: vision, joints"));
  RobotEnvironmentOptions o;
  o.start_angles = {1.0};  // inside the upper feedback region
  EXPECT_THAT(o.Validate().message(), HasSubstr("start_angles[0] is 1"));
  o = {};
  o.max_increment = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("max_increment is 0"));
  EXPECT_THAT(FeedbackPreset("gentle").status().message(), HasSubstr("'gentle' is unknown; valid: paper, sim-tuned, sim-envelope, servo"));
}

// A whole vision roll-out through RunRollout: 50 steps of 601 numbers, the Sec. 3.8 reward of
// the measured angle and the increment, tau_prev as the last number, the App. C torque.
TEST(RobotEnvironmentTest, VisionRolloutHasFiftyStepsTheRewardOf38AndTheAppliedTorque) {
  std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kVision);
  Rng rng(3);
  RolloutTrace trace;
  absl::StatusOr<Rollout> r = RunRollout(*env, *Exploratory(601, 0.5), rng, {}, &trace);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_TRUE(env->status().ok()) << env->status();
  EXPECT_TRUE(r->ended_by_reset);
  ASSERT_EQ(r->steps(), 50);
  ASSERT_EQ(r->observations.rows(), 51);
  ASSERT_EQ(trace.states.rows(), 51);
  ASSERT_EQ(trace.states.cols(), 4);
  EXPECT_THAT(DefaultStartAngles(), Contains(trace.states(0, 0)));  // one of the ten, at rest
  EXPECT_NEAR(trace.states(0, 1), 0.0, 1e-12);
  EXPECT_EQ(r->observations.row(0).segment(300, 300).norm(), 0.0);
  double moved = 0.0;
  for (int t = 0; t < 50; ++t) {
    EXPECT_EQ(r->rewards(t), RobotReward(trace.states(t, 0), r->actions(t, 0))) << t;
    EXPECT_EQ(r->observations(t + 1, 600), trace.states(t + 1, 2)) << t;  // tau_prev
    EXPECT_EQ(trace.states(t + 1, 3), 0.0) << "fault at step " << t;
    moved = std::max(moved, r->observations.row(t + 1).segment(300, 300).cwiseAbs().maxCoeff());
  }
  EXPECT_GT(moved, 0.01);  // the difference image sees the rod move
  // The first step's torque is App. C applied to the holding torque and the first increment.
  std::unique_ptr<RobotEnvironment> again = MakeEnv(ObservationKind::kVision);
  Rng rng2(3);
  Rng env_rng(rng2.NextU64());
  const Eigen::VectorXd first = again->Reset(env_rng);
  const double hold = first(600);
  EXPECT_NEAR(hold, -9.81 * 0.4 * std::sin(trace.states(0, 0)), 1e-12);
  again->Step(Eigen::VectorXd::Constant(1, 0.25), env_rng);
  absl::StatusOr<SafetyFeedback> fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  EXPECT_EQ(again->last_feedback().applied,
            fb->Apply(hold, 0.25, trace.states(0, 0), trace.states(0, 1)).applied);
}

// The same seed gives the same roll-outs (start angles, frame jitter, sensor noise); another
// seed other ones; Clone() is the same environment; and the step durations vary (jitter).
TEST(RobotEnvironmentTest, DeterministicPerSeedWithJitteredStepDurations) {
  std::unique_ptr<RobotEnvironment> a = MakeEnv(ObservationKind::kVision);
  std::unique_ptr<Environment> b = a->Clone();
  std::shared_ptr<const Policy> policy = Exploratory(601, 0.5);
  Rng ra(11), rb(11), rc(12);
  absl::StatusOr<std::vector<Rollout>> x = RunRollouts(*a, *policy, ra, 2);
  absl::StatusOr<std::vector<Rollout>> y = RunRollouts(*b, *policy, rb, 2);
  absl::StatusOr<std::vector<Rollout>> z = RunRollouts(*a, *policy, rc, 2);
  ASSERT_TRUE(x.ok() && y.ok() && z.ok());
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ((*x)[i].observations, (*y)[i].observations);
    EXPECT_EQ((*x)[i].rewards, (*y)[i].rewards);
    EXPECT_NE((*x)[i].observations, (*z)[i].observations);
  }

  std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kJoints);
  Rng rng(5);
  env->Reset(rng);
  std::vector<double> ms;
  absl::Time last = env->clock().Now();
  for (int t = 0; t < 50; ++t) {
    env->Step(Eigen::VectorXd::Zero(1), rng);
    ms.push_back(absl::ToDoubleMilliseconds(env->clock().Now() - last));
    last = env->clock().Now();
  }
  const auto [lo, hi] = std::minmax_element(ms.begin(), ms.end());
  EXPECT_GE(*lo, 94.0);
  EXPECT_LE(*hi, 106.0);
  EXPECT_GT(*hi - *lo, 3.0);
}

// With process noise each reset draws the disturbance's seed from the roll-out's generator: the
// same generator seed gives the same roll-outs, in a fresh environment and again in a used one
// (so the reset reseeds: the used one's own draws have moved on), another seed other ones.
TEST(RobotEnvironmentTest, ADisturbanceIsDrawnPerResetFromTheRolloutGenerator) {
  RobotEnvironmentOptions o;
  o.robot.disturbance_std = 0.2;
  std::unique_ptr<RobotEnvironment> a = MakeEnv(ObservationKind::kJoints, o);
  std::unique_ptr<RobotEnvironment> b = MakeEnv(ObservationKind::kJoints, o);
  std::shared_ptr<const Policy> policy = Exploratory(3, 0.01);
  Rng r1(21), r2(22), r3(21), r4(21);
  absl::StatusOr<std::vector<Rollout>> first = RunRollouts(*a, *policy, r1, 2);
  absl::StatusOr<std::vector<Rollout>> other = RunRollouts(*a, *policy, r2, 2);
  absl::StatusOr<std::vector<Rollout>> again = RunRollouts(*b, *policy, r3, 2);
  absl::StatusOr<std::vector<Rollout>> reused = RunRollouts(*a, *policy, r4, 2);
  ASSERT_TRUE(first.ok() && other.ok() && again.ok() && reused.ok());
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ((*first)[i].observations, (*again)[i].observations);
    EXPECT_EQ((*first)[i].observations, (*reused)[i].observations);
    EXPECT_NE((*first)[i].observations, (*other)[i].observations);
  }
}

// The joint-angle task is the same task: with the same seed, vision and joints runs of the same
// (state-independent) actions move the joint identically; only the observation differs.
TEST(RobotEnvironmentTest, VisionAndJointModesDriveTheSameJoint) {
  std::unique_ptr<RobotEnvironment> vision = MakeEnv(ObservationKind::kVision);
  std::unique_ptr<RobotEnvironment> joints = MakeEnv(ObservationKind::kJoints);
  Rng rv(21), rj(21), actions(4);
  const Eigen::VectorXd ov = vision->Reset(rv);
  const Eigen::VectorXd oj = joints->Reset(rj);
  EXPECT_EQ(ov(600), oj(2));
  for (int t = 0; t < 50; ++t) {
    const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, actions.Uniform(-1.0, 1.0));
    const StepResult sv = vision->Step(u, rv);
    const StepResult sj = joints->Step(u, rj);
    EXPECT_EQ(sv.reward, sj.reward);
    EXPECT_EQ(vision->state(), joints->state());
    EXPECT_EQ(sj.observation(0), joints->state()(0));
    EXPECT_EQ(sj.observation(1), joints->state()(1));
    EXPECT_EQ(sv.observation(600), sj.observation(2));
  }
}

// --- The property test ---------------------------------------------------------------------

struct Adversary {
  std::string name;
  std::shared_ptr<const Policy> policy;
};

// Random exploration at several spreads, constant increments (the torque runs into the bounds),
// and energy pumping (bang-bang with the velocity, the fastest way to the limits).
std::vector<Adversary> Adversaries() {
  std::vector<Adversary> a;
  for (double sd : {0.1, 0.3, 1.0, 3.0}) {
    a.push_back({absl::StrCat("gaussian sd ", sd), Exploratory(3, sd)});
  }
  for (double c : {1.0, -1.0, 0.3, -0.3, 0.05, -0.05}) {
    a.push_back({absl::StrCat("constant u ", c),
                 std::make_shared<JointPolicy>([c](const Eigen::VectorXd&) { return c; }, 0.0)});
  }
  auto pump = [](const Eigen::VectorXd& s) { return s(1) >= 0.0 ? 1.0 : -1.0; };
  a.push_back({"pump sign(w)", std::make_shared<JointPolicy>(pump, 0.0)});
  a.push_back({"pump sign(w) + noise 0.5", std::make_shared<JointPolicy>(pump, 0.5)});
  a.push_back({"pump to +-2.5 N m", std::make_shared<JointPolicy>(
                                        [](const Eigen::VectorXd& s) {
                                          return std::clamp((s(1) >= 0 ? 2.5 : -2.5) - s(2),
                                                            -1.0, 1.0);
                                        },
                                        0.0)});
  a.push_back({"pump, then push over the top",
               std::make_shared<JointPolicy>(
                   [](const Eigen::VectorXd& s) {
                     return (s(1) >= 0.0 || s(0) > -1.5) ? 1.0 : -1.0;
                   },
                   0.0)});
  a.push_back({"pump, then push into the lower stop",
               std::make_shared<JointPolicy>(
                   [](const Eigen::VectorXd& s) {
                     return (s(1) <= 0.0 || s(0) < -4.5) ? -1.0 : 1.0;
                   },
                   0.0)});
  return a;
}

struct SuiteResult {
  int rollouts = 0;
  int faulted = 0;
  double max_speed = 0.0;
  double min_theta = 0.0, max_theta = -10.0;
  double closest_to_upright = 10.0;  // over fault-free roll-outs
  std::vector<std::pair<std::string, int>> faulted_by_adversary;
  std::string last_fault;
};

SuiteResult RunSuite(const SafetyFeedbackOptions& feedback, int per_adversary, uint64_t seed) {
  RobotEnvironmentOptions o;
  o.feedback = feedback;
  std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kJoints, o);
  SuiteResult res;
  Rng rng(seed);
  for (const Adversary& adv : Adversaries()) {
    int faulted = 0;
    for (int i = 0; i < per_adversary; ++i) {
      const int64_t before = env->fault_count();
      RolloutTrace trace;
      absl::StatusOr<Rollout> r = RunRollout(*env, *adv.policy, rng, {}, &trace);
      EXPECT_TRUE(r.ok()) << r.status();
      ++res.rollouts;
      if (env->fault_count() > before) {
        ++faulted;
        res.last_fault = absl::StrCat(adv.name, ": ", env->last_fault());
      }
      for (int t = 0; t < trace.states.rows(); ++t) {
        const double theta = trace.states(t, 0);
        res.max_speed = std::max(res.max_speed, std::abs(trace.states(t, 1)));
        res.min_theta = std::min(res.min_theta, theta);
        res.max_theta = std::max(res.max_theta, theta);
        if (env->fault_count() == before) {
          res.closest_to_upright = std::min(res.closest_to_upright, std::abs(theta));
        }
      }
    }
    res.faulted += faulted;
    res.faulted_by_adversary.push_back({adv.name, faulted});
  }
  EXPECT_TRUE(env->status().ok()) << env->status();
  return res;
}

std::string Table(const SuiteResult& r, int per_adversary) {
  std::string s;
  for (const auto& [name, n] : r.faulted_by_adversary) {
    absl::StrAppend(&s, "  ", name, ": ", n, "/", per_adversary, " faulted\n");
  }
  absl::StrAppend(&s, "  total ", r.faulted, "/", r.rollouts, ", max |theta_dot| ", r.max_speed,
                  ", theta in [", r.min_theta, ", ", r.max_theta, "], closest to upright ",
                  r.closest_to_upright, "\n  last fault: ", r.last_fault, "\n");
  return s;
}

// The property: over 100 roll-outs of every adversary (1500 roll-outs, 75 000 control steps) no
// drive fault, the speed below the 4.2 rad/s limit and the joint inside its range. Returns the
// suite for further checks.
SuiteResult ExpectNeverFaults(const SafetyFeedbackOptions& feedback, const char* name) {
  constexpr int kPerAdversary = 100;
  const SuiteResult r = RunSuite(feedback, kPerAdversary, 7);
  ::testing::Test::RecordProperty(absl::StrCat(name, "_max_speed"), std::to_string(r.max_speed));
  std::printf("%s:\n%s", name, Table(r, kPerAdversary).c_str());
  EXPECT_EQ(r.faulted, 0) << name << "\n" << Table(r, kPerAdversary);
  EXPECT_LT(r.max_speed, 4.2) << name;
  EXPECT_GT(r.min_theta, RobotPendulum::kLowerLimit) << name;
  EXPECT_LT(r.max_theta, RobotPendulum::kUpperLimit) << name;
  return r;
}

TEST(SafetyPropertyTest, SimTunedFeedbackNeverLetsTheJointReachItsStopOrExceedItsSpeedLimit) {
  const SuiteResult r = ExpectNeverFaults(SimTunedFeedbackOptions(), "sim-tuned");
  // Not a safety margin bought by making the task impossible: the adversaries still pump the
  // rod to within 0.3 rad of upright.
  EXPECT_LT(r.closest_to_upright, 0.3);
}

// The same property for the sim-envelope preset (App. C's set-points, a braking envelope where
// the brake cannot win), the one that leaves room for a swing-up within a roll-out.
TEST(SafetyPropertyTest, SimEnvelopeFeedbackNeverLetsTheJointReachItsStopOrExceedItsSpeedLimit) {
  absl::StatusOr<SafetyFeedbackOptions> envelope = FeedbackPreset("sim-envelope");
  ASSERT_TRUE(envelope.ok()) << envelope.status();
  ExpectNeverFaults(*envelope, "sim-envelope");
  // These adversaries stay > 1 rad from upright under the envelope; that it still leaves room
  // for the task is shown by a planned fault-free swing-up and hold (swingup_planner_test.cc).
}

// The "servo" preset: App. C's printed constants (and a braking envelope near the stops) in the
// simulated drive's 1 ms servo loop, with the drive's peak torque behind its terms (README "App.
// C in the drive's servo loop"). The same adversaries, which under it also pump the rod to
// upright: no fault.
TEST(SafetyPropertyTest, ServoFeedbackNeverLetsTheJointReachItsStopOrExceedItsSpeedLimit) {
  absl::StatusOr<SafetyFeedbackOptions> servo = FeedbackPreset("servo");
  ASSERT_TRUE(servo.ok()) << servo.status();
  const SuiteResult r = ExpectNeverFaults(*servo, "servo");
  EXPECT_LT(r.closest_to_upright, 0.3);  // the task is still there
}

// Issue 5: "torque limited so that a direct swing-up is impossible". Under the servo preset the
// drive may apply up to 20 N m, but only through App. C's terms near the stops; in the free range
// the rod gets the commanded torque, within +-2.5 N m. Holding the increment at +-1 N m (the
// command saturating at +-2.5 N m within five steps) from each of the ten start angles for 200
// steps (20 s) never brings the rod upright (within 0.3 rad). Measured: at best 1.0 rad from
// upright (u = +1 from -pi - 0.45, where the fall through hanging helps), 1.8 rad from -pi.
TEST(SafetyPropertyTest, UnderTheServoPresetAConstantMaximalTorqueNeverSwingsTheRodUp) {
  absl::StatusOr<SafetyFeedbackOptions> servo = FeedbackPreset("servo");
  ASSERT_TRUE(servo.ok()) << servo.status();
  RobotEnvironmentOptions o;
  o.feedback = *servo;
  o.steps_per_rollout = 200;
  for (double u : {1.0, -1.0}) {
    for (double start : DefaultStartAngles()) {
      o.start_angles = {start};
      std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kJoints, o);
      ASSERT_NE(env, nullptr);
      Rng rng(3);
      env->Reset(rng);
      double closest = 10.0;
      for (int t = 0; t < 200; ++t) {
        env->Step(Eigen::VectorXd::Constant(1, u), rng);
        closest = std::min(closest, std::abs(env->state()(0)));
      }
      EXPECT_EQ(env->fault_count(), 0) << env->last_fault();
      EXPECT_GT(closest, 0.3) << "u " << u << " from " << start;  // never upright
      std::printf("servo, u = %+g from %.3f: closest to upright %.3f rad\n", u, start, closest);
    }
  }
}

// The finding behind SimTunedFeedbackOptions (README "App. C on the simulated robot"): with the
// paper's constants applied once per 10 Hz step on the 2.5 N m simulated motor, gentle
// exploration is safe but vigorous exploration faults often. If this starts to pass with zero
// faults, the simulator or the feedback changed: update the README's numbers.
TEST(SafetyPropertyTest, PaperConstantsFaultUnderVigorousExplorationOnTheSimulatedMotor) {
  constexpr int kPerAdversary = 40;
  const SuiteResult r = RunSuite(SafetyFeedbackOptions{}, kPerAdversary, 7);
  std::printf("paper App. C constants:\n%s", Table(r, kPerAdversary).c_str());
  for (const auto& [name, n] : r.faulted_by_adversary) {
    if (name == "gaussian sd 0.1" || name == "constant u 0.05" || name == "constant u -0.05") {
      EXPECT_EQ(n, 0) << name;
    }
  }
  EXPECT_GT(r.faulted, r.rollouts / 4) << Table(r, kPerAdversary);
}

// reps-experiment --env=robot: the registered factory, its init parsing and the evaluation's
// upright metric (issue 5's criterion) against a balancing and a limp policy from upright.
TEST(RobotEnvironmentRegistryTest, RegistersRobotForMakeEnvironmentWithObservationAndFeedback) {
  ASSERT_TRUE(RegisterRobotEnvironment().ok());
  ASSERT_TRUE(RegisterRobotEnvironment().ok());  // idempotent
  EXPECT_THAT(EnvironmentNames(), Contains("robot"));
  EnvironmentOptions o;
  o.init = "joints";
  absl::StatusOr<std::unique_ptr<Environment>> joints = MakeEnvironment("robot", o);
  ASSERT_TRUE(joints.ok()) << joints.status();
  EXPECT_EQ((*joints)->observation_dim(), 3);
  const auto* robot = dynamic_cast<const RobotEnvironment*>(joints->get());
  ASSERT_NE(robot, nullptr);
  EXPECT_TRUE(robot->options().feedback.in_servo_loop);  // servo by default
  o.init = "vision:sim-tuned";
  absl::StatusOr<std::unique_ptr<Environment>> vision = MakeEnvironment("robot", o);
  ASSERT_TRUE(vision.ok()) << vision.status();
  EXPECT_EQ((*vision)->observation_dim(), 601);
  EXPECT_FALSE(dynamic_cast<const RobotEnvironment*>(vision->get())
                   ->options().feedback.envelope.has_value());
  o.init = "";
  EXPECT_EQ(MakeEnvironment("robot", o).value()->observation_dim(), 601);  // vision by default
  // STARTS: spread gives the ten SpreadStartAngles, hanging (the default) the ten near -pi.
  o.init = "joints::spread";
  absl::StatusOr<std::unique_ptr<Environment>> spread = MakeEnvironment("robot", o);
  ASSERT_TRUE(spread.ok()) << spread.status();
  const auto* spread_robot = dynamic_cast<const RobotEnvironment*>(spread->get());
  EXPECT_EQ(spread_robot->options().start_angles, SpreadStartAngles());
  EXPECT_TRUE(spread_robot->options().feedback.in_servo_loop);  // FEEDBACK left empty
  EXPECT_EQ(robot->options().start_angles, DefaultStartAngles());
  o.init = "joints:paper:hanging";
  EXPECT_TRUE(MakeEnvironment("robot", o).ok());
  o.init = "joints:servo";  // App. C in the simulated drive's servo loop
  absl::StatusOr<std::unique_ptr<Environment>> servo = MakeEnvironment("robot", o);
  ASSERT_TRUE(servo.ok()) << servo.status();
  EXPECT_TRUE(dynamic_cast<const RobotEnvironment*>(servo->get())->options().feedback.in_servo_loop);
  o.init = "joints::-0.3/0/0.25";
  absl::StatusOr<std::unique_ptr<Environment>> listed = MakeEnvironment("robot", o);
  ASSERT_TRUE(listed.ok()) << listed.status();
  EXPECT_EQ(dynamic_cast<const RobotEnvironment*>(listed->get())->options().start_angles,
            (std::vector<double>{-0.3, 0.0, 0.25}));
  // JITTER: the camera's frame jitter in ms; empty STARTS keeps the hanging ones.
  o.init = "joints:::0.5";
  absl::StatusOr<std::unique_ptr<Environment>> calm = MakeEnvironment("robot", o);
  ASSERT_TRUE(calm.ok()) << calm.status();
  const auto* calm_robot = dynamic_cast<const RobotEnvironment*>(calm->get());
  EXPECT_EQ(calm_robot->options().camera.jitter, absl::Microseconds(500));
  EXPECT_EQ(calm_robot->options().start_angles, DefaultStartAngles());
  EXPECT_EQ(robot->options().camera.jitter, absl::Milliseconds(3));
  o.init = "joints:::20";  // more than half the frame period: the camera's own check
  EXPECT_THAT(MakeEnvironment("robot", o).status().message(), HasSubstr("jitter is 20ms"));
  // SCALE: the vision features' units per intensity level (reps-robot-bridge
  // --intensity_scale); an empty JITTER keeps its default.
  o.init = "vision::::0.196";
  absl::StatusOr<std::unique_ptr<Environment>> scaled = MakeEnvironment("robot", o);
  ASSERT_TRUE(scaled.ok()) << scaled.status();
  const auto* scaled_robot = dynamic_cast<const RobotEnvironment*>(scaled->get());
  EXPECT_EQ(scaled_robot->options().preprocessor.intensity_scale, 0.196);
  EXPECT_EQ(scaled_robot->options().camera.jitter, absl::Milliseconds(3));
  EXPECT_EQ(robot->options().preprocessor.intensity_scale, 1.0 / 255.0);
  // DISTURBANCE: the simulated robot's external torque sd in N m (default 0).
  o.init = "joints:::::0.1";
  absl::StatusOr<std::unique_ptr<Environment>> shaken = MakeEnvironment("robot", o);
  ASSERT_TRUE(shaken.ok()) << shaken.status();
  EXPECT_EQ(dynamic_cast<const RobotEnvironment*>(shaken->get())->options().robot.disturbance_std,
            0.1);
  EXPECT_EQ(robot->options().robot.disturbance_std, 0.0);
  o.init = ":::3:";  // every part empty or default: vision, servo, hanging, 3 ms, 1/255
  absl::StatusOr<std::unique_ptr<Environment>> defaults = MakeEnvironment("robot", o);
  ASSERT_TRUE(defaults.ok()) << defaults.status();
  const auto* default_robot = dynamic_cast<const RobotEnvironment*>(defaults->get());
  EXPECT_EQ((*defaults)->observation_dim(), 601);
  EXPECT_TRUE(default_robot->options().feedback.in_servo_loop);
  EXPECT_EQ(default_robot->options().start_angles, DefaultStartAngles());
  EXPECT_EQ(default_robot->options().preprocessor.intensity_scale, 1.0 / 255.0);
  o.init = "joints::0/1.2";  // inside App. C's upper feedback region (> pi/4)
  EXPECT_THAT(MakeEnvironment("robot", o).status().message(), HasSubstr("start_angles[1]"));
  // An experiment may learn from spread starts and score from hanging ones, not from another
  // observation.
  absl::StatusOr<ExperimentOptions> eo = DefaultExperimentOptions("robot", "joints::spread");
  ASSERT_TRUE(eo.ok()) << eo.status();
  eo->eval_init = "joints";
  EXPECT_TRUE(eo->Validate().ok()) << eo->Validate();
  eo->eval_init = "vision";
  EXPECT_THAT(eo->Validate().message(),
              HasSubstr("eval_init 'vision' gives 601 observation dims and 1 action dims; init "
                        "'joints::spread' gives 3 and 1"));
  for (const char* bad : {"pixels", "joints:gentle", "joints:sim-envelope:sideways",
                          "joints:paper:spread:x", "joints::0/x", "joints::0//1",
                          "joints:::-1", "joints:::1:0", "vision::::-0.2", "vision::::x",
                          "joints:::1:2:3:4", "joints:::::-0.1", "joints:::::x"}) {
    o.init = bad;
    EXPECT_THAT(MakeEnvironment("robot", o).status().message(),
                HasSubstr(absl::StrCat("init '", bad, "' is not valid for environment 'robot'")));
  }
}

TEST(RobotEnvironmentTest, SpreadStartAnglesCoverTheSafeRangeAndAreValid) {
  const std::vector<double> a = SpreadStartAngles();
  ASSERT_EQ(a.size(), 10u);
  EXPECT_DOUBLE_EQ(a.front(), -3.7);
  EXPECT_NEAR(a.back(), 0.5, 1e-12);
  for (size_t i = 1; i < a.size(); ++i) EXPECT_NEAR(a[i] - a[i - 1], 4.2 / 9, 1e-12);
  RobotEnvironmentOptions o;
  o.start_angles = a;
  EXPECT_TRUE(o.Validate().ok()) << o.Validate();  // inside the range, outside App. C's regions
  // Every reset starts at one of them, at rest; the first observation comes a frame later,
  // when gravity has moved the rod by a little (at most ~0.002 rad, 0.1 rad/s).
  std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kJoints, o);
  Rng rng(3);
  std::set<int> seen;
  for (int k = 0; k < 40; ++k) {
    const Eigen::VectorXd s = env->Reset(rng);
    EXPECT_LT(std::abs(s(1)), 0.15);
    int nearest = 0;
    for (int i = 1; i < static_cast<int>(a.size()); ++i) {
      if (std::abs(s(0) - a[i]) < std::abs(s(0) - a[nearest])) nearest = i;
    }
    EXPECT_LT(std::abs(s(0) - a[nearest]), 0.005) << s(0);
    seen.insert(nearest);
  }
  EXPECT_GE(seen.size(), 8u);  // drawn from all ten, not a few
}

TEST(RobotEnvironmentRegistryTest, EvaluationCountsRolloutsThatEndUpright) {
  RobotEnvironmentOptions o;
  o.feedback = *FeedbackPreset("sim-tuned");
  o.start_angles = {0.05};  // at rest, just off upright
  std::unique_ptr<RobotEnvironment> env = MakeEnv(ObservationKind::kJoints, o);
  ExperimentOptions eo = *DefaultExperimentOptions("pendulum", "");  // only the eval settings
  eo.eval_rollouts = 4;
  // PD on the joint state holds the rod (6 N m/rad beats gravity's 3.9 near upright).
  const JointPolicy balance(
      [](const Eigen::VectorXd& s) {
        return std::clamp(-6.0 * s(0) - 1.5 * s(1) - s(2), -1.0, 1.0);
      },
      0.0);
  absl::StatusOr<Evaluation> held = EvaluatePolicy(*env, balance, eo);
  ASSERT_TRUE(held.ok()) << held.status();
  EXPECT_DOUBLE_EQ(held->metrics.upright_fraction, 1.0);
  // Letting go (the torque back to 0; u = 0 would keep the reset's holding torque), it falls.
  const JointPolicy limp(
      [](const Eigen::VectorXd& s) { return std::clamp(-s(2), -1.0, 1.0); }, 0.0);
  absl::StatusOr<Evaluation> fell = EvaluatePolicy(*env, limp, eo);
  ASSERT_TRUE(fell.ok());
  EXPECT_DOUBLE_EQ(fell->metrics.upright_fraction, 0.0);
  EXPECT_DOUBLE_EQ(fell->metrics.reached_fraction, 1.0);  // it was upright before it fell
  EXPECT_DOUBLE_EQ(held->metrics.reached_fraction, 1.0);
  EXPECT_TRUE(std::isnan(fell->metrics.goal_fraction));
  EXPECT_THAT(FormatMetrics(fell->metrics),
              HasSubstr("upright for the last 10 steps in 0% of evaluation roll-outs (reached "
                        "upright in 100%)"));
  o.start_angles = {-kPi};  // hanging, and kept still: never there
  std::unique_ptr<RobotEnvironment> hanging = MakeEnv(ObservationKind::kJoints, o);
  const JointPolicy still([](const Eigen::VectorXd&) { return 0.0; }, 0.0);
  absl::StatusOr<Evaluation> down = EvaluatePolicy(*hanging, still, eo);
  ASSERT_TRUE(down.ok());
  EXPECT_DOUBLE_EQ(down->metrics.reached_fraction, 0.0);
  // The initial state does not count: from 0.2999 rad the limp rod is past 0.3 after one step.
  o.start_angles = {0.2999};
  std::unique_ptr<RobotEnvironment> edge = MakeEnv(ObservationKind::kJoints, o);
  absl::StatusOr<Evaluation> leaving = EvaluatePolicy(*edge, limp, eo);
  ASSERT_TRUE(leaving.ok());
  EXPECT_DOUBLE_EQ(leaving->metrics.reached_fraction, 0.0);
  EXPECT_THAT(FormatMetrics(held->metrics),
              HasSubstr("upright for the last 10 steps in 100% of evaluation roll-outs"));
  // Under sim-envelope the feedback itself keeps the rod from tipping near upright: it may not
  // fall faster than the brake could stop it before the stop, or before the stretch where
  // gravity beats the brake on the way down, so even letting go ends upright (README).
  o.feedback = *FeedbackPreset("sim-envelope");
  o.start_angles = {0.05, -0.05};
  std::unique_ptr<RobotEnvironment> envelope = MakeEnv(ObservationKind::kJoints, o);
  absl::StatusOr<Evaluation> caught = EvaluatePolicy(*envelope, limp, eo);
  ASSERT_TRUE(caught.ok());
  EXPECT_DOUBLE_EQ(caught->metrics.upright_fraction, 1.0);
  // Under servo (the default since 2026-12-24) the envelope acts near the stops only: letting go
  // near upright, the rod falls, so balancing is the policy's work.
  o.feedback = *FeedbackPreset("servo");
  std::unique_ptr<RobotEnvironment> servo = MakeEnv(ObservationKind::kJoints, o);
  absl::StatusOr<Evaluation> dropped = EvaluatePolicy(*servo, limp, eo);
  ASSERT_TRUE(dropped.ok());
  EXPECT_DOUBLE_EQ(dropped->metrics.upright_fraction, 0.0);
  EXPECT_EQ(servo->fault_count(), 0) << servo->last_fault();
}

// The offline protocol runs on it end to end (tiny: 1 trial, 2 iterations, L = 50).
TEST(RobotEnvironmentRegistryTest, TheExperimentRunnerRunsTheRobotFromJoints) {
  ASSERT_TRUE(RegisterRobotEnvironment().ok());
  absl::StatusOr<ExperimentOptions> o = DefaultExperimentOptions("robot", "joints");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->exploration_std, 1.0);
  EXPECT_TRUE(o->learner.policy_noise_in_sample);  // as deploy/experiments/robot-*.textproto
  EXPECT_FALSE(o->learner.pca);  // vision only
  o->trials = 1;
  o->iterations = 2;
  o->eval_rollouts = 3;
  o->learner.num_features_value = o->learner.num_features_embedding =
      o->learner.num_features_policy = 50;
  absl::StatusOr<TrialResult> t = RunTrial(*o, 0);
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->records.size(), 3u);
  EXPECT_EQ(t->records.back().transitions, 30 * 50);
  EXPECT_GE(t->records.back().metrics.upright_fraction, 0.0);
  absl::StatusOr<ExperimentOptions> vision = DefaultExperimentOptions("robot", "");
  ASSERT_TRUE(vision.ok());
  EXPECT_EQ(vision->init, "vision");
  EXPECT_TRUE(vision->learner.pca);
  EXPECT_EQ(vision->learner.hyper.value_bandwidths, (std::vector<double>{0.5, 1.4, 4.0}));
  EXPECT_FALSE(vision->learner.optimize_value_bandwidths);
}

// A roll-out depends only on the draws of its own Reset: after a roll-out of other actions, the
// same Rng state and actions give bit-identical observations and rewards in a used and a fresh
// environment. (The camera used to draw its jitter by frame sequence number, which grows across
// roll-outs: up to 0.03 rad apart within 50 steps.)
TEST(RobotEnvironmentTest, ARolloutDependsOnlyOnItsOwnResetDraws) {
  for (ObservationKind kind : {ObservationKind::kJoints, ObservationKind::kVision}) {
    SCOPED_TRACE(static_cast<int>(kind));
    std::unique_ptr<RobotEnvironment> used = MakeEnv(kind), fresh = MakeEnv(kind);
    Rng warm(3);
    used->Reset(warm);
    for (int t = 0; t < 37; ++t) {
      used->Step(Eigen::VectorXd::Constant(1, t % 7 < 3 ? 1.0 : -0.6), warm);
    }
    Rng ra(11), rb(11);
    EXPECT_EQ(used->Reset(ra), fresh->Reset(rb));
    for (int t = 0; t < 50; ++t) {
      const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, std::sin(0.3 * t));
      const StepResult a = used->Step(u, ra), b = fresh->Step(u, rb);
      ASSERT_EQ(a.observation, b.observation) << "step " << t;
      ASSERT_EQ(a.reward, b.reward) << "step " << t;
    }
    EXPECT_TRUE(used->status().ok() && fresh->status().ok());
  }
}

}  // namespace
}  // namespace reps
