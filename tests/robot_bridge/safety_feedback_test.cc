#include "robot_bridge/safety_feedback.h"

#include <cmath>
#include <limits>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
constexpr double kTol = 1e-12;
// Hand-computed: -5/4 pi = -3.92699081698724, 1/4 pi = 0.785398163397448.
// At theta = -4.0 the depth past the lower threshold is 0.07300918301276;
// at theta = 1.0 the depth past the upper threshold is 0.214601836602552.

SafetyFeedbackOptions Published() {
  SafetyFeedbackOptions o;
  o.damper_mode = DamperMode::kAsPublished;
  return o;
}

TEST(SafetyFeedbackOptionsTest, DefaultsAreThePapersValues) {
  const SafetyFeedbackOptions o;
  EXPECT_DOUBLE_EQ(o.lower_threshold, -5.0 / 4.0 * kPi);
  EXPECT_DOUBLE_EQ(o.upper_threshold, 1.0 / 4.0 * kPi);
  EXPECT_EQ(o.spring_gain, 15.0);
  EXPECT_EQ(o.damper_gain, 0.3);
  EXPECT_EQ(o.bound_rate, 0.05);
  EXPECT_EQ(o.velocity_gain, 20.0);
  EXPECT_EQ(o.max_velocity, 3.85);
  EXPECT_EQ(o.min_velocity, -3.7);
  EXPECT_EQ(o.gravity_gain, 4.5);
  EXPECT_TRUE(std::isinf(o.max_abs_torque));
  EXPECT_TRUE(o.Validate().ok());
}

TEST(SafetyFeedbackOptionsTest, RejectsBadValuesNamingTheField) {
  SafetyFeedbackOptions o;
  o.lower_threshold = 1.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("lower_threshold (1)"));
  o = {};
  o.spring_gain = -1.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("spring_gain is -1"));
  o = {};
  o.bound_rate = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("bound_rate"));
  o = {};
  o.min_velocity = 5.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("min_velocity (5)"));
  o = {};
  o.damper_gain = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(o.Validate().message(), HasSubstr("damper_gain"));
  o = {};
  o.max_abs_torque = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("max_abs_torque"));
  EXPECT_FALSE(SafetyFeedback::Create(o).ok());
}

TEST(SpringTorqueTest, ZeroBetweenTheThresholdsIncludingTheBoundaries) {
  const SafetyFeedbackOptions o;
  EXPECT_EQ(SpringTorque(o, -kPi), 0.0);
  EXPECT_EQ(SpringTorque(o, 0.0), 0.0);
  EXPECT_EQ(SpringTorque(o, o.lower_threshold), 0.0);
  EXPECT_EQ(SpringTorque(o, o.upper_threshold), 0.0);
}

TEST(SpringTorqueTest, PushesUpBelowTheLowerThreshold) {
  // 15 * (-5/4 pi - (-4)) = 15 * 0.07300918301276
  EXPECT_NEAR(SpringTorque({}, -4.0), 1.0951377451914, kTol);
}

TEST(SpringTorqueTest, PushesDownAboveTheUpperThreshold) {
  // 15 * (1/4 pi - 1) = -15 * 0.214601836602552
  EXPECT_NEAR(SpringTorque({}, 1.0), -3.21902754903828, kTol);
}

TEST(DamperTorqueTest, ZeroBetweenTheThresholdsWhateverTheVelocity) {
  for (const SafetyFeedbackOptions& o : {SafetyFeedbackOptions{}, Published()}) {
    EXPECT_EQ(DamperTorque(o, -1.0, 3.0), 0.0);
    EXPECT_EQ(DamperTorque(o, -1.0, -3.0), 0.0);
    EXPECT_EQ(DamperTorque(o, o.upper_threshold, 3.0), 0.0);
  }
}

TEST(DamperTorqueTest, DefaultOpposesMotionIntoTheLowerLimit) {
  const SafetyFeedbackOptions o;
  // Moving down (toward -3/2 pi) at 2 rad/s, 0.073 rad deep: +0.3 * 0.07300918301276 * 2.
  EXPECT_NEAR(DamperTorque(o, -4.0, -2.0), 0.043805509807656, kTol);
  EXPECT_EQ(DamperTorque(o, -4.0, 2.0), 0.0);  // leaving: spring only
}

