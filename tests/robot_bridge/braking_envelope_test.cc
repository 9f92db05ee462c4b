#include "robot_bridge/braking_envelope.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

BrakingEnvelopeOptions RodOptions() {
  BrakingEnvelopeOptions o;
  o.inertia = 0.413;
  o.gravity_torque = 3.924;
  o.brake_torque = 2.0;
  o.speed_cap = 3.3;
  o.stop_margin = 0.15;
  return o;
}

struct BrakeOutcome {
  double max_speed = 0.0;
  double rest_theta = 0.0;  // where the rod stopped (or the stop it reached)
  bool reached_stop_zone = false;
};

// Slow reference: integrate I theta'' = -d * brake + G sin(theta) with tiny explicit steps from
// (theta, d * speed) until the rod stops or reaches the margin before the stop.
BrakeOutcome Brake(const BrakingEnvelopeOptions& o, double theta, double speed, int d) {
  BrakeOutcome out;
  double w = d * speed;
  const double dt = 1e-6;
  for (int i = 0; i < 20000000 && d * w > 0.0; ++i) {
    const double a = (-d * o.brake_torque + o.gravity_torque * std::sin(theta)) / o.inertia;
    w += a * dt;
    theta += w * dt;
    out.max_speed = std::max(out.max_speed, std::abs(w));
    if ((d > 0 && theta >= o.upper_stop - o.stop_margin) ||
        (d < 0 && theta <= o.lower_stop + o.stop_margin)) {
      out.reached_stop_zone = true;
      break;
    }
  }
  out.rest_theta = theta;
  return out;
}

TEST(BrakingEnvelopeTest, FromJustBelowTheEnvelopeBrakingStopsInTimeAndUnderTheCap) {
  const BrakingEnvelopeOptions o = RodOptions();
  absl::StatusOr<BrakingEnvelope> e = BrakingEnvelope::Create(o);
  ASSERT_TRUE(e.ok()) << e.status();
  int tight = 0;
  for (double theta = -4.4; theta < 1.4; theta += 0.137) {
    for (int d : {+1, -1}) {
      const double v = d > 0 ? e->MaxSpeedUp(theta) : e->MaxSpeedDown(theta);
      ASSERT_GE(v, 0.0);
      ASSERT_LE(v, o.speed_cap + 1e-12);
      if (v < 0.05) continue;  // nothing to brake from
      const BrakeOutcome safe = Brake(o, theta, 0.99 * v, d);
      EXPECT_FALSE(safe.reached_stop_zone) << "theta " << theta << " d " << d << " v " << v;
      EXPECT_LE(safe.max_speed, o.speed_cap + 0.02) << "theta " << theta << " d " << d;
      // Tight: 5 % faster breaks one of the two promises unless the cap itself bounds v.
      if (v < o.speed_cap - 1e-9) {
        const BrakeOutcome fast = Brake(o, theta, 1.05 * v, d);
        EXPECT_TRUE(fast.reached_stop_zone || fast.max_speed > o.speed_cap)
            << "theta " << theta << " d " << d << " v " << v;
        ++tight;
      }
    }
  }
  EXPECT_GT(tight, 5);
}

