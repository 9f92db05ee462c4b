#include "sim/reaching.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace reps {

double WrapAngle(double theta) {
  constexpr double kTwoPi = 2.0 * M_PI;
  double w = theta - kTwoPi * std::floor((theta + M_PI) / kTwoPi);
  if (w >= M_PI) w -= kTwoPi;
  if (w < -M_PI) w += kTwoPi;
  return w;
}

absl::Status ReachingOptions::Validate() const {
  if (!std::isfinite(dt) || dt <= 0.0 || dt > 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("reaching dt must be in (0, 1] seconds, got ", dt));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<Reaching>> Reaching::Create(const ReachingOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  return std::unique_ptr<Reaching>(new Reaching(options));
}

ActionBounds Reaching::action_bounds() const {
  return {Eigen::VectorXd::Constant(2, -kMaxAcceleration),
          Eigen::VectorXd::Constant(2, kMaxAcceleration)};
}

Eigen::Vector2d Reaching::EndEffector(double theta1, double theta2) {
  return Eigen::Vector2d(std::cos(theta1) + std::cos(theta1 + theta2),
                         std::sin(theta1) + std::sin(theta1 + theta2));
}

double Reaching::Reward(const Eigen::Vector2d& angles, const Eigen::Vector2d& action) {
  const Eigen::Vector2d x = EndEffector(angles(0), angles(1));
  return -1e-4 * action.squaredNorm() - (x - Target()).squaredNorm();
}

void Reaching::SetState(const Eigen::Vector4d& state) {
  state_ = state;
  state_(0) = WrapAngle(state(0));
  state_(1) = WrapAngle(state(1));
}

Eigen::VectorXd Reaching::Reset(Rng& /*rng*/) {
  SetState(Eigen::Vector4d(M_PI / 2.0, 0.0, 0.0, 0.0));
  return state_;
}

StepResult Reaching::Step(const Eigen::VectorXd& action, Rng& /*rng*/) {
  const Eigen::Vector2d a(std::clamp(action(0), -kMaxAcceleration, kMaxAcceleration),
                          std::clamp(action(1), -kMaxAcceleration, kMaxAcceleration));
  StepResult result;
  result.reward = Reward(state_.head<2>(), a);
  const double dt = options_.dt;
  Eigen::Vector4d next;
  next.head<2>() = state_.head<2>() + state_.tail<2>() * dt + 0.5 * dt * dt * a;
  next.tail<2>() = state_.tail<2>() + dt * a;
  SetState(next);
  result.observation = state_;
  return result;
}

std::unique_ptr<Environment> Reaching::Clone() const {
  return std::unique_ptr<Environment>(new Reaching(*this));
}

}  // namespace reps