TEST(DamperTorqueTest, DefaultOpposesMotionIntoTheUpperLimit) {
  const SafetyFeedbackOptions o;
  // Moving up (toward 1/2 pi) at 2 rad/s, 0.2146 rad deep: -0.3 * 0.214601836602552 * 2.
  EXPECT_NEAR(DamperTorque(o, 1.0, 2.0), -0.128761101961531, kTol);
  EXPECT_EQ(DamperTorque(o, 1.0, -2.0), 0.0);
}

TEST(DamperTorqueTest, DefaultDamperAlwaysHasTheSpringsSignAndOpposesVelocity) {
  const SafetyFeedbackOptions o;
  for (double theta : {-4.5, -4.2, -4.0, 0.9, 1.2, 1.5}) {
    for (double v : {-4.0, -1.0, -0.1, 0.1, 1.0, 4.0}) {
      const double d = DamperTorque(o, theta, v);
      EXPECT_GE(d * SpringTorque(o, theta), 0.0) << theta << " " << v;
      EXPECT_LE(d * v, 0.0) << theta << " " << v;  // never adds kinetic energy
    }
  }
}

TEST(DamperTorqueTest, AsPublishedLowerBranch) {
  const SafetyFeedbackOptions o = Published();
  // 0.3 (-5/4 pi - theta) theta_dot for theta < -5/4 pi and theta_dot > 0.
  EXPECT_NEAR(DamperTorque(o, -4.0, 2.0), 0.043805509807656, kTol);
  EXPECT_EQ(DamperTorque(o, -4.0, -2.0), 0.0);
}

TEST(DamperTorqueTest, AsPublishedUpperBranch) {
  const SafetyFeedbackOptions o = Published();
  // 0.3 (1/4 pi - theta) theta_dot for theta > 1/4 pi and theta_dot < 0.
  EXPECT_NEAR(DamperTorque(o, 1.0, -2.0), 0.128761101961531, kTol);
  EXPECT_EQ(DamperTorque(o, 1.0, 2.0), 0.0);
}

TEST(DamperTorqueTest, AsPublishedBranchesDisagreeOnEnergy) {
  // Documents the reading in safety_feedback.h: the printed lower branch pushes along the
  // velocity (power > 0), the printed upper branch against it (power < 0).
  const SafetyFeedbackOptions o = Published();
  EXPECT_GT(DamperTorque(o, -4.0, 2.0) * 2.0, 0.0);
  EXPECT_LT(DamperTorque(o, 1.0, -2.0) * -2.0, 0.0);
}

TEST(VelocityBoundsTest, HandComputed) {
  const SafetyFeedbackOptions o;
  EXPECT_NEAR(VelocityUpperBound(o, 0.0, 0.0), 81.5, kTol);    // 20 * 3.85 + 4.5
  EXPECT_NEAR(VelocityLowerBound(o, 0.0, 0.0), -69.5, kTol);   // 20 * -3.7 + 4.5
  EXPECT_NEAR(VelocityUpperBound(o, -kPi, 3.0), 12.5, kTol);   // 20 * 0.85 - 4.5
  EXPECT_NEAR(VelocityLowerBound(o, -kPi, 3.0), -138.5, kTol); // 20 * -6.7 - 4.5
  EXPECT_NEAR(VelocityUpperBound(o, -kPi / 2, 3.85), 0.0, 1e-9);
}

TEST(SafetyFeedbackTest, FirstStepAfterResetUsesTheVelocityBoundsAlone) {
  auto fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  const FeedbackTerms f = fb->Apply(0.0, 1.0, -kPi, 3.0);
  EXPECT_NEAR(f.tau_max, 12.5, kTol);
  EXPECT_NEAR(f.tau_min, -138.5, kTol);
  EXPECT_EQ(f.spring, 0.0);
  EXPECT_EQ(f.damper, 0.0);
  EXPECT_NEAR(f.applied, 1.0, kTol);
  EXPECT_FALSE(f.limited);
}

