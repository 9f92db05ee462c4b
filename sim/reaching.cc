#include "sim/reaching.h"

#include <algorithm>
#include <cmath>
#include <limits>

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

std::array<Eigen::Vector2d, 2> Reaching::TargetAngles() {
  // |x|^2 = 2 + 2 cos theta2 for unit links; theta1 turns the bent arm onto x_des's direction.
  const Eigen::Vector2d x = Target();
  const double theta2 = std::acos(std::clamp((x.squaredNorm() - 2.0) / 2.0, -1.0, 1.0));
  std::array<Eigen::Vector2d, 2> out;
  for (int i = 0; i < 2; ++i) {
    const double t2 = i == 0 ? theta2 : -theta2;
    const double t1 = std::atan2(x(1), x(0)) - std::atan2(std::sin(t2), 1.0 + std::cos(t2));
    out[i] = Eigen::Vector2d(WrapAngle(t1), t2);
  }
  return out;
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


ReachingReferencePolicy::ReachingReferencePolicy(double dt, double stddev)
    : kp_(1.0 / (dt * dt)),
      kd_(1.5 / dt),
      variance_(stddev * stddev),
      bounds_{Eigen::VectorXd::Constant(2, -Reaching::kMaxAcceleration),
              Eigen::VectorXd::Constant(2, Reaching::kMaxAcceleration)} {}

void ReachingReferencePolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s,
                                       Eigen::VectorXd* mean, double* variance) const {
  double best_error[2] = {0.0, 0.0};
  double best = std::numeric_limits<double>::infinity();
  for (const Eigen::Vector2d& target : Reaching::TargetAngles()) {
    const double e0 = WrapAngle(target(0) - s(0)), e1 = WrapAngle(target(1) - s(1));
    if (std::abs(e0) + std::abs(e1) < best) {
      best = std::abs(e0) + std::abs(e1);
      best_error[0] = e0;
      best_error[1] = e1;
    }
  }
  mean->resize(2);
  for (int d = 0; d < 2; ++d) (*mean)(d) = kp_ * best_error[d] - kd_ * s(2 + d);
  *variance = variance_;
}

}  // namespace reps
