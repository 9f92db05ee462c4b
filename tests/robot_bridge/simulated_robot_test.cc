#include "robot_bridge/simulated_robot.h"

#include <cmath>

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

}  // namespace
}  // namespace reps
