#include "robot_bridge/control_loop.h"

#include <atomic>
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/runtime/gaussian_policy.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "tests/robot_bridge/fakes.h"
#include "tests/robot_bridge/test_dirs.h"

namespace reps {
namespace {

using ::testing::Contains;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
const absl::Duration kFrame = absl::Seconds(1.0 / 30.0);
const absl::Duration kStep = 3 * kFrame;

std::shared_ptr<const Policy> ExploratoryPolicy(int dim) {
  ActionBounds bounds{Eigen::VectorXd::Constant(1, -0.5), Eigen::VectorXd::Constant(1, 0.5)};
  auto p = GaussianPolicy::Exploratory(dim, bounds, 0.2);
  EXPECT_TRUE(p.ok()) << p.status();
  return std::make_shared<GaussianPolicy>(*std::move(p));
}

cv::Mat RodImage() {
  cv::Mat img(60, 80, CV_8UC3, cv::Scalar(120, 120, 120));
  cv::line(img, cv::Point(40, 30), cv::Point(40, 55), cv::Scalar(0, 0, 255), 4);
  return img;
}

std::string FreshDir(const std::string& name) {
  return testing_util::FreshTestDir("control_loop", name);
}

// Everything a loop needs, on one manual clock.
struct Rig {
  explicit Rig(ObservationKind kind = ObservationKind::kJoints, std::string dir = "")
      : camera(&clock, kFrame, RodImage()), robot(&clock) {
    options.observation = kind;
    options.rollout_id_prefix = "test-run";
    options.worker_id = "bridge-test";
    options.log = [this](std::string_view line) { logs.emplace_back(line); };
    options.on_step = [this](const StepRecord& r) {
      steps.push_back(r);
      if (after_step) after_step(r);
    };
    policy.policy = ExploratoryPolicy(options.observation_dim());
    policy.version = 3;
    policy.fingerprint = 0xfeedbeef01ULL;
    policy.last_contact = clock.Now();
    auto b = RolloutBuffer::Open(dir.empty() ? FreshDir("rig") : dir);
    EXPECT_TRUE(b.ok()) << b.status();
    buffer = *std::move(b);
  }
  void Build() {
    auto l = ControlLoop::Create(options, {&clock, &camera, &robot, &policy, buffer.get()});
    ASSERT_TRUE(l.ok()) << l.status();
    loop = *std::move(l);
  }
  ControlLoop::TickResult MustTick() {
    if (learner_alive) policy.last_contact = clock.Now();
    absl::StatusOr<ControlLoop::TickResult> r = loop->Tick();
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? *r : ControlLoop::TickResult{};
  }
  // Ticks until a roll-out ends (completed or held); returns that tick's result.
  ControlLoop::TickResult TickUntilRolloutEnds(int max_ticks = 1000) {
    for (int i = 0; i < max_ticks; ++i) {
      const ControlLoop::TickResult r = MustTick();
      if (r.event == ControlLoop::Event::kRolloutCompleted || r.event == ControlLoop::Event::kHold) {
        return r;
      }
    }
    ADD_FAILURE() << "no roll-out end within " << max_ticks << " ticks";
    return {};
  }
  Rollout OnlyBufferedRollout() {
    const std::vector<std::string> ids = buffer->Ids();
    EXPECT_EQ(ids.size(), 1u);
    if (ids.empty()) return {};
    absl::StatusOr<Rollout> r = buffer->Load(ids.back());
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? *r : Rollout{};
  }
  ManualClock clock;
  FakeCamera camera;
  FakeRobot robot;
  FakePolicySource policy;
  std::unique_ptr<RolloutBuffer> buffer;
  ControlLoopOptions options;
  std::unique_ptr<ControlLoop> loop;
  std::vector<StepRecord> steps;
  std::vector<std::string> logs;
  std::function<void(const StepRecord&)> after_step;
  bool learner_alive = true;  // MustTick() refreshes the learner's last contact
};

TEST(ControlLoopOptionsTest, DefaultsValidateAndRejectBadValuesNamingTheField) {
  ControlLoopOptions o;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_EQ(o.observation_dim(), 601);
  EXPECT_EQ(o.start_angles.size(), 10u);
  o.frames_per_step = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("frames_per_step is 0"));
  o = {};
  o.start_angles = {1.5};
  EXPECT_THAT(o.Validate().message(), HasSubstr("start_angles[0] is 1.5"));
  o = {};
  o.rollout_id_prefix = "a/b";
  EXPECT_THAT(o.Validate().message(), HasSubstr("rollout_id_prefix is 'a/b'"));
  o = {};
  o.safe_max_angle = 2.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("safe_max_angle <= hard_max_angle"));
  o = {};
  o.learner_timeout = absl::ZeroDuration();
  EXPECT_THAT(o.Validate().message(), HasSubstr("learner_timeout is 0"));
}

