#include "sim/robot_pendulum.h"

#include <cmath>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using Fault = RobotPendulum::Fault;

RobotPendulum MakeRobot(RobotPendulumOptions options = {}) {
  auto robot = RobotPendulum::Create(options);
  EXPECT_TRUE(robot.ok()) << robot.status();
  return *std::move(robot);
}

// Angle (clockwise from image-up, as theta) of the red pixels' centroid about the pivot, and
// its distance; red = R well above the mean of B and G.
struct RedMass {
  double angle = 0.0;
  double distance = 0.0;
  int pixels = 0;
};

RedMass FindRedMass(const cv::Mat& frame, double pivot_x, double pivot_y) {
  double sx = 0.0, sy = 0.0;
  int n = 0;
  for (int r = 0; r < frame.rows; ++r) {
    for (int c = 0; c < frame.cols; ++c) {
      const cv::Vec3b p = frame.at<cv::Vec3b>(r, c);
      if (p[2] - 0.5 * (p[0] + p[1]) > 60.0) {
        sx += c;
        sy += r;
        ++n;
      }
    }
  }
  RedMass m;
  m.pixels = n;
  if (n == 0) return m;
  const double dx = sx / n - pivot_x;
  const double dy = sy / n - pivot_y;
  m.angle = std::atan2(dx, -dy);  // image y points down; clockwise from up is positive
  m.distance = std::hypot(dx, dy);
  return m;
}

double AngleDifference(double a, double b) { return std::remainder(a - b, 2.0 * M_PI); }

TEST(RobotPendulumTest, RenderedRedMassRotatesClockwiseWithTheta) {
  RobotPendulum robot = MakeRobot();
  Rng rng(1);
  const RobotPendulumOptions& o = robot.options();
  for (double theta :
       {-1.5 * M_PI + 0.05, -M_PI, -2.3, -M_PI / 2, -0.3, 0.0, 0.4, 1.2, 0.5 * M_PI - 0.05}) {
    ASSERT_TRUE(robot.SetState(theta, 0.0).ok());
    const cv::Mat frame = robot.RenderFrame(rng);
    const RedMass m = FindRedMass(frame, o.pivot_x, o.pivot_y);
    ASSERT_GT(m.pixels, 1000) << theta;
    EXPECT_LT(std::abs(AngleDifference(m.angle, theta)), 2.0 * M_PI / 180.0) << theta;
    // The rod runs from the pivot 200 px out; the hub covers its first 10 px.
    EXPECT_NEAR(m.distance, 105.0, 5.0) << theta;
  }
  // Spot check of the convention: theta = pi/2 - small points right, hanging points down.
  ASSERT_TRUE(robot.SetState(-M_PI, 0.0).ok());
  EXPECT_NEAR(robot.TipPixel().x, o.pivot_x, 1e-9);
  EXPECT_NEAR(robot.TipPixel().y, o.pivot_y + 200.0, 1e-9);
  ASSERT_TRUE(robot.SetState(1.5, 0.0).ok());
  EXPECT_GT(robot.TipPixel().x, o.pivot_x + 190.0);
}

TEST(RobotPendulumTest, FrameIs640x480BgrOnNoisyNeutralGrey) {
  RobotPendulum robot = MakeRobot();
  Rng a(2), b(2), c(3);
  const cv::Mat f1 = robot.RenderFrame(a);
  const cv::Mat f2 = robot.RenderFrame(b);
  const cv::Mat f3 = robot.RenderFrame(c);
  EXPECT_EQ(f1.cols, 640);
  EXPECT_EQ(f1.rows, 480);
  EXPECT_EQ(f1.type(), CV_8UC3);
  EXPECT_EQ(cv::norm(f1, f2, cv::NORM_L1), 0.0);  // same seed, same frame
  EXPECT_GT(cv::norm(f1, f3, cv::NORM_L1), 0.0);  // the noise is drawn from the Rng
  // A background patch away from the rod (top-left): mean 128 per channel, noise std ~4.
  const cv::Mat patch = f1(cv::Rect(0, 0, 100, 100));
  cv::Scalar mean, stddev;
  cv::meanStdDev(patch, mean, stddev);
  for (int ch = 0; ch < 3; ++ch) {
    EXPECT_NEAR(mean[ch], 128.0, 0.2);
    EXPECT_NEAR(stddev[ch], 4.0, 0.2);
  }
  RobotPendulumOptions quiet;
  quiet.noise_std = 0.0;
  RobotPendulum clean = MakeRobot(quiet);
  const cv::Mat f4 = clean.RenderFrame(a);
  EXPECT_EQ(f4.at<cv::Vec3b>(10, 10), cv::Vec3b(128, 128, 128));
}

