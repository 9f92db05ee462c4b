#include "sim/pendulum.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace reps {
namespace {

constexpr double kTwoPi = 2.0 * M_PI;
constexpr double kWrapLow = -0.5 * M_PI;
constexpr double kWrapHigh = 1.5 * M_PI;

}  // namespace

double WrapPendulumAngle(double theta) {
  double w = theta - kTwoPi * std::floor((theta - kWrapLow) / kTwoPi);
  // floor() of a quotient rounded up to an integer can leave w one period off at the edges.
  if (w >= kWrapHigh) w -= kTwoPi;
  if (w < kWrapLow) w += kTwoPi;
  return w;
}

absl::Status PendulumOptions::Validate() const {
  if (!std::isfinite(friction) || friction < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("pendulum friction must be finite and >= 0, got ", friction));
  }
  if (!std::isfinite(control_noise_variance) || control_noise_variance < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "pendulum control_noise_variance must be finite and >= 0, got ", control_noise_variance));
  }
  if (substeps < 1 || substeps > 10000) {
    return absl::InvalidArgumentError(
        absl::StrCat("pendulum substeps must be in [1, 10000], got ", substeps));
  }
  if (init != Init::kUniform && init != Init::kDown) {
    return absl::InvalidArgumentError(
        absl::StrCat("pendulum init must be kUniform or kDown, got ", static_cast<int>(init)));
  }
  return absl::OkStatus();
}

absl::StatusOr<PendulumOptions::Init> ParsePendulumInit(const std::string& name) {
  if (name == "uniform") return PendulumOptions::Init::kUniform;
  if (name == "down") return PendulumOptions::Init::kDown;
  return absl::InvalidArgumentError(
      absl::StrCat("pendulum init '", name, "' is unknown; valid: uniform, down"));
}

absl::StatusOr<std::unique_ptr<Pendulum>> Pendulum::Create(const PendulumOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  return std::unique_ptr<Pendulum>(new Pendulum(options));
}

ActionBounds Pendulum::action_bounds() const {
  return {Eigen::VectorXd::Constant(1, -kMaxTorque), Eigen::VectorXd::Constant(1, kMaxTorque)};
}

double Pendulum::Acceleration(double theta, double theta_dot, double u, double friction) {
  return (kGravityTorque * std::sin(theta) + u - friction * theta_dot) / kInertia;
}

double Pendulum::Reward(double theta, double theta_dot, double action) {
  const double t = WrapPendulumAngle(theta);
  return -10.0 * t * t - 0.1 * theta_dot * theta_dot - 1e-3 * action * action;
}

double Pendulum::Energy(double theta, double theta_dot) {
  return 0.5 * kInertia * theta_dot * theta_dot + kGravityTorque * std::cos(theta);
}

void Pendulum::SetState(double theta, double theta_dot) {
  theta_ = WrapPendulumAngle(theta);
  theta_dot_ = theta_dot;
}

Eigen::VectorXd Pendulum::Observation() const { return Eigen::Vector2d(theta_, theta_dot_); }

Eigen::VectorXd Pendulum::Reset(Rng& rng) {
  if (options_.init == PendulumOptions::Init::kUniform) {
    SetState(rng.Uniform(kWrapLow, kWrapHigh), 0.0);
  } else {
    SetState(M_PI, 0.0);
  }
  return Observation();
}

StepResult Pendulum::Step(const Eigen::VectorXd& action, Rng& rng) {
  const double a = std::clamp(action(0), -kMaxTorque, kMaxTorque);
  StepResult result;
  result.reward = Reward(theta_, theta_dot_, a);

  // The noise is drawn even when its variance is 0 so that the generator advances the same way
  // whatever the options, which keeps runs with and without noise aligned draw for draw.
  const double noise = std::sqrt(options_.control_noise_variance) * rng.Normal();
  const double u = a + noise;
  const double k = options_.friction;
  const double h = kDt / options_.substeps;
  double th = theta_;
  double w = theta_dot_;
  for (int i = 0; i < options_.substeps; ++i) {
    const double k1t = w;
    const double k1w = Acceleration(th, w, u, k);
    const double k2t = w + 0.5 * h * k1w;
    const double k2w = Acceleration(th + 0.5 * h * k1t, k2t, u, k);
    const double k3t = w + 0.5 * h * k2w;
    const double k3w = Acceleration(th + 0.5 * h * k2t, k3t, u, k);
    const double k4t = w + h * k3w;
    const double k4w = Acceleration(th + h * k3t, k4t, u, k);
    th += h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
    w += h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
  }
  SetState(th, w);
  result.observation = Observation();
  return result;
}

std::unique_ptr<Environment> Pendulum::Clone() const {
  return std::unique_ptr<Environment>(new Pendulum(*this));
}

}  // namespace reps
