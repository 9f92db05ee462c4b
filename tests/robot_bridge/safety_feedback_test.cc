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

}  // namespace
}  // namespace reps