// Without friction a constant torque u stalls below 0.7246 m g L/2 = 2.84 N m (see the header);
// the drive saturates at 2.5 N m, so asking for more changes nothing.
TEST(RobotPendulumTest, SaturatedTorqueFromHangingNeverReachesUpright) {
  for (double requested : {2.5, 100.0}) {
    RobotPendulumOptions o;
    o.viscous_friction = 0.0;
    o.coulomb_friction = 0.0;  // the most favourable case
    RobotPendulum robot = MakeRobot(o);
    ASSERT_TRUE(robot.Reset(RobotPendulum::kHanging).ok());
    double closest = M_PI;
    for (int t = 0; t < 200; ++t) {  // 20 s at 10 Hz
      ASSERT_TRUE(robot.Advance(requested, 0.1).ok());
      closest = std::min(closest, std::abs(robot.theta()));
    }
    EXPECT_EQ(robot.fault(), Fault::kNone);
    EXPECT_EQ(robot.applied_torque(), 2.5);
    EXPECT_GT(closest, 1.0) << "requested " << requested;
  }
  EXPECT_LT(RobotPendulumOptions().torque_limit, 0.7246 * MakeRobot().gravity_torque());
}

// The counterpart: within the same torque bound and without ever exceeding the 4.2 rad/s
// limit, pumping energy (with a speed guard) does swing the rod up, so the task is feasible.
TEST(RobotPendulumTest, VelocityGuardedPumpingReachesUprightWithinTheLimits) {
  RobotPendulum robot = MakeRobot();
  ASSERT_TRUE(robot.Reset(RobotPendulum::kHanging).ok());
  const double c = robot.gravity_torque();
  const double tmax = robot.options().torque_limit;
  double closest = M_PI, fastest = 0.0;
  for (int t = 0; t < 2000 && closest > 0.3; ++t) {  // 100 Hz for up to 20 s
    const double th = robot.theta(), w = robot.theta_dot();
    const double energy = 0.5 * robot.inertia() * w * w + c * std::cos(th);
    double torque;
    if (std::abs(w) > 3.6) {
      torque = -c * std::sin(th) - 20.0 * (std::abs(w) - 3.6) * (w > 0 ? 1.0 : -1.0);
    } else if (th < RobotPendulum::kLowerLimit + 0.5 && w < 0.0) {
      torque = tmax;  // brake before the stop
    } else {
      torque = (energy < c ? tmax : -tmax) * (w >= 0.0 ? 1.0 : -1.0);
    }
    ASSERT_TRUE(robot.Advance(torque, 0.01).ok());
    ASSERT_EQ(robot.fault(), Fault::kNone) << "t = " << t;
    closest = std::min(closest, std::abs(robot.theta()));
    fastest = std::max(fastest, std::abs(robot.theta_dot()));
  }
  EXPECT_LT(closest, 0.3);
  EXPECT_LE(fastest, 4.2);
}

TEST(RobotPendulumTest, FallingIntoTheStopFaultsAndHoldsAtTheLimit) {
  RobotPendulum robot = MakeRobot();
  ASSERT_TRUE(robot.Reset(1.0).ok());  // leaning right: gravity pulls it into the stop at pi/2
  for (int t = 0; t < 30 && robot.fault() == Fault::kNone; ++t) {
    ASSERT_TRUE(robot.Advance(0.0, 0.05).ok());
  }
  EXPECT_EQ(robot.fault(), Fault::kJointLimit);
  EXPECT_EQ(robot.theta(), RobotPendulum::kUpperLimit);
  EXPECT_EQ(robot.theta_dot(), 0.0);
  // Braked: torque commands are ignored until the fault is cleared.
  ASSERT_TRUE(robot.Advance(-2.5, 0.5).ok());
  EXPECT_EQ(robot.theta(), RobotPendulum::kUpperLimit);
  EXPECT_EQ(robot.applied_torque(), 0.0);
  ASSERT_TRUE(robot.Reset(0.5).ok());
  EXPECT_EQ(robot.fault(), Fault::kNone);
  ASSERT_TRUE(robot.Advance(-2.5, 0.1).ok());
  EXPECT_LT(robot.theta(), 0.5);
}

TEST(RobotPendulumTest, SwingingIntoTheStopFromBelowFaultsAtMinusThreeHalvesPi) {
  RobotPendulum robot = MakeRobot();
  ASSERT_TRUE(robot.SetState(RobotPendulum::kLowerLimit + 0.2, -3.0).ok());
  ASSERT_TRUE(robot.Advance(0.0, 0.5).ok());
  EXPECT_EQ(robot.fault(), Fault::kJointLimit);
  EXPECT_EQ(robot.theta(), RobotPendulum::kLowerLimit);
  EXPECT_EQ(FaultName(robot.fault()), "joint_limit");
}

// Falling freely from upright would pass the bottom at sqrt(4 c / I) = 6.2 rad/s.
TEST(RobotPendulumTest, ExceedingTheVelocityLimitFaultsAndBrakes) {
  RobotPendulum robot = MakeRobot();
  ASSERT_TRUE(
      robot.Reset(-0.05).ok());  // leaning left: falls counter-clockwise, away from the stop
  double fastest = 0.0;
  for (int t = 0; t < 500 && robot.fault() == Fault::kNone; ++t) {
    ASSERT_TRUE(robot.Advance(0.0, 0.01).ok());
    fastest = std::max(fastest, std::abs(robot.theta_dot()));
  }
  EXPECT_EQ(robot.fault(), Fault::kVelocityLimit);
  EXPECT_EQ(FaultName(robot.fault()), "velocity_limit");
  EXPECT_EQ(robot.theta_dot(), 0.0);
  EXPECT_LE(fastest, 4.2);
  EXPECT_GT(robot.theta(), RobotPendulum::kHanging);  // stopped on the way down
  const double held = robot.theta();
  ASSERT_TRUE(robot.Advance(1.0, 1.0).ok());
  EXPECT_EQ(robot.theta(), held);
}

