#include "sim/pendulum.h"

#include <cmath>
#include <vector>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

std::unique_ptr<Pendulum> MakePendulum(PendulumOptions options = {}) {
  auto env = Pendulum::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return *std::move(env);
}

PendulumOptions Frictionless() {
  PendulumOptions o;
  o.friction = 0.0;
  o.control_noise_variance = 0.0;
  return o;
}

Eigen::VectorXd Torque(double a) { return Eigen::VectorXd::Constant(1, a); }

// Distance to upright, whichever way round.
double DistanceToUpright(double theta) { return std::abs(std::remainder(theta, 2.0 * M_PI)); }

TEST(PendulumTest, EnergyIsConservedWithoutFrictionNoiseAndTorque) {
  auto env = MakePendulum(Frictionless());
  Rng rng(1);
  env->SetState(2.0, 0.0);  // a large swing through the bottom, 2 rad from upright
  const double e0 = Pendulum::Energy(env->theta(), env->theta_dot());
  double max_drift = 0.0;
  for (int t = 0; t < 400; ++t) {  // 20 s, ~24 periods
    env->Step(Torque(0.0), rng);
    max_drift =
        std::max(max_drift, std::abs(Pendulum::Energy(env->theta(), env->theta_dot()) - e0));
  }
  // Relative to the energy scale g l m = 49 J: RK4 with 5 ms sub-steps drifts far below 1e-6.
  EXPECT_LT(max_drift / Pendulum::kGravityTorque, 1e-6);
  // ... and the swing really is large (not a trivially conserved rest state).
  EXPECT_GT(std::abs(e0 - Pendulum::Energy(M_PI, 0.0)), 10.0);
}

TEST(PendulumTest, FrictionDissipatesEnergy) {
  PendulumOptions o = Frictionless();
  o.friction = 0.25;
  auto env = MakePendulum(o);
  Rng rng(1);
  env->SetState(2.0, 0.0);
  double previous = Pendulum::Energy(env->theta(), env->theta_dot());
  for (int t = 0; t < 100; ++t) {
    env->Step(Torque(0.0), rng);
    const double e = Pendulum::Energy(env->theta(), env->theta_dot());
    EXPECT_LE(e, previous + 1e-9) << "step " << t;
    previous = e;
  }
}

// For the paper's equation, theta = pi + x gives x'' = -(g l m / (m l^2 / 3)) x = -(3 g / l) x
// for small x (sin(pi + x) = -sin x), so omega^2 = 3 * 9.81 / 0.5 = 58.86 and the period is
// 2 pi / omega = 0.8190 s (the textbook rod, with gravity torque g m l / 2, would give 1.158 s).
TEST(PendulumTest, SmallOscillationPeriodAboutHangingIsTwoPiOverSqrtThreeGOverL) {
  auto env = MakePendulum(Frictionless());
  Rng rng(1);
  env->SetState(M_PI + 0.01, 0.0);
  std::vector<double> upward_crossings;
  double prev = env->theta() - M_PI;
  for (int t = 1; t <= 400; ++t) {
    env->Step(Torque(0.0), rng);
    const double x = env->theta() - M_PI;
    if (prev < 0.0 && x >= 0.0) {
      upward_crossings.push_back(Pendulum::kDt * (t - 1 + prev / (prev - x)));
    }
    prev = x;
  }
  ASSERT_GE(upward_crossings.size(), 20u);
  const double measured = (upward_crossings.back() - upward_crossings.front()) /
                          static_cast<double>(upward_crossings.size() - 1);
  const double expected = 2.0 * M_PI / std::sqrt(3.0 * 9.81 / 0.5);
  EXPECT_NEAR(expected, 0.8190, 1e-4);
  EXPECT_NEAR(measured, expected, 1e-3 * expected);
}

TEST(PendulumTest, WrapsAnglesIntoMinusHalfPiToThreeHalvesPi) {
  for (double theta = -40.0; theta <= 40.0; theta += 0.0137) {
    const double w = WrapPendulumAngle(theta);
    EXPECT_GE(w, -0.5 * M_PI);
    EXPECT_LT(w, 1.5 * M_PI);
    const double turns = (theta - w) / (2.0 * M_PI);
    EXPECT_NEAR(turns, std::round(turns), 1e-9) << theta;
  }
  EXPECT_DOUBLE_EQ(WrapPendulumAngle(1.5 * M_PI), -0.5 * M_PI);
  EXPECT_DOUBLE_EQ(WrapPendulumAngle(-0.5 * M_PI), -0.5 * M_PI);
  EXPECT_NEAR(WrapPendulumAngle(-2.0), 2.0 * M_PI - 2.0, 1e-12);
  EXPECT_NEAR(WrapPendulumAngle(5.0), 5.0 - 2.0 * M_PI, 1e-12);
}