TEST(ControlLoopOptionsTest, ParseStartAnglesReadsListsAndNamesTheBadEntry) {
  absl::StatusOr<std::vector<double>> a = ParseStartAngles("-0.3/0/0.25", '/');
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(*a, (std::vector<double>{-0.3, 0.0, 0.25}));
  EXPECT_EQ(ParseStartAngles("-1.5", ',').value(), (std::vector<double>{-1.5}));
  for (const char* bad : {"-1,x", "-1,,2", "-1,nan", ""}) {
    const absl::Status s = ParseStartAngles(bad, ',').status();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(std::string(s.message()), HasSubstr(absl::StrCat("(in '", bad, "')")));
  }
}

// ExperimentConfig.exploration_hold_steps through the bridge: while the policy is the
// exploratory one, each draw is kept for that many steps (raw draws piecewise constant, a new
// one at steps 0, 4, 8, ...); a learned policy, or a hold of 1, draws anew every step.
TEST(ControlLoopTest, ExploratoryDrawsAreHeldForTheConfiguredSteps) {
  // Steps whose raw draw differs from the previous step's, in one 50-step roll-out.
  auto changes = [](bool exploratory, int hold) {
    Rig rig(ObservationKind::kJoints);
    rig.policy.exploratory = exploratory;
    rig.options.exploration_hold_steps = hold;
    rig.Build();
    EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
    EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
    const Rollout r = rig.OnlyBufferedRollout();
    EXPECT_EQ(r.steps(), 50);
    std::vector<int> at;
    for (int t = 1; t < r.steps(); ++t) {
      if (r.raw_actions(t, 0) != r.raw_actions(t - 1, 0)) at.push_back(t);
    }
    return at;
  };
  std::vector<int> every_fourth;
  for (int t = 4; t < 50; t += 4) every_fourth.push_back(t);
  EXPECT_EQ(changes(true, 4), every_fourth);
  EXPECT_EQ(changes(false, 4).size(), 49u);  // a learned policy: no hold
  EXPECT_EQ(changes(true, 1).size(), 49u);
  ControlLoopOptions o;
  o.exploration_hold_steps = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("exploration_hold_steps is 0; need >= 1"));
}

// Every step names the policy version its roll-out runs, taken before the reset: one published
// during the reset (2 s in real time, while the bridge's background refresh runs) is the next
// roll-out's. The bridge labels the live view and trajectories.csv from it (before, from the
// cache's newest version, which could be that newer one).
TEST(ControlLoopTest, StepsNameTheRolloutsPolicyVersionNotANewerOne) {
  Rig rig(ObservationKind::kJoints);
  rig.Build();
  rig.robot.on_move_to_start = [&rig] { rig.policy.version = 4; };
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
  ASSERT_EQ(rig.steps.size(), 50u);
  for (const StepRecord& s : rig.steps) EXPECT_EQ(s.policy_version, 3);
  EXPECT_EQ(rig.OnlyBufferedRollout().policy_version, 3);
  rig.steps.clear();
  rig.robot.on_move_to_start = nullptr;
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
  ASSERT_EQ(rig.steps.size(), 50u);
  for (const StepRecord& s : rig.steps) EXPECT_EQ(s.policy_version, 4);
}