TEST(RobotPendulumTest, HangingPeriodMatchesTheDocumentedInertia) {
  RobotPendulumOptions o;
  o.viscous_friction = 0.0;
  o.coulomb_friction = 0.0;
  RobotPendulum robot = MakeRobot(o);
  ASSERT_TRUE(robot.SetState(RobotPendulum::kHanging + 0.01, 0.0).ok());
  // Small oscillations: omega^2 = (m g L/2) / (m L^2/3 + I_drive) = 3.924 / 0.41333.
  const double expected = 2.0 * M_PI / std::sqrt(3.924 / (0.8 * 0.8 / 3.0 + 0.2));
  std::vector<double> crossings;
  double prev = robot.theta() - RobotPendulum::kHanging;
  for (int t = 1; t <= 1000; ++t) {
    ASSERT_TRUE(robot.Advance(0.0, 0.01).ok());
    const double x = robot.theta() - RobotPendulum::kHanging;
    if (prev < 0.0 && x >= 0.0) crossings.push_back(0.01 * (t - 1 + prev / (prev - x)));
    prev = x;
  }
  ASSERT_GE(crossings.size(), 4u);
  const double measured = (crossings.back() - crossings.front()) / (crossings.size() - 1);
  EXPECT_NEAR(measured, expected, 1e-3 * expected);
  EXPECT_NEAR(expected, 2.04, 0.01);
}

TEST(RobotPendulumTest, RampedTorqueIsAppliedAsItsSaturatedMean) {
  RobotPendulum robot = MakeRobot();
  ASSERT_TRUE(robot.Reset(RobotPendulum::kHanging).ok());
  ASSERT_TRUE(robot.AdvanceRamp(0.0, 2.0, 0.1).ok());
  EXPECT_NEAR(robot.applied_torque(), 1.0, 1e-12);
  ASSERT_TRUE(robot.Reset(RobotPendulum::kHanging).ok());
  // 0 -> 10 N m over 1 s saturates at 2.5 after 0.25 s: mean 0.3125 + 1.875.
  ASSERT_TRUE(robot.AdvanceRamp(0.0, 10.0, 1.0).ok());
  EXPECT_NEAR(robot.applied_torque(), 2.1875, 1e-3);
  EXPECT_NEAR(robot.time(), 0.1 + 1.0, 1e-12);
}

TEST(RobotPendulumTest, StepDurationChangesTheOutcome) {
  RobotPendulum a = MakeRobot(), b = MakeRobot();
  ASSERT_TRUE(a.Reset(-2.0).ok());
  ASSERT_TRUE(b.Reset(-2.0).ok());
  ASSERT_TRUE(a.Advance(1.0, 0.1).ok());
  ASSERT_TRUE(b.Advance(1.0, 0.11).ok());
  EXPECT_NE(a.theta(), b.theta());
}

TEST(RobotPendulumTest, RejectsBadArgumentsNamingThem) {
  RobotPendulum robot = MakeRobot();
  EXPECT_THAT(robot.Advance(NAN, 0.1).message(), HasSubstr("torque"));
  EXPECT_THAT(robot.Advance(1.0, -0.1).message(), HasSubstr("duration"));
  EXPECT_THAT(robot.SetState(2.0, 0.0).message(), HasSubstr("theta"));
  EXPECT_THAT(robot.SetState(0.0, 5.0).message(), HasSubstr("theta_dot"));
  RobotPendulumOptions o;
  o.torque_limit = 0.0;
  EXPECT_THAT(RobotPendulum::Create(o).status().message(), HasSubstr("torque_limit"));
  o = {};
  o.pivot_x = 700.0;
  EXPECT_THAT(RobotPendulum::Create(o).status().message(), HasSubstr("pivot"));
}

TEST(RobotPendulumTest, RewardMatchesSection38) {
  EXPECT_DOUBLE_EQ(RobotReward(0.0, 0.0), 1.0);
  EXPECT_NEAR(RobotReward(0.25, 0.0), std::exp(-0.140625), 1e-15);  // the penalty starts here
  // theta = 1, a = 2: exp(-2.25) - 2 * 0.75 - 0.0005 * 4.
  EXPECT_NEAR(RobotReward(1.0, 2.0), 0.105399 - 1.5 - 0.002, 1e-6);
  EXPECT_NEAR(RobotReward(-0.5, -1.0), std::exp(-0.5625) - 0.0005, 1e-15);
  EXPECT_NEAR(RobotReward(-M_PI, 0.0), 0.0, 1e-9);  // hanging earns nothing
}

}  // namespace
}  // namespace reps