TEST(PendulumTest, ObservedAngleStaysWrappedWhileSpinning) {
  auto env = MakePendulum(Frictionless());
  Rng rng(3);
  env->SetState(0.0, 15.0);  // more than enough energy to go round and round
  int wraps = 0;
  double prev = env->theta();
  for (int t = 0; t < 100; ++t) {
    const StepResult r = env->Step(Torque(0.0), rng);
    ASSERT_GE(r.observation(0), -0.5 * M_PI);
    ASSERT_LT(r.observation(0), 1.5 * M_PI);
    if (r.observation(0) < prev - M_PI) ++wraps;
    prev = r.observation(0);
  }
  EXPECT_GE(wraps, 5);
}

TEST(PendulumTest, RewardMatchesHandComputedValues) {
  // Upright at rest, no torque: 0.
  EXPECT_DOUBLE_EQ(Pendulum::Reward(0.0, 0.0, 0.0), 0.0);
  // Hanging: -10 pi^2.
  EXPECT_NEAR(Pendulum::Reward(M_PI, 0.0, 0.0), -98.696044, 1e-6);
  // theta = -1, theta' = 2, a = 10: -10 - 0.4 - 0.1.
  EXPECT_NEAR(Pendulum::Reward(-1.0, 2.0, 10.0), -10.5, 1e-12);
  // theta = 5 is wrapped to 5 - 2 pi = -1.2832: -10 * 1.64650 - 0.1 * 1 - 1e-3 * 900.
  EXPECT_NEAR(Pendulum::Reward(5.0, -1.0, -30.0), -10.0 * std::pow(5.0 - 2.0 * M_PI, 2) - 1.0,
              1e-12);
  EXPECT_NEAR(Pendulum::Reward(5.0, -1.0, -30.0), -17.465, 1e-3);
  // Just below 3 pi / 2 (a swing-up the other way round) costs more than just above -pi/2.
  EXPECT_LT(Pendulum::Reward(1.5 * M_PI - 0.01, 0, 0), Pendulum::Reward(-0.5 * M_PI + 0.01, 0, 0));
}

TEST(PendulumTest, StepRewardIsOfThePreStepStateAndTheClippedAction) {
  auto env = MakePendulum();
  Rng rng(4);
  env->SetState(1.0, -2.0);
  const StepResult r = env->Step(Torque(100.0), rng);
  EXPECT_DOUBLE_EQ(r.reward, Pendulum::Reward(1.0, -2.0, 30.0));
  EXPECT_NEAR(r.reward, -10.0 - 0.4 - 0.9, 1e-12);
}

TEST(PendulumTest, TorqueBeyondTheLimitActsAsTheLimit) {
  auto a = MakePendulum();
  auto b = MakePendulum();
  Rng ra(5), rb(5);
  a->SetState(2.0, 1.0);
  b->SetState(2.0, 1.0);
  for (int t = 0; t < 20; ++t) {
    const StepResult x = a->Step(Torque(-1000.0), ra);
    const StepResult y = b->Step(Torque(-30.0), rb);
    ASSERT_EQ(x.observation, y.observation);
  }
}

// From hanging at rest with a constant torque u, the first turning point x (from the bottom)
// solves g l m (1 - cos x) = u x; for u = 30 that is x = 1.48 rad, 1.66 rad short of upright,
// and the stall threshold is u = 0.7246 g l m = 35.5 Nm: 30 Nm rules out a direct swing-up.
TEST(PendulumTest, ConstantMaxTorqueFromHangingNeverReachesUpright) {
  for (double torque : {30.0, -30.0, 1000.0}) {
    auto env = MakePendulum(Frictionless());  // no friction: the most favourable case
    Rng rng(6);
    env->SetState(M_PI, 0.0);
    double closest = M_PI;
    for (int t = 0; t < 400; ++t) {  // 20 s
      env->Step(Torque(torque), rng);
      closest = std::min(closest, DistanceToUpright(env->theta()));
    }
    EXPECT_GT(closest, 1.5) << "torque " << torque;
  }
}

// With the paper's friction and control noise too (five fixed seeds; measured closest
// approaches 1.67-1.80 rad).
TEST(PendulumTest, ConstantMaxTorqueWithNoiseFromHangingNeverGetsWithinHalfARadianOfUpright) {
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    auto env = MakePendulum();
    Rng rng(seed);
    env->SetState(M_PI, 0.0);
    double closest = M_PI;
    for (int t = 0; t < 400; ++t) {
      env->Step(Torque(30.0), rng);
      closest = std::min(closest, DistanceToUpright(env->theta()));
    }
    EXPECT_GT(closest, 0.5) << "seed " << seed;
  }
}

// The counterpart that makes the previous tests meaningful: pumping energy in with the same
// torque bound (a = 30 sign(theta')) does bring the pendulum up.
TEST(PendulumTest, BangBangEnergyPumpingWithinTheLimitReachesUpright) {
  auto env = MakePendulum(Frictionless());
  Rng rng(7);
  env->SetState(M_PI, 0.0);
  double closest = M_PI;
  for (int t = 0; t < 400 && closest > 0.5; ++t) {
    const double a = env->theta_dot() >= 0.0 ? 30.0 : -30.0;
    env->Step(Torque(a), rng);
    closest = std::min(closest, DistanceToUpright(env->theta()));
  }
  EXPECT_LT(closest, 0.5);
}