TEST(ControlLoopTest, EveryThirdFrameIsAControlStep) {
  const int64_t before_ms = absl::ToUnixMillis(absl::Now());
  Rig rig(ObservationKind::kVision);
  rig.camera.jitter = [](int64_t k) { return absl::Milliseconds((k * 7919) % 11 - 5); };
  rig.Build();
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);

  ASSERT_EQ(rig.steps.size(), 50u);
  for (size_t i = 1; i < rig.steps.size(); ++i) {
    EXPECT_EQ(rig.steps[i].frame_sequence - rig.steps[i - 1].frame_sequence, 3) << i;
    EXPECT_EQ(rig.steps[i].frame_time, rig.camera.Arrival(rig.steps[i].frame_sequence));
  }
  // 50 step commands (ramped over one control step) and the hold sent at the roll-out's end.
  ASSERT_EQ(rig.robot.commands.size(), 51u);
  for (size_t i = 0; i < 50; ++i) {
    EXPECT_EQ(rig.robot.commands[i].ramp, kStep);
    EXPECT_EQ(rig.robot.commands[i].time, rig.steps[i].command_time);
    EXPECT_EQ(rig.robot.commands[i].torque, rig.steps[i].feedback.applied);
  }
  // The measured period is the mean spacing of the control frames (jitter included).
  const LoopStats& s = rig.loop->stats();
  EXPECT_EQ(s.period.count, 50);  // 49 within the roll-out's steps + the final observation
  EXPECT_EQ(s.period.sum, rig.camera.Arrival(rig.steps.back().frame_sequence + 3) -
                              rig.camera.Arrival(rig.steps.front().frame_sequence));
  EXPECT_GT(s.period.max, s.period.min);
  EXPECT_EQ(s.overruns, 0);
  EXPECT_EQ(s.rollouts_completed, 1);

  const Rollout r = rig.OnlyBufferedRollout();
  EXPECT_EQ(r.id, "test-run-000000");
  EXPECT_EQ(r.worker_id, "bridge-test");
  EXPECT_EQ(r.policy_version, 3);
  EXPECT_EQ(r.feature_map_fingerprint, 0xfeedbeef01ULL);  // the server checks it on upload
  EXPECT_TRUE(r.ended_by_reset);
  // Stamped with the wall time when it ended (the loop's own clock is a fake here).
  EXPECT_GE(r.finished_unix_ms, before_ms);
  EXPECT_LE(r.finished_unix_ms, absl::ToUnixMillis(absl::Now()));
  EXPECT_TRUE(r.Validate(601, 1, 50).ok()) << r.Validate(601, 1, 50);
  EXPECT_EQ(r.steps(), 50);
  // The last observation element is the previously applied torque: the reset's holding torque,
  // then each step's commanded torque.
  EXPECT_EQ(r.observations(0, 600), rig.robot.holding_torque);
  for (int t = 1; t <= 50; ++t) EXPECT_EQ(r.observations(t, 600), rig.steps[t - 1].feedback.applied);
  // Nothing moves in the fake images: every difference image is zero.
  EXPECT_EQ(r.observations.middleCols(300, 300).cwiseAbs().maxCoeff(), 0.0);
  for (int t = 0; t < 50; ++t) EXPECT_EQ(r.actions(t, 0), rig.steps[t].u);
  // The policy's Gaussian draws travel with the roll-out; clipped to the increment bound they
  // are the applied increments.
  ASSERT_EQ(r.raw_actions.rows(), 50);
  for (int t = 0; t < 50; ++t) {
    EXPECT_EQ(r.clipped[t] == 0, r.raw_actions(t, 0) == r.actions(t, 0)) << t;
  }
}

TEST(ControlLoopTest, ResetsEveryFiftyStepsCyclingThroughTheTenStartAngles) {
  Rig rig;
  rig.Build();
  for (int i = 0; i < 12; ++i) {
    EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
  }
  const std::vector<double> angles = DefaultStartAngles();
  ASSERT_EQ(rig.robot.starts.size(), 12u);
  for (int i = 0; i < 12; ++i) EXPECT_EQ(rig.robot.starts[i], angles[i % 10]);
  EXPECT_EQ(rig.buffer->size(), 12);
  EXPECT_EQ(rig.buffer->Ids().back(), "test-run-000011");
  absl::StatusOr<Rollout> r = rig.buffer->Load("test-run-000011");
  ASSERT_TRUE(r.ok());
  // Joint observations: [theta, theta_dot, tau_prev], starting at rest at the start angle.
  EXPECT_EQ(r->observations(0, 0), angles[1]);
  EXPECT_EQ(r->observations(0, 1), 0.0);
  EXPECT_EQ(r->observations(0, 2), rig.robot.holding_torque);
}

// Each step's joint state and commanded torque go with the roll-out as measurements (for the
// Fig. 8a phase plot from the store), including in a vision roll-out that has no joint angle.
TEST(ControlLoopTest, RolloutsCarryTheMeasuredJointStateAndTorquePerStep) {
  Rig rig(ObservationKind::kVision);
  rig.Build();
  EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
  const Rollout r = rig.OnlyBufferedRollout();
  ASSERT_EQ(r.steps(), 50);
  EXPECT_THAT(r.measurement_names, ElementsAre("theta", "theta_dot", "torque"));
  ASSERT_EQ(r.measurements.rows(), 50);
  ASSERT_EQ(rig.steps.size(), 50u);
  for (int i = 0; i < 50; ++i) {
    EXPECT_EQ(r.measurements(i, 0), rig.steps[i].joint.position);
    EXPECT_EQ(r.measurements(i, 1), rig.steps[i].joint.velocity);
    EXPECT_EQ(r.measurements(i, 2), rig.steps[i].feedback.applied);
  }
  EXPECT_TRUE(r.Validate(601, 1, 50).ok());
}