TEST(SafetyFeedbackTest, BoundsRelaxByOnlyTheRatePerStepButTightenAtOnce) {
  auto fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  fb->Apply(0.0, 0.0, -kPi, 3.0);  // tau_max 12.5, tau_min -138.5
  FeedbackTerms f = fb->Apply(0.0, 0.0, -kPi, 0.0);
  // Velocity bounds now 72.5 and -78.5: the max may only grow by 0.05, the min tightens at once.
  EXPECT_NEAR(f.tau_max, 12.55, kTol);
  EXPECT_NEAR(f.tau_min, -78.5, kTol);
  f = fb->Apply(0.0, 0.0, -kPi, 0.0);
  EXPECT_NEAR(f.tau_max, 12.60, kTol);
  EXPECT_NEAR(f.tau_min, -78.5, kTol);
  fb->Reset();
  f = fb->Apply(0.0, 0.0, -kPi, 0.0);
  EXPECT_NEAR(f.tau_max, 72.5, kTol);
}

TEST(SafetyFeedbackTest, ClampsTheRequestedTorqueToTheBounds) {
  auto fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  const FeedbackTerms f = fb->Apply(12.0, 1.0, -kPi, 3.0);  // requested 13 > tau_max 12.5
  EXPECT_NEAR(f.requested, 13.0, kTol);
  EXPECT_NEAR(f.applied, 12.5, kTol);
  EXPECT_TRUE(f.limited);
  auto fb2 = SafetyFeedback::Create({});
  const FeedbackTerms g = fb2->Apply(-140.0, 0.0, -kPi, 3.0);  // below tau_min -138.5
  EXPECT_NEAR(g.applied, -138.5, kTol);
}

TEST(SafetyFeedbackTest, AddsSpringAndDamperToPreviousTorquePlusIncrement) {
  auto fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  const FeedbackTerms f = fb->Apply(0.5, 0.2, -4.0, -2.0);
  EXPECT_NEAR(f.spring, 1.0951377451914, kTol);
  EXPECT_NEAR(f.damper, 0.043805509807656, kTol);
  EXPECT_NEAR(f.applied, 0.5 + 0.2 + 1.0951377451914 + 0.043805509807656, kTol);
  EXPECT_FALSE(f.limited);
}

TEST(SafetyFeedbackTest, CrossedBoundsResolveToTauMinAsPrinted) {
  auto fb = SafetyFeedback::Create({});
  ASSERT_TRUE(fb.ok());
  fb->Apply(0.0, 0.0, 0.0, 10.0);  // tau_max = -118.5
  const FeedbackTerms f = fb->Apply(0.0, 0.0, 0.0, -10.0);
  EXPECT_NEAR(f.tau_max, -118.45, kTol);
  EXPECT_NEAR(f.tau_min, 130.5, kTol);
  EXPECT_TRUE(f.bounds_crossed);
  EXPECT_NEAR(f.applied, 130.5, kTol);
}

TEST(SafetyFeedbackTest, OptionalMotorLimitAppliesLast) {
  SafetyFeedbackOptions o;
  o.max_abs_torque = 2.0;
  auto fb = SafetyFeedback::Create(o);
  ASSERT_TRUE(fb.ok());
  EXPECT_NEAR(fb->Apply(12.0, 1.0, -kPi, 3.0).applied, 2.0, kTol);
  EXPECT_NEAR(fb->Apply(-12.0, -1.0, -kPi, 0.0).applied, -2.0, kTol);
}

// gravity_phase shifts the bounds' 4.5 cos(theta) term; pi/2 makes it -4.5 sin(theta).
TEST(SafetyFeedbackTest, GravityPhaseAndThePresets) {
  SafetyFeedbackOptions o;
  o.gravity_phase = kPi / 2;
  // theta = -pi/2 (horizontal, left), theta_dot = 1: 20 (3.85 - 1) + 4.5 = 61.5 and
  // 20 (-3.7 - 1) + 4.5 = -89.5 (the printed cos term would add 0 here).
  EXPECT_NEAR(VelocityUpperBound(o, -kPi / 2, 1.0), 61.5, kTol);
  EXPECT_NEAR(VelocityLowerBound(o, -kPi / 2, 1.0), -89.5, kTol);
  EXPECT_NEAR(VelocityUpperBound(SafetyFeedbackOptions{}, -kPi / 2, 1.0), 57.0, kTol);

  absl::StatusOr<SafetyFeedbackOptions> paper = FeedbackPreset("paper");
  ASSERT_TRUE(paper.ok());
  EXPECT_EQ(paper->bound_rate, 0.05);
  EXPECT_EQ(paper->gravity_phase, 0.0);
  absl::StatusOr<SafetyFeedbackOptions> tuned = FeedbackPreset("sim-tuned");
  ASSERT_TRUE(tuned.ok());
  EXPECT_TRUE(tuned->Validate().ok());
  EXPECT_EQ(tuned->max_abs_torque, 2.5);
  EXPECT_EQ(tuned->bound_rate, 1.0);
  EXPECT_EQ(tuned->max_velocity, 2.0);
  EXPECT_EQ(tuned->min_velocity, -2.0);
  EXPECT_EQ(tuned->spring_gain, 15.0);  // the rest stays the paper's
  EXPECT_EQ(tuned->upper_threshold, paper->upper_threshold);
  // With the tuned bounds at theta = -pi/2, theta_dot = 1: 20 (2 - 1) + 4.5 = 24.5.
  EXPECT_NEAR(VelocityUpperBound(*tuned, -kPi / 2, 1.0), 24.5, kTol);
}