// Linearised about hanging, from rest with a constant total torque u held for dt, theta' after
// the step is u sin(omega dt) / (I omega): with u ~ N(0, 1/dt) its standard deviation is
// sqrt(20) sin(omega dt) / (I omega) = 0.2618 rad/s. 20000 samples: relative SE 0.5%.
TEST(PendulumTest, ControlNoiseHasVarianceOneOverDt) {
  PendulumOptions o;
  o.friction = 0.0;
  auto env = MakePendulum(o);
  Rng rng(8);
  const int n = 20000;
  double sum = 0.0, sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    env->SetState(M_PI, 0.0);
    const double w = env->Step(Torque(0.0), rng).observation(1);
    sum += w;
    sum_sq += w * w;
  }
  const double mean = sum / n;
  const double stddev = std::sqrt(sum_sq / n - mean * mean);
  const double omega = std::sqrt(3.0 * 9.81 / 0.5);
  const double expected = std::sqrt(1.0 / Pendulum::kDt) * std::sin(omega * Pendulum::kDt) /
                          (Pendulum::kInertia * omega);
  EXPECT_NEAR(expected, 0.2618, 1e-4);
  EXPECT_NEAR(stddev, expected, 0.02 * expected);
  EXPECT_NEAR(mean, 0.0, 4.0 * expected / std::sqrt(static_cast<double>(n)));
}

TEST(PendulumTest, DownInitStartsHangingAtRest) {
  PendulumOptions o;
  o.init = PendulumOptions::Init::kDown;
  auto env = MakePendulum(o);
  Rng rng(9);
  for (int i = 0; i < 5; ++i) {
    const Eigen::VectorXd s = env->Reset(rng);
    EXPECT_DOUBLE_EQ(s(0), M_PI);
    EXPECT_DOUBLE_EQ(s(1), 0.0);
  }
}

// Uniform on [-pi/2, 3pi/2): mean pi/2, standard deviation 2 pi / sqrt(12) = 1.814.
TEST(PendulumTest, UniformInitCoversTheCircleAtRest) {
  auto env = MakePendulum();
  Rng rng(10);
  const int n = 4000;
  double sum = 0.0;
  int upper_half = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::VectorXd s = env->Reset(rng);
    ASSERT_GE(s(0), -0.5 * M_PI);
    ASSERT_LT(s(0), 1.5 * M_PI);
    ASSERT_EQ(s(1), 0.0);
    sum += s(0);
    if (std::cos(s(0)) > 0.0) ++upper_half;
  }
  const double se = 2.0 * M_PI / std::sqrt(12.0) / std::sqrt(static_cast<double>(n));
  EXPECT_NEAR(sum / n, 0.5 * M_PI, 4.0 * se);
  EXPECT_NEAR(upper_half / static_cast<double>(n), 0.5, 4.0 * 0.5 / std::sqrt(n * 1.0));
}

TEST(PendulumTest, SameSeedGivesBitIdenticalTrajectories) {
  auto a = MakePendulum();
  auto b = MakePendulum();
  Rng ra(11), rb(11), rc(12);
  auto c = MakePendulum();
  EXPECT_EQ(a->Reset(ra), b->Reset(rb));
  c->Reset(rc);
  bool differs = false;
  for (int t = 0; t < 50; ++t) {
    const StepResult x = a->Step(Torque(3.0), ra);
    const StepResult y = b->Step(Torque(3.0), rb);
    const StepResult z = c->Step(Torque(3.0), rc);
    ASSERT_EQ(x.observation, y.observation);
    ASSERT_EQ(x.reward, y.reward);
    differs = differs || x.observation != z.observation;
  }
  EXPECT_TRUE(differs);
}

TEST(PendulumTest, LayoutIsThetaPeriodicAndThetaDot) {
  auto env = MakePendulum();
  EXPECT_EQ(env->name(), "pendulum");
  EXPECT_EQ(env->observation_dim(), 2);
  EXPECT_EQ(env->periodic(), (std::vector<bool>{true, false}));
  EXPECT_EQ(env->bandwidth_groups(), (std::vector<int>{0, 1}));
  EXPECT_EQ(env->action_bounds().low(0), -30.0);
  EXPECT_EQ(env->action_bounds().high(0), 30.0);
  EXPECT_EQ(env->gamma(), 0.98);
  EXPECT_EQ(env->termination().kind, Termination::Kind::kRandomReset);
}

TEST(PendulumTest, RejectsInvalidOptionsNamingTheField) {
  PendulumOptions o;
  o.friction = -1.0;
  EXPECT_THAT(Pendulum::Create(o).status().message(), HasSubstr("friction"));
  o = {};
  o.control_noise_variance = NAN;
  EXPECT_THAT(Pendulum::Create(o).status().message(), HasSubstr("control_noise_variance"));
  o = {};
  o.substeps = 0;
  EXPECT_THAT(Pendulum::Create(o).status().message(), HasSubstr("substeps"));
  EXPECT_THAT(ParsePendulumInit("sideways").status().message(), HasSubstr("'sideways'"));
  EXPECT_EQ(*ParsePendulumInit("down"), PendulumOptions::Init::kDown);
}

}  // namespace
}  // namespace reps