TEST(ControlLoopTest, AppliesTheAppendixCFeedbackToEveryCommand) {
  Rig rig;
  rig.options.start_angles = {-4.0};  // inside the lower feedback region, inside the safe range
  rig.Build();
  rig.TickUntilRolloutEnds();
  ASSERT_EQ(rig.steps.size(), 50u);
  double tau = rig.robot.holding_torque;
  for (const StepRecord& s : rig.steps) {
    EXPECT_NEAR(s.feedback.spring, 1.0951377451914, 1e-12);  // 15 (-5/4 pi + 4)
    EXPECT_NEAR(s.feedback.applied, std::min(tau + s.u + s.feedback.spring, s.feedback.tau_max),
                1e-12);
    tau = s.feedback.applied;
  }
}

// The servo preset: the loop hands App. C to the drive (refused by a driver that cannot run it)
// and commands only the accumulated increments, clamped to the command limit, with no spring
// or damper of its own even deep in the lower region.
TEST(ControlLoopTest, InTheServoLoopTheDriveRunsAppendixCAndTheLoopCommandsTheIncrements) {
  RobotPendulumOptions rod;
  rod.torque_limit = 0.5;  // small, so the clamp is reached
  absl::StatusOr<SafetyFeedbackOptions> servo = ServoFeedbackOptions(rod);
  ASSERT_TRUE(servo.ok()) << servo.status();
  Rig refused;
  refused.options.feedback = *servo;
  absl::StatusOr<std::unique_ptr<ControlLoop>> l = ControlLoop::Create(
      refused.options, {&refused.clock, &refused.camera, &refused.robot, &refused.policy,
                        refused.buffer.get()});
  EXPECT_EQ(l.status().code(), absl::StatusCode::kUnimplemented);
  EXPECT_THAT(l.status().message(), HasSubstr("servo loop"));

  Rig rig;
  rig.options.feedback = *servo;
  rig.options.start_angles = {-4.0};  // inside the lower region (spring 1.095 N m per step)
  rig.robot.servo_capable = true;
  rig.Build();
  ASSERT_EQ(rig.robot.servo_feedback.size(), 1u);
  EXPECT_TRUE(rig.robot.servo_feedback[0].in_servo_loop);
  EXPECT_EQ(rig.robot.servo_feedback[0].command_limit, 0.5);
  rig.TickUntilRolloutEnds();
  ASSERT_EQ(rig.steps.size(), 50u);
  double tau = std::clamp(rig.robot.holding_torque, -0.5, 0.5);
  int clamped = 0;
  for (const StepRecord& s : rig.steps) {
    EXPECT_EQ(s.feedback.spring, 0.0);
    EXPECT_NEAR(s.feedback.applied, std::clamp(tau + s.u, -0.5, 0.5), 1e-12);
    clamped += s.feedback.limited ? 1 : 0;
    tau = s.feedback.applied;
  }
  EXPECT_GT(clamped, 0);
  // Every command the loop sent is one of those (the first is the holding torque's hold).
  EXPECT_EQ(rig.robot.commands.back().torque, rig.steps.back().feedback.applied);
}

TEST(ControlLoopTest, ComputeOverrunIsCountedAndTheCycleSkippedNotRunLate) {
  Rig rig;
  rig.Build();
  // Step 10's joint read stalls for two frame periods: past the one-frame budget.
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 9) rig.robot.on_read = [&](int) {
      rig.robot.on_read = nullptr;
      rig.clock.AdvanceBy(2 * kFrame);
    };
  };
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.event, ControlLoop::Event::kHold);
  EXPECT_EQ(r.reason, HoldReason::kMissedDeadline);
  EXPECT_EQ(rig.loop->stats().overruns, 1);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("its action is not applied"));
  // Ten steps were applied, then one hold command; no late or catch-up step commands.
  EXPECT_EQ(rig.steps.size(), 10u);
  EXPECT_EQ(rig.robot.commands.size(), 11u);
  const Rollout cut = rig.OnlyBufferedRollout();
  EXPECT_FALSE(cut.ended_by_reset);
  EXPECT_EQ(cut.steps(), 10);  // step 10's observation arrived in time and is the last state
  EXPECT_TRUE(cut.Validate(3, 1).ok());
  // The next tick starts a fresh roll-out from a reset.
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_EQ(rig.robot.starts.size(), 2u);
}