// The servo placement (in_servo_loop): the bridge's Apply only accumulates the increments into
// the command, within +-command_limit; App. C itself runs in ServoTick on that command.
TEST(SafetyFeedbackTest, InTheServoLoopTheBridgeOnlyAccumulatesTheCommand) {
  auto fb = SafetyFeedback::Create(*ServoFeedbackOptions());
  ASSERT_TRUE(fb.ok()) << fb.status();
  // Deep in the lower region, moving into it: no spring, no damper from the bridge.
  FeedbackTerms f = fb->Apply(2.0, 1.0, -4.0, -1.0);
  EXPECT_EQ(f.requested, 3.0);
  EXPECT_EQ(f.applied, 2.5);
  EXPECT_TRUE(f.limited);
  EXPECT_EQ(f.spring, 0.0);
  EXPECT_EQ(f.damper, 0.0);
  EXPECT_EQ(f.tau_max, 2.5);
  EXPECT_EQ(f.tau_min, -2.5);
  f = fb->Apply(-1.0, 0.3, 1.2, 4.0);
  EXPECT_NEAR(f.applied, -0.7, kTol);
  EXPECT_FALSE(f.limited);
  EXPECT_EQ(fb->Apply(-2.4, -0.5, -kPi, 0.0).applied, -2.5);
}

// ServoTick is App. C on the command, term by term: hand values at theta = 1.2 (0.4146 rad past
// pi/4), theta_dot = 1 toward the stop, command 0, the first tick after Reset():
//   spring 15 (pi/4 - 1.2) = -6.21902754903828, damper -0.3 * 0.41460183660255 * 1
//   = -0.12438055098077, tau_max = 20 (s - 1) + 4.5 cos 1.2 with s the braking envelope's
//   set-point there (below App. C's 3.85 this close to the stop), tau_min = 20 (-3.7 - 1) +
//   4.5 cos 1.2 = -92.36939426..., applied = spring + damper (inside the bounds and the 20 N m
//   peak). Then against the per-step Apply(command, 0) over a trajectory through every region
//   (the same formula with tau_prev + u = command).
TEST(SafetyFeedbackTest, ServoTickIsAppendixCOnTheCommand) {
  auto servo = SafetyFeedback::Create(*ServoFeedbackOptions());
  ASSERT_TRUE(servo.ok());
  FeedbackTerms f = servo->ServoTick(0.0, 1.2, 1.0);
  EXPECT_NEAR(f.spring, 15.0 * (kPi / 4 - 1.2), kTol);
  EXPECT_NEAR(f.damper, -0.3 * (1.2 - kPi / 4) * 1.0, kTol);
  EXPECT_LT(f.upper_set_point, 3.85);
  EXPECT_GT(f.upper_set_point, 1.0);
  EXPECT_NEAR(f.tau_max, 20.0 * (f.upper_set_point - 1.0) + 4.5 * std::cos(1.2), kTol);
  EXPECT_NEAR(f.tau_min, 20.0 * -4.7 + 4.5 * std::cos(1.2), kTol);
  EXPECT_NEAR(f.applied, -6.21902754903828 - 0.12438055098077, 1e-11);
  // Beyond the drive's peak the applied torque saturates there (max_abs_torque = 20): upright
  // at 6 rad/s the velocity bound asks for 20 (3.85 - 6) + 4.5 = -38.5 N m.
  servo->Reset();
  f = servo->ServoTick(0.0, 0.0, 6.0);
  EXPECT_NEAR(f.tau_max, -38.5, kTol);
  EXPECT_EQ(f.applied, -kServoDrivePeakTorque);

  SafetyFeedbackOptions step_options = *ServoFeedbackOptions();
  step_options.in_servo_loop = false;
  auto reference = SafetyFeedback::Create(step_options);
  ASSERT_TRUE(reference.ok());
  servo->Reset();
  for (int i = 0; i < 40; ++i) {
    const double theta = -4.5 + 0.15 * i;  // -4.5 ... 1.35: lower region, free range, upper
    const double theta_dot = 4.0 * std::sin(0.7 * i);
    const double command = 2.5 * std::cos(0.3 * i);
    const FeedbackTerms a = servo->ServoTick(command, theta, theta_dot);
    const FeedbackTerms b = reference->Apply(command, 0.0, theta, theta_dot);
    EXPECT_EQ(a.applied, b.applied) << i;
    EXPECT_EQ(a.tau_max, b.tau_max) << i;
    EXPECT_EQ(a.tau_min, b.tau_min) << i;
    EXPECT_EQ(a.spring, b.spring) << i;
    EXPECT_EQ(a.damper, b.damper) << i;
  }
}