TEST(BrakingEnvelopeTest, HandComputedValuesForTheRod) {
  absl::StatusOr<BrakingEnvelope> e = BrakingEnvelope::Create(RodOptions());
  ASSERT_TRUE(e.ok());
  // Moving up through upright: gravity beats the 2 N m brake past asin(2 / 3.924) = 0.535 rad, so
  // the rod must be at rest there; from theta = 0 the brake's work up to 0.535 rad is
  // 2 * 0.535 - 3.924 (1 - cos 0.535) = 0.5117 J -> v = sqrt(2 * 0.5117 / 0.413) = 1.574 rad/s.
  const double x = std::asin(2.0 / 3.924);
  const double work = 2.0 * x - 3.924 * (1.0 - std::cos(x));
  EXPECT_NEAR(e->MaxSpeedUp(0.0), std::sqrt(2.0 * work / 0.413), 2e-3);
  EXPECT_NEAR(e->MaxSpeedUp(0.8), 0.0, 1e-12);   // gravity wins from there to the stop
  EXPECT_NEAR(e->MaxSpeedUp(-kPi), 3.3, 1e-12);  // hanging: only the cap binds
  // Falling from -0.2 toward the lower stop: once past -asin(2 / 3.924) = -0.535 rad gravity
  // beats the brake and the rod would pass hanging above the 3.3 cap even from rest, so it must
  // be braked to rest (and held) before: 2 (0.535 - 0.2) - 3.924 (cos 0.2 - cos 0.535) = 0.199 J.
  const double work_down = 2.0 * (x - 0.2) - 3.924 * (std::cos(0.2) - std::cos(x));
  EXPECT_NEAR(e->MaxSpeedDown(-0.2), std::sqrt(2.0 * work_down / 0.413), 2e-3);
  EXPECT_EQ(e->MaxSpeedDown(-1.0), 0.0);  // inside that stretch
  // At rest within the margin before the stop, and 0 outside the range.
  EXPECT_EQ(e->MaxSpeedDown(-1.5 * kPi + 0.1), 0.0);
  EXPECT_EQ(e->MaxSpeedUp(0.5 * kPi - 0.1), 0.0);
  EXPECT_EQ(e->MaxSpeedUp(2.0), 0.0);
  EXPECT_EQ(e->MaxSpeedDown(-5.0), 0.0);
}

TEST(BrakingEnvelopeTest, ReactionTimeSubtractsTheWorstGainOfOneDelay) {
  BrakingEnvelopeOptions o = RodOptions();
  absl::StatusOr<BrakingEnvelope> plain = BrakingEnvelope::Create(o);
  o.reaction_time = 0.1;
  o.motor_torque = 2.5;
  absl::StatusOr<BrakingEnvelope> delayed = BrakingEnvelope::Create(o);
  ASSERT_TRUE(plain.ok() && delayed.ok());
  // Hanging: gravity is 0, the motor alone speeds up by 2.5 / 0.413 * 0.1 = 0.605 rad/s.
  EXPECT_NEAR(delayed->MaxSpeedUp(-kPi), plain->MaxSpeedUp(-kPi) - 0.25 / 0.413, 1e-9);
  // At -2.8 rad moving up gravity brakes a little (sin < 0): the gain is (2.5 + 3.924 sin) / I.
  EXPECT_NEAR(delayed->MaxSpeedUp(-2.8),
              plain->MaxSpeedUp(-2.8) - 0.1 * (2.5 + 3.924 * std::sin(-2.8)) / 0.413, 1e-9);
  // At -2 rad gravity (3.57 N m) beats the motor: no gain, no change.
  EXPECT_DOUBLE_EQ(delayed->MaxSpeedUp(-2.0), plain->MaxSpeedUp(-2.0));
  // Never negative.
  EXPECT_EQ(delayed->MaxSpeedUp(0.6), 0.0);
}

TEST(BrakingEnvelopeTest, RejectsBadOptionsNamingTheField) {
  BrakingEnvelopeOptions o = RodOptions();
  o.inertia = 0.0;
  EXPECT_THAT(BrakingEnvelope::Create(o).status().message(), HasSubstr("inertia is 0"));
  o = RodOptions();
  o.brake_torque = std::nan("");
  EXPECT_THAT(BrakingEnvelope::Create(o).status().message(), HasSubstr("brake_torque"));
  o = RodOptions();
  o.stop_margin = -1.0;
  EXPECT_THAT(BrakingEnvelope::Create(o).status().message(), HasSubstr("stop_margin"));
  o = RodOptions();
  o.stop_margin = 3.2;
  EXPECT_THAT(BrakingEnvelope::Create(o).status().message(), HasSubstr("leave no room"));
}

}  // namespace
}  // namespace reps