TEST(ControlLoopTest, MissedControlFrameIsAnOverrunAndIsNotActedOn) {
  Rig rig;
  rig.Build();
  // After step 10's command the loop stalls for five frame periods: control frame 11 is
  // replaced by newer frames before the loop looks.
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 10) rig.clock.AdvanceBy(5 * kFrame);
  };
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kMissedDeadline);
  EXPECT_EQ(rig.loop->stats().overruns, 1);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("was missed"));
  EXPECT_EQ(rig.steps.size(), 11u);
  EXPECT_EQ(rig.robot.commands.size(), 12u);  // 11 steps + 1 hold, none for the late frame
  const Rollout cut = rig.OnlyBufferedRollout();
  EXPECT_EQ(cut.steps(), 10);  // step 10's next state never came on time: dropped
  EXPECT_TRUE(cut.Validate(3, 1).ok());
}

TEST(ControlLoopTest, StaleFrameHolds) {
  Rig rig;
  rig.Build();
  rig.MustTick();  // starts at some frame s0
  const int64_t s0 = rig.steps[0].frame_sequence;
  // Control frame of step 5 comes with a timestamp 2.5 frame periods old.
  rig.camera.lag = [s0](int64_t k) {
    return k == s0 + 15 ? 2.5 * kFrame : absl::ZeroDuration();
  };
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kStaleFrame);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("old (limit 66.7 ms)"));
  EXPECT_EQ(rig.OnlyBufferedRollout().steps(), 4);
  EXPECT_EQ(rig.loop->stats().holds[static_cast<int>(HoldReason::kStaleFrame)], 1);
}

TEST(ControlLoopTest, CameraThatStopsDeliveringHoldsAndKeepsHolding) {
  Rig rig;
  rig.Build();
  rig.MustTick();
  rig.camera.last_frame = rig.steps[0].frame_sequence + 3 * 6 + 1;  // nothing after step 6
  EXPECT_EQ(rig.TickUntilRolloutEnds().reason, HoldReason::kStaleFrame);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("did not arrive"));
  EXPECT_EQ(rig.OnlyBufferedRollout().steps(), 6);
  // Still no frames: every later tick resets, finds no frame and holds.
  for (int i = 0; i < 3; ++i) EXPECT_EQ(rig.MustTick().reason, HoldReason::kStaleFrame);
  EXPECT_EQ(rig.loop->stats().holds[static_cast<int>(HoldReason::kStaleFrame)], 1);  // one episode
  EXPECT_EQ(rig.loop->stats().rollouts_started, 1);
}

TEST(ControlLoopTest, NoPolicyHoldsOnAFixedRateScheduleWithoutMovingTheRobot) {
  Rig rig;
  rig.policy.policy = nullptr;
  rig.Build();
  const absl::Time t0 = rig.clock.Now();
  for (int i = 0; i < 4; ++i) {
    const ControlLoop::TickResult r = rig.MustTick();
    EXPECT_EQ(r.event, ControlLoop::Event::kHold);
    EXPECT_EQ(r.reason, HoldReason::kNoPolicy);
  }
  EXPECT_TRUE(rig.robot.starts.empty());
  ASSERT_EQ(rig.robot.commands.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(rig.robot.commands[i].time, t0 + i * kStep);  // next += period
    EXPECT_EQ(rig.robot.commands[i].torque, 0.0);           // hanging at rest, no feedback
  }
  EXPECT_EQ(rig.loop->stats().holds[static_cast<int>(HoldReason::kNoPolicy)], 1);
  EXPECT_EQ(rig.loop->stats().hold_ticks, 4);
  EXPECT_THAT(rig.logs, Contains(HasSubstr("safe hold (no policy)")));
  rig.policy.policy = ExploratoryPolicy(3);
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_THAT(rig.logs, Contains(HasSubstr("hold over (no policy)")));
}

TEST(ControlLoopTest, OverrunningHoldTicksAreSkippedNotBurstThrough) {
  Rig rig;
  rig.policy.policy = nullptr;
  rig.Build();
  const absl::Time t0 = rig.clock.Now();
  rig.robot.on_command = [&](int n) {
    if (n == 2) rig.clock.AdvanceBy(2.5 * kStep);  // the second hold tick overruns
  };
  for (int i = 0; i < 4; ++i) rig.MustTick();
  ASSERT_EQ(rig.robot.commands.size(), 4u);
  EXPECT_EQ(rig.robot.commands[0].time, t0);
  EXPECT_EQ(rig.robot.commands[1].time, t0 + kStep);
  // Slots t0 + 2 step and t0 + 3 step were missed and skipped; the schedule stays on the grid.
  EXPECT_EQ(rig.robot.commands[2].time, t0 + 4 * kStep);
  EXPECT_EQ(rig.robot.commands[3].time, t0 + 5 * kStep);
  EXPECT_EQ(rig.loop->stats().hold_ticks_skipped, 2);
}