TEST(SafetyFeedbackTest, TheServoPresetIsThePapersConstantsInTheDrive) {
  RobotPendulumOptions rod;
  rod.torque_limit = 2.0;
  absl::StatusOr<SafetyFeedbackOptions> servo = FeedbackPreset("servo", rod);
  ASSERT_TRUE(servo.ok()) << servo.status();
  EXPECT_TRUE(servo->in_servo_loop);
  EXPECT_EQ(servo->command_limit, 2.0);  // the rod's motor limit bounds what the policy commands
  EXPECT_EQ(servo->max_abs_torque, kServoDrivePeakTorque);
  EXPECT_EQ(servo->servo_period, 1e-3);
  const SafetyFeedbackOptions paper;
  EXPECT_EQ(servo->spring_gain, paper.spring_gain);
  EXPECT_EQ(servo->damper_gain, paper.damper_gain);
  EXPECT_EQ(servo->bound_rate, paper.bound_rate);
  EXPECT_EQ(servo->velocity_gain, paper.velocity_gain);
  EXPECT_EQ(servo->max_velocity, paper.max_velocity);
  EXPECT_EQ(servo->min_velocity, paper.min_velocity);
  EXPECT_EQ(servo->gravity_phase, 0.0);
  ASSERT_TRUE(servo->envelope.has_value());
  EXPECT_EQ(servo->envelope->brake_torque, kServoDrivePeakTorque / 2);
  EXPECT_EQ(servo->envelope->reaction_time, 0.0);
  EXPECT_THAT(DescribeFeedback(*servo), HasSubstr("servo loop"));
  // The envelope lowers the set-points only near the stops: from 0.36 rad behind hanging to 0.3
  // rad past upright they are App. C's, so it leaves the swing-up alone.
  auto fb = SafetyFeedback::Create(*servo);
  ASSERT_TRUE(fb.ok());
  for (double theta = -3.5; theta <= 0.3; theta += 0.05) {
    const FeedbackTerms t = fb->ServoTick(0.0, theta, 0.0);
    EXPECT_EQ(t.upper_set_point, 3.85) << theta;
    EXPECT_EQ(t.lower_set_point, -3.7) << theta;
  }

  SafetyFeedbackOptions o = *servo;
  o.servo_period = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("servo_period is 0 s"));
  o.servo_period = 0.5;
  EXPECT_THAT(o.Validate().message(), HasSubstr("servo_period is 0.5 s"));
  o = *servo;
  o.command_limit = 25.0;  // above the drive's 20 N m peak
  EXPECT_THAT(o.Validate().message(), HasSubstr("command_limit (25 N m) is above max_abs_torque"));
  o.command_limit = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("command_limit is 0"));
  o.command_limit = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(o.Validate().message(), HasSubstr("command_limit is nan"));
}

