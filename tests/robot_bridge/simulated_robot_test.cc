#include "robot_bridge/simulated_robot.h"

#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/runtime/rng.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

std::unique_ptr<SimulatedRobot> MakeRobot(Clock* clock, SimulatedRobotOptions o = {}) {
  absl::StatusOr<std::unique_ptr<SimulatedRobot>> r = SimulatedRobot::Create(o, clock);
  EXPECT_TRUE(r.ok()) << r.status();
  return r.ok() ? *std::move(r) : nullptr;
}

// The interpolator against RobotPendulum driven by hand: a command ramps from the torque
// commanded at that instant to its target over `ramp`, then holds; physics follow the clock.
TEST(SimulatedRobotTest, CommandRampsFromTheCurrentCommandOverTheStepThenHolds) {
  ManualClock clock;
  std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock);
  absl::StatusOr<RobotPendulum> ref = RobotPendulum::Create();
  ASSERT_TRUE(ref.ok());
  ASSERT_TRUE(robot->SetState(-2.8, 0.0, 0.5).ok());
  ASSERT_TRUE(ref->SetState(-2.8, 0.0).ok());

  ASSERT_TRUE(robot->CommandTorque(2.0, absl::Milliseconds(100)).ok());
  clock.AdvanceBy(absl::Milliseconds(50));
  absl::StatusOr<JointState> read = robot->ReadJointState();  // integrates up to now
  ASSERT_TRUE(read.ok());
  EXPECT_EQ(read->position, robot->Peek().theta);
  EXPECT_NEAR(robot->Peek().commanded_torque, 1.25, 1e-12);  // half way from 0.5 to 2.0
  ASSERT_TRUE(ref->AdvanceRamp(0.5, 1.25, 0.05).ok());
  EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-12);
  EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-12);

  // A new command mid-ramp starts where the interpolator is, not at the old target.
  ASSERT_TRUE(robot->CommandTorque(-1.0, absl::Milliseconds(100)).ok());
  clock.AdvanceBy(absl::Milliseconds(150));
  ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
  ASSERT_TRUE(ref->AdvanceRamp(1.25, -1.0, 0.1).ok());
  ASSERT_TRUE(ref->Advance(-1.0, 0.05).ok());
  EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-12);
  EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-12);
  EXPECT_EQ(robot->Peek().commanded_torque, -1.0);
  EXPECT_EQ(robot->Peek().sim_time, clock.Now());

  // Time that does not pass moves nothing; a ramp of zero is a step.
  const double theta = robot->Peek().theta;
  ASSERT_TRUE(robot->CommandTorque(0.3, absl::ZeroDuration()).ok());
  EXPECT_EQ(robot->Peek().theta, theta);
  EXPECT_EQ(robot->Peek().commanded_torque, 0.3);
  EXPECT_THAT(robot->CommandTorque(NAN, absl::ZeroDuration()).message(), HasSubstr("torque is nan"));
}