TEST(ControlLoopTest, PolicyWithTheWrongLayoutIsRefusedWithAClearMessage) {
  Rig rig;
  rig.policy.policy = ExploratoryPolicy(601);
  rig.Build();
  const ControlLoop::TickResult r = rig.MustTick();
  EXPECT_EQ(r.reason, HoldReason::kPolicyMismatch);
  EXPECT_THAT(rig.loop->stats().last_hold_detail,
              HasSubstr("takes a 601-dim state and gives a 1-dim action; this bridge produces "
                        "3-dim observations"));
  EXPECT_TRUE(rig.robot.starts.empty());
}

TEST(ControlLoopTest, LearnerUnreachableTooLongHoldsAtStartAndMidRollout) {
  Rig rig;
  rig.learner_alive = false;
  rig.options.learner_timeout = absl::Seconds(30);
  rig.Build();
  rig.policy.last_contact = rig.clock.Now() - absl::Seconds(31);
  EXPECT_EQ(rig.MustTick().reason, HoldReason::kLearnerUnreachable);
  EXPECT_TRUE(rig.robot.starts.empty());
  rig.policy.last_contact = rig.clock.Now();
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 19) rig.policy.last_contact = rig.clock.Now() - absl::Seconds(31);
  };
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kLearnerUnreachable);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("no answer from the learner for 31"));
  const Rollout cut = rig.OnlyBufferedRollout();
  EXPECT_EQ(cut.steps(), 20);  // observation 20 arrived in time: kept as the last state
  EXPECT_FALSE(cut.ended_by_reset);
}

TEST(ControlLoopTest, JointOutsideTheSafeRangeHoldsAndEndsTheRollout) {
  Rig rig;
  rig.Build();
  const double outside = rig.options.safe_max_angle + 0.05;
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 6) rig.robot.position = outside;
  };
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kJointOutOfRange);
  const Rollout cut = rig.OnlyBufferedRollout();
  EXPECT_EQ(cut.steps(), 7);
  EXPECT_EQ(cut.observations(7, 0), outside);
  // The hold still runs the App. C feedback: the spring pushes back down (negative torque).
  EXPECT_LT(rig.robot.commands.back().torque, rig.steps.back().feedback.applied);
  EXPECT_TRUE(rig.robot.estops.empty());
}

TEST(ControlLoopTest, TooFastIsOutOfRangeToo) {
  Rig rig;
  rig.Build();
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 3) rig.robot.velocity = -4.5;
  };
  EXPECT_EQ(rig.TickUntilRolloutEnds().reason, HoldReason::kJointOutOfRange);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("theta_dot = -4.5"));
}

TEST(ControlLoopTest, JointPastTheHardLimitIsAnEmergencyStop) {
  Rig rig;
  rig.Build();
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 6) rig.robot.position = 0.5 * kPi + 0.01;
  };
  absl::StatusOr<ControlLoop::TickResult> r;
  do {
    r = rig.loop->Tick();
  } while (r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kAborted);
  EXPECT_THAT(r.status().message(), HasSubstr("past its hard limits"));
  ASSERT_EQ(rig.robot.estops.size(), 1u);
  EXPECT_TRUE(rig.loop->stats().emergency_stopped);
  EXPECT_EQ(rig.loop->Tick().status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(rig.OnlyBufferedRollout().steps(), 6);  // the data up to the stop is kept
}

TEST(ControlLoopTest, RobotErrorsAndALostCameraAreEmergencyStops) {
  {
    Rig rig;
    rig.Build();
    rig.MustTick();
    rig.robot.read_error = absl::UnavailableError("fieldbus down");
    EXPECT_THAT(rig.loop->Tick().status().message(), HasSubstr("fieldbus down"));
    EXPECT_EQ(rig.robot.estops.size(), 1u);
  }
  {
    Rig rig;
    rig.Build();
    rig.MustTick();
    rig.camera.last_frame = rig.steps[0].frame_sequence + 2;
    rig.camera.end_status = absl::UnavailableError("camera has failed");
    EXPECT_THAT(rig.loop->Tick().status().message(), HasSubstr("camera lost: camera has failed"));
    EXPECT_EQ(rig.robot.estops.size(), 1u);
  }
}