// The sim-envelope preset: App. C's set-points where the brake can win, the braking envelope's
// where it cannot; everything else as sim-tuned.
TEST(SafetyFeedbackTest, TheEnvelopeLowersTheSetPointsWhereTheBrakeCannotWin) {
  absl::StatusOr<SafetyFeedbackOptions> o = FeedbackPreset("sim-envelope");
  ASSERT_TRUE(o.ok()) << o.status();
  ASSERT_TRUE(o->envelope.has_value());
  EXPECT_EQ(o->max_velocity, 3.85);
  EXPECT_EQ(o->min_velocity, -3.7);
  EXPECT_EQ(o->max_abs_torque, 2.5);
  EXPECT_EQ(o->bound_rate, 1.0);
  EXPECT_EQ(o->envelope->brake_torque, 2.0);
  EXPECT_EQ(o->envelope->speed_cap, 3.9);
  EXPECT_EQ(o->envelope->reaction_time, 0.2);
  absl::StatusOr<BrakingEnvelope> envelope = BrakingEnvelope::Create(*o->envelope);
  ASSERT_TRUE(envelope.ok());
  absl::StatusOr<SafetyFeedback> fb = SafetyFeedback::Create(*o);
  ASSERT_TRUE(fb.ok()) << fb.status();
  for (const double theta : {-kPi, -1.0, -0.3, 0.0, 0.4, 0.9}) {
    fb->Reset();
    const FeedbackTerms f = fb->Apply(0.0, 0.0, theta, 0.5);
    const double up = std::min(3.85, envelope->MaxSpeedUp(theta));
    const double down = std::max(-3.7, -envelope->MaxSpeedDown(theta));
    EXPECT_DOUBLE_EQ(f.upper_set_point, up) << theta;
    EXPECT_DOUBLE_EQ(f.lower_set_point, down) << theta;
    // First step after Reset: the bounds are the velocity bounds at those set-points.
    EXPECT_DOUBLE_EQ(f.tau_max, 20.0 * (up - 0.5) - 4.5 * std::sin(theta)) << theta;
    EXPECT_DOUBLE_EQ(f.tau_min, 20.0 * (down - 0.5) - 4.5 * std::sin(theta)) << theta;
  }
  // Hanging and moving up at 3.5 rad/s: over the 3.3 cap, so the motor brakes (tau_max < 0).
  fb->Reset();
  EXPECT_LT(fb->Apply(1.0, 1.0, -kPi, 3.5).applied, 0.0);
  // At 0.9 rad on the stop side gravity beats the motor: the set-point toward the stop is 0.
  fb->Reset();
  EXPECT_EQ(fb->Apply(0.0, 0.0, 0.9, 0.2).upper_set_point, 0.0);
  // Without an envelope the set-points are the constants.
  absl::StatusOr<SafetyFeedback> paper = SafetyFeedback::Create(SafetyFeedbackOptions{});
  ASSERT_TRUE(paper.ok());
  const FeedbackTerms p = paper->Apply(0.0, 0.0, 0.9, 0.2);
  EXPECT_EQ(p.upper_set_point, 3.85);
  EXPECT_EQ(p.lower_set_point, -3.7);
  EXPECT_EQ(DescribeFeedback(*o),
            "motor limit 2.5 N m, set-points -3.7 / 3.85 rad/s, braking envelope (2 N m, cap 3.9 "
            "rad/s)");
  EXPECT_EQ(DescribeFeedback(SafetyFeedbackOptions{}),
            "no motor limit, set-points -3.7 / 3.85 rad/s");
  // The sim presets are built for a given rod: its motor limit, and the envelope's brake share.
  RobotPendulumOptions rod;
  rod.torque_limit = 2.0;
  absl::StatusOr<SafetyFeedbackOptions> weaker = FeedbackPreset("sim-envelope", rod);
  ASSERT_TRUE(weaker.ok()) << weaker.status();
  EXPECT_EQ(weaker->max_abs_torque, 2.0);
  EXPECT_DOUBLE_EQ(weaker->envelope->brake_torque, 1.6);
  EXPECT_EQ(weaker->envelope->motor_torque, 2.0);
  EXPECT_EQ(FeedbackPreset("sim-tuned", rod)->max_abs_torque, 2.0);
  EXPECT_TRUE(std::isinf(FeedbackPreset("paper", rod)->max_abs_torque));
  rod.torque_limit = -1.0;
  EXPECT_FALSE(FeedbackPreset("sim-envelope", rod).ok());
  // A bad envelope is refused by Create, naming the field.
  SafetyFeedbackOptions bad = *o;
  bad.envelope->speed_cap = -1.0;
  EXPECT_THAT(SafetyFeedback::Create(bad).status().message(), HasSubstr("speed_cap"));
}

}  // namespace
}  // namespace reps