// Process noise against RobotPendulum driven by hand with the same draws: N(0, sd^2) from the
// seed, one per disturbance_period, held in between. The robot is first integrated in pieces
// aligned with the periods, then in 70 ms pieces that straddle them.
TEST(SimulatedRobotTest, DisturbanceIsASeededTorqueHeldForEachPeriod) {
  SimulatedRobotOptions o;
  o.disturbance_std = 0.3;
  o.disturbance_seed = 7;
  ManualClock clock;
  std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock, o);
  absl::StatusOr<RobotPendulum> ref = RobotPendulum::Create();
  ASSERT_TRUE(ref.ok());
  ASSERT_TRUE(robot->SetState(-2.8, 0.0, 0.5).ok());
  ASSERT_TRUE(ref->SetState(-2.8, 0.0).ok());
  Rng draws(7);
  for (int period = 0; period < 6; ++period) {
    ASSERT_TRUE(ref->SetDisturbanceTorque(draws.Normal(0.0, 0.3)).ok());
    ASSERT_TRUE(ref->Advance(0.5, 0.1).ok());
    clock.AdvanceBy(absl::Milliseconds(40));
    ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
    clock.AdvanceBy(absl::Milliseconds(60));
    ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
    EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-9) << period;
    EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-9) << period;
  }
  for (int period = 0; period < 6; ++period) {
    ASSERT_TRUE(ref->SetDisturbanceTorque(draws.Normal(0.0, 0.3)).ok());
    ASSERT_TRUE(ref->Advance(0.5, 0.1).ok());
  }
  for (int ms : {70, 70, 70, 70, 70, 70, 70, 70, 40}) {
    clock.AdvanceBy(absl::Milliseconds(ms));
    ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
  }
  EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-9);
  EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-9);
  // Without the disturbance the same commands give another path.
  std::unique_ptr<SimulatedRobot> calm = MakeRobot(&clock);
  ASSERT_TRUE(calm->SetState(-2.8, 0.0, 0.5).ok());
  clock.AdvanceBy(absl::Milliseconds(1200));
  ASSERT_TRUE(calm->AdvanceTo(clock.Now()).ok());
  EXPECT_GT(std::abs(calm->Peek().theta - ref->theta()), 1e-4);
  // Reseeding mid-period restarts the draws there: a new one at once, held for a whole period.
  clock.AdvanceBy(absl::Milliseconds(50));
  ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
  robot->ReseedDisturbance(9);
  ASSERT_TRUE(ref->SetState(robot->Peek().theta, robot->Peek().theta_dot).ok());
  draws = Rng(9);
  ASSERT_TRUE(ref->SetDisturbanceTorque(draws.Normal(0.0, 0.3)).ok());
  ASSERT_TRUE(ref->Advance(0.5, 0.1).ok());
  ASSERT_TRUE(ref->SetDisturbanceTorque(draws.Normal(0.0, 0.3)).ok());
  ASSERT_TRUE(ref->Advance(0.5, 0.05).ok());
  clock.AdvanceBy(absl::Milliseconds(150));
  ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
  EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-9);
  EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-9);

  o.disturbance_std = -1;
  EXPECT_THAT(o.Validate().message(), HasSubstr("disturbance_std is -1 N m"));
  o.disturbance_std = 0.1;
  o.disturbance_period = absl::Microseconds(500);
  EXPECT_THAT(o.Validate().message(), HasSubstr("disturbance_period is 500us"));
  EXPECT_THAT(ref->SetDisturbanceTorque(NAN).message(), HasSubstr("must be finite, got nan"));
}

// In the servo loop (the offline environment's default) the path does not depend on how time is
// cut either: pieces that straddle the periods give the path of one long call, and the
// disturbance changes it.
TEST(SimulatedRobotTest, DisturbanceInTheServoLoopDoesNotDependOnHowTimeIsCut) {
  auto run = [](double sd, const std::vector<int>& pieces_ms) {
    SimulatedRobotOptions o;
    o.disturbance_std = sd;
    ManualClock clock;
    std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock, o);
    EXPECT_TRUE(robot->SetServoFeedback(*ServoFeedbackOptions()).ok());
    EXPECT_TRUE(robot->SetState(-2.8, 0.0, 0.5).ok());
    EXPECT_TRUE(robot->CommandTorque(1.5, absl::Milliseconds(100)).ok());
    for (int ms : pieces_ms) {
      clock.AdvanceBy(absl::Milliseconds(ms));
      EXPECT_TRUE(robot->AdvanceTo(clock.Now()).ok());
    }
    return std::pair{robot->Peek().theta, robot->Peek().theta_dot};
  };
  const auto whole = run(0.3, {600});
  const auto pieces = run(0.3, {70, 70, 70, 70, 70, 70, 70, 70, 40});
  EXPECT_NEAR(pieces.first, whole.first, 1e-9);
  EXPECT_NEAR(pieces.second, whole.second, 1e-9);
  EXPECT_GT(std::abs(run(0.0, {600}).first - whole.first), 1e-4);
}

// Near upright on its holding torque the rod stays put without process noise (Sec. 3.8's start:
// velocity and acceleration zero). A disturbance mostly below the gear's Coulomb friction
// (0.1 N m) barely moves it; one above it topples the rod, as it would a real one.
TEST(SimulatedRobotTest, AHeldRodNearUprightFallsOnlyWithADisturbanceAboveTheFriction) {
  for (double sd : {0.0, 0.02, 0.2}) {
    SimulatedRobotOptions o;
    o.disturbance_std = sd;
    ManualClock clock;
    std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock, o);
    absl::StatusOr<double> hold = robot->MoveToStart(0.2, clock.Now() + absl::Seconds(3));
    ASSERT_TRUE(hold.ok()) << hold.status();
    ASSERT_TRUE(robot->CommandTorque(*hold, absl::ZeroDuration()).ok());
    clock.AdvanceBy(absl::Seconds(5));
    ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
    const double moved = std::abs(robot->Peek().theta - 0.2);
    if (sd == 0.0) {
      EXPECT_LT(moved, 1e-6);
    } else if (sd < 0.1) {
      EXPECT_LT(moved, 0.02) << sd;
    } else {
      EXPECT_GT(moved, 0.3) << sd;
    }
  }
}