// A recorded video's end is a replay's normal end: the robot holds, the partial roll-out is kept,
// and the loop says so and stops; no emergency stop (before, one, and the bridge exited 1).
TEST(ControlLoopTest, AVideoThatEndsStopsTheLoopWithoutAnEmergencyStop) {
  Rig rig;
  rig.Build();
  rig.MustTick();
  rig.camera.last_frame = rig.steps[0].frame_sequence + 3 * 4;  // four more control frames
  rig.camera.end_status = absl::OutOfRangeError("video 'x.avi' ended after 13 good frames");
  ControlLoop::TickResult r;
  for (int i = 0; i < 10 && r.event != ControlLoop::Event::kSourceEnded; ++i) r = rig.MustTick();
  EXPECT_EQ(r.event, ControlLoop::Event::kSourceEnded);
  EXPECT_TRUE(rig.robot.estops.empty());
  EXPECT_EQ(rig.OnlyBufferedRollout().steps(), 4);
  EXPECT_THAT(rig.logs.back(), HasSubstr("the camera's input ended (video 'x.avi' ended"));
  EXPECT_TRUE(rig.loop->Shutdown().ok());
  EXPECT_TRUE(rig.robot.estops.empty());
}

// A camera that delivers frames faster than its nominal rate (a device that ignores the rate
// asked for) would run the loop too often: after ten control steps the loop holds and says the
// measured rate (before, a 60 fps stream read as 30 fps ran the loop at 20 Hz without a word).
// The roll-out is not recorded, and no new one starts until the rate, measured again, is right.
TEST(ControlLoopTest, CameraFasterThanItsNominalRateHolds) {
  Rig rig;
  rig.camera.nominal_period = 2 * kFrame;  // says 15 fps, delivers 30
  rig.Build();
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kCameraRate);
  EXPECT_THAT(rig.loop->stats().last_hold_detail,
              HasSubstr("the camera delivers a frame every 33.3 ms (about 30 fps, over the last "
                        "10 control steps), not every 66.7 ms (its nominal 15 fps): the control "
                        "steps would come every 100.0 ms, not 200.0 ms"));
  EXPECT_EQ(rig.steps.size(), 10u);
  EXPECT_TRUE(rig.buffer->Ids().empty());  // taken at the wrong rate: not recorded
  // It stays held: each later tick measures the rate again, without moving the robot.
  for (int i = 0; i < 3; ++i) EXPECT_EQ(rig.MustTick().reason, HoldReason::kCameraRate) << i;
  EXPECT_EQ(rig.loop->stats().rollouts_started, 1);
  EXPECT_EQ(rig.loop->stats().holds[static_cast<int>(HoldReason::kCameraRate)], 1);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("measured over 30 frames"));
  // Told the right rate (a camera that settles), the next tick measures it and starts.
  rig.camera.nominal_period.reset();
  EXPECT_EQ(rig.MustTick().event, ControlLoop::Event::kRolloutStarted);
  EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
  EXPECT_EQ(rig.buffer->Ids().size(), 1u);
}

// A camera slower than it says (45 fps nominal, 30 delivered) runs the loop too seldom; the
// stale-frame limit (two frame periods late) lets it through, the rate check does not (before,
// it ran at 6.7 Hz without a hold).
TEST(ControlLoopTest, CameraSlowerThanItsNominalRateHolds) {
  Rig rig;
  rig.camera.nominal_period = kFrame / 1.5;
  rig.Build();
  EXPECT_EQ(rig.TickUntilRolloutEnds().reason, HoldReason::kCameraRate);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("about 30 fps"));
  EXPECT_TRUE(rig.buffer->Ids().empty());
}

// Roll-outs shorter than the window: the check uses a roll-out's steps as its window.
TEST(ControlLoopTest, TheRateWindowIsAtMostARollout) {
  Rig rig;
  rig.options.steps_per_rollout = 4;
  rig.camera.nominal_period = 2 * kFrame;
  rig.Build();
  EXPECT_EQ(rig.TickUntilRolloutEnds().reason, HoldReason::kCameraRate);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("over the last 4 control steps"));
}

// Within the tolerance (15 %), with jitter, the loop runs its roll-outs.
TEST(ControlLoopTest, CameraAFewPercentFastOrJitteryRunsOn) {
  Rig rig;
  rig.camera.nominal_period = kFrame * 1.1;  // delivers 10 % faster than it says
  rig.camera.jitter = [](int64_t k) { return absl::Milliseconds(k % 2 == 0 ? 3 : -3); };
  rig.Build();
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted) << i;
  }
  EXPECT_EQ(rig.loop->stats().holds[static_cast<int>(HoldReason::kCameraRate)], 0);
}