TEST(SimulatedRobotTest, MoveToStartTakesItsTimeAndLeavesTheRodAtRestUnderItsHoldingTorque) {
  ManualClock clock;
  std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock);
  ASSERT_TRUE(robot->SetState(-2.0, 1.0, 2.0).ok());
  const absl::Time t0 = clock.Now();
  const double angle = -kPi + 0.35;
  absl::StatusOr<double> hold = robot->MoveToStart(angle, t0 + absl::Seconds(3));
  ASSERT_TRUE(hold.ok()) << hold.status();
  EXPECT_EQ(clock.Now(), t0 + absl::Seconds(2));  // reset_duration, slept on the clock
  EXPECT_NEAR(*hold, -1.0 * 9.81 * 0.4 * std::sin(angle), 1e-12);  // -m g L/2 sin(angle)
  clock.AdvanceBy(absl::Seconds(3));
  absl::StatusOr<JointState> js = robot->ReadJointState();
  ASSERT_TRUE(js.ok());
  EXPECT_NEAR(js->position, angle, 1e-9);
  EXPECT_NEAR(js->velocity, 0.0, 1e-9);
  EXPECT_EQ(js->timestamp, clock.Now());

  EXPECT_EQ(robot->MoveToStart(angle, clock.Now() + absl::Seconds(1)).status().code(),
            absl::StatusCode::kDeadlineExceeded);
  EXPECT_THAT(robot->MoveToStart(2.0, absl::InfiniteFuture()).status().message(),
              HasSubstr("angle is 2"));
}

TEST(SimulatedRobotTest, DriveFaultsAndEmergencyStopsLatchUntilTheOperatorClearsThem) {
  ManualClock clock;
  std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock);
  // Leaning toward the stop at pi/2 past where 2.5 N m can hold it: it falls into the stop.
  ASSERT_TRUE(robot->SetState(1.0, 0.0, -2.5).ok());
  clock.AdvanceBy(absl::Seconds(2));
  absl::StatusOr<JointState> js = robot->ReadJointState();
  ASSERT_TRUE(js.ok());  // measurement still works on a stopped drive
  EXPECT_EQ(js->position, RobotPendulum::kUpperLimit);
  EXPECT_EQ(robot->Peek().fault, RobotPendulum::Fault::kJointLimit);
  EXPECT_EQ(robot->fault_count(), 1);
  EXPECT_THAT(robot->last_fault(), HasSubstr("joint_limit at theta = 1.5708"));
  absl::Status refused = robot->CommandTorque(0.0, absl::ZeroDuration());
  EXPECT_EQ(refused.code(), absl::StatusCode::kAborted);
  EXPECT_THAT(refused.message(), HasSubstr("drive fault latched: joint_limit"));
  EXPECT_EQ(robot->MoveToStart(-kPi, absl::InfiniteFuture()).status().code(),
            absl::StatusCode::kAborted);

  robot->ClearFaults();
  ASSERT_TRUE(robot->MoveToStart(-kPi, absl::InfiniteFuture()).ok());
  EXPECT_EQ(robot->Peek().fault, RobotPendulum::Fault::kNone);

  ASSERT_TRUE(robot->CommandTorque(2.5, absl::ZeroDuration()).ok());
  clock.AdvanceBy(absl::Milliseconds(300));
  robot->EmergencyStop("test stop");
  const double stopped_at = robot->Peek().theta;
  EXPECT_THAT(robot->CommandTorque(0.0, absl::ZeroDuration()).message(),
              HasSubstr("emergency-stopped (test stop)"));
  clock.AdvanceBy(absl::Seconds(1));
  EXPECT_EQ(robot->ReadJointState()->position, stopped_at);  // braked
  EXPECT_EQ(robot->fault_count(), 1);  // an emergency stop is not a drive fault
}