// A frame whose features are not finite (here the red rod's 510 levels times a scale of 1e308
// overflow) holds before the policy sees it (before, the roll-out ran and the learner refused
// it afterwards; a user saw it with --intensity_scale=1e40 on 640 x 480 frames).
TEST(ControlLoopTest, NonFiniteObservationHolds) {
  Rig rig(ObservationKind::kVision);
  rig.options.preprocessor.intensity_scale = 1e308;
  rig.Build();
  const ControlLoop::TickResult r = rig.TickUntilRolloutEnds();
  EXPECT_EQ(r.reason, HoldReason::kBadFrame);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("every value must be finite"));
  EXPECT_TRUE(rig.steps.empty());
  EXPECT_TRUE(rig.buffer->Ids().empty());
}

TEST(ControlLoopTest, UnusableFrameHolds) {
  Rig rig(ObservationKind::kVision);
  rig.Build();
  rig.MustTick();
  const int64_t bad = rig.steps[0].frame_sequence + 9;
  rig.camera.render = [bad](int64_t k) {
    return k == bad ? cv::Mat(60, 80, CV_8UC1, cv::Scalar(0)) : RodImage();
  };
  EXPECT_EQ(rig.TickUntilRolloutEnds().reason, HoldReason::kBadFrame);
  EXPECT_THAT(rig.loop->stats().last_hold_detail, HasSubstr("expected 8-bit BGR"));
  EXPECT_EQ(rig.OnlyBufferedRollout().steps(), 2);  // step 2's action had no next state
  EXPECT_EQ(rig.loop->stats().last_rollout_transitions, 2);
}

TEST(ControlLoopTest, RunStopsOnRequestKeepingThePartialRolloutAndParksTheRobot) {
  Rig rig;
  rig.Build();
  std::atomic<bool> stop{false};
  rig.after_step = [&](const StepRecord& s) {
    if (s.step == 12) stop = true;
  };
  EXPECT_TRUE(rig.loop->Run(&stop).ok());
  const Rollout kept = rig.OnlyBufferedRollout();
  EXPECT_EQ(kept.steps(), 12);
  // Step 12's action never got its next frame: 13 steps ran, 12 transitions are recorded, and the
  // loop's account of the roll-out (what the bridge prints) is the recorded one.
  EXPECT_EQ(rig.steps.size(), 13u);
  EXPECT_EQ(rig.loop->stats().last_rollout_transitions, 12);
  EXPECT_DOUBLE_EQ(rig.loop->stats().last_rollout_reward_sum, kept.rewards.sum());
  EXPECT_THAT(rig.robot.starts, ElementsAre(DefaultStartAngles()[0], DefaultStartAngles()[0]));
  EXPECT_TRUE(rig.robot.estops.empty());
  EXPECT_EQ(rig.loop->Tick().status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(ControlLoopTest, OfflineBufferSurvivesABridgeRestart) {
  const std::string dir = FreshDir("restart");
  std::vector<std::string> ids;
  {
    // The learner is down: roll-outs pile up on disk.
    Rig rig(ObservationKind::kJoints, dir);
    rig.Build();
    FakeUploader down;
    down.failure = absl::UnavailableError("connection refused");
    auto pump = UploadPump::Create(rig.buffer.get(), &down, &rig.clock, {});
    ASSERT_TRUE(pump.ok());
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(rig.TickUntilRolloutEnds().event, ControlLoop::Event::kRolloutCompleted);
      EXPECT_FALSE((*pump)->PumpOnce().ok());
    }
    ids = rig.buffer->Ids();
    EXPECT_THAT(ids, ElementsAre("test-run-000000", "test-run-000001", "test-run-000002"));
  }  // the bridge goes away
  auto buffer = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buffer.ok());
  EXPECT_EQ((*buffer)->Ids(), ids);
  for (const std::string& id : ids) {
    absl::StatusOr<Rollout> r = (*buffer)->Load(id);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->Validate(3, 1, 50).ok());
    EXPECT_EQ(r->steps(), 50);
  }
  // The learner is back: everything goes up, oldest first, and leaves the disk.
  FakeUploader up;
  ManualClock clock;
  auto pump = UploadPump::Create(buffer->get(), &up, &clock, {});
  ASSERT_TRUE(pump.ok());
  EXPECT_EQ(*(*pump)->PumpOnce(), 3);
  EXPECT_EQ(up.ids, ids);
  EXPECT_EQ((*buffer)->size(), 0);
}

}  // namespace
}  // namespace reps