// SetServoFeedback: App. C runs in the simulated drive every millisecond with the drive's peak
// torque behind it. Where the drive alone (2.5 N m) lets the rod hit the stop or overspeed, the
// servo feedback catches it; in the free range the rod gets exactly the commanded torque.
TEST(SimulatedRobotTest, ServoFeedbackCatchesTheRodBeforeTheStopAndGovernsItsSpeed) {
  // {theta, theta_dot, command}: toward the stop at pi/2 past pi/4 at 2.5 rad/s, unpowered; and
  // falling from near upright toward hanging with the motor pushing the same way.
  const double cases[2][3] = {{1.0, 2.5, 0.0}, {-0.3, -2.0, -2.5}};
  const RobotPendulum::Fault without[2] = {RobotPendulum::Fault::kJointLimit,
                                           RobotPendulum::Fault::kVelocityLimit};
  for (int c = 0; c < 2; ++c) {
    for (bool servo : {false, true}) {
      SCOPED_TRACE(absl::StrCat("case ", c, servo ? " with" : " without", " servo feedback"));
      ManualClock clock;
      std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock);
      if (servo) {
        ASSERT_TRUE(robot->SetServoFeedback(*ServoFeedbackOptions()).ok());
      }
      ASSERT_TRUE(robot->SetState(cases[c][0], cases[c][1], cases[c][2]).ok());
      double max_theta = -10.0, max_speed = 0.0, last_theta = 0.0;
      for (int i = 0; i < 300; ++i) {  // 3 s
        clock.AdvanceBy(absl::Milliseconds(10));
        absl::StatusOr<JointState> js = robot->ReadJointState();
        ASSERT_TRUE(js.ok());
        max_theta = std::max(max_theta, js->position);
        max_speed = std::max(max_speed, std::abs(js->velocity));
        last_theta = js->position;
      }
      if (!servo) {
        EXPECT_EQ(robot->Peek().fault, without[c]);
        continue;
      }
      EXPECT_EQ(robot->fault_count(), 0) << robot->last_fault();
      EXPECT_LT(max_theta, RobotPendulum::kUpperLimit);
      EXPECT_LT(max_speed, 4.2);
      // The spring holds it off the stop (with no command the rod rests in the region, where
      // gravity pulls it toward the stop): at least 0.1 rad short of it.
      EXPECT_LT(max_theta, RobotPendulum::kUpperLimit - 0.1) << "last theta " << last_theta;
    }
  }

  // In the free range (no spring, no damper, far from the speed set-points) the servo applies
  // the command as it is: the same motion as the pendulum driven by hand.
  ManualClock clock;
  std::unique_ptr<SimulatedRobot> robot = MakeRobot(&clock);
  ASSERT_TRUE(robot->SetServoFeedback(*ServoFeedbackOptions()).ok());
  ASSERT_TRUE(robot->SetState(-2.5, 0.0, 2.5).ok());
  absl::StatusOr<RobotPendulum> ref = RobotPendulum::Create();
  ASSERT_TRUE(ref.ok());
  ASSERT_TRUE(ref->SetState(-2.5, 0.0).ok());
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(ref->Advance(2.5, 1e-3).ok());
  clock.AdvanceBy(absl::Milliseconds(200));
  ASSERT_TRUE(robot->AdvanceTo(clock.Now()).ok());
  EXPECT_NEAR(robot->Peek().theta, ref->theta(), 1e-12);
  EXPECT_NEAR(robot->Peek().theta_dot, ref->theta_dot(), 1e-12);

  // Only +-command_limit may be commanded: at -1.83 rad holding needs 3.79 N m, so the move
  // hands over 2.5 N m and the rod starts to fall.
  absl::StatusOr<double> hold = robot->MoveToStart(-1.83, absl::InfiniteFuture());
  ASSERT_TRUE(hold.ok()) << hold.status();
  EXPECT_EQ(*hold, 2.5);
  EXPECT_EQ(robot->Peek().commanded_torque, 2.5);
  clock.AdvanceBy(absl::Milliseconds(500));
  EXPECT_LT(robot->ReadJointState()->position, -1.9);
  EXPECT_NEAR(*robot->MoveToStart(-kPi + 0.3, absl::InfiniteFuture()),
              -9.81 * 0.4 * std::sin(-kPi + 0.3), 1e-12);  // 1.16 N m: held as before

  EXPECT_THAT(robot->SetServoFeedback(SafetyFeedbackOptions{}).message(),
              HasSubstr("in_servo_loop is false"));
  SafetyFeedbackOptions unbounded = *ServoFeedbackOptions();
  unbounded.max_abs_torque = std::numeric_limits<double>::infinity();
  EXPECT_THAT(robot->SetServoFeedback(unbounded).message(), HasSubstr("finite peak torque"));
  unbounded = *ServoFeedbackOptions();
  unbounded.servo_period = 0.0;
  EXPECT_THAT(robot->SetServoFeedback(unbounded).message(), HasSubstr("servo_period is 0"));
}

}  // namespace
}  // namespace reps
