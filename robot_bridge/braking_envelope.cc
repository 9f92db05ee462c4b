#include "robot_bridge/braking_envelope.h"

#include <algorithm>
#include <cmath>
#include <tuple>

#include "absl/strings/str_cat.h"

namespace reps {
namespace {

absl::Status CheckPositive(double v, const char* field, bool allow_zero) {
  if (!std::isfinite(v) || v < 0.0 || (!allow_zero && v == 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("braking envelope ", field, " is ", v,
                                                   allow_zero ? "; expected a finite value >= 0"
                                                              : "; expected a finite value > 0"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<BrakingEnvelope> BrakingEnvelope::Create(const BrakingEnvelopeOptions& o) {
  for (const auto& [value, field, zero_ok] :
       {std::tuple<double, const char*, bool>{o.inertia, "inertia", false},
        {o.gravity_torque, "gravity_torque", true},
        {o.brake_torque, "brake_torque", false},
        {o.speed_cap, "speed_cap", false},
        {o.stop_margin, "stop_margin", true},
        {o.resolution, "resolution", false},
        {o.reaction_time, "reaction_time", true},
        {o.motor_torque, "motor_torque", true}}) {
    if (absl::Status s = CheckPositive(value, field, zero_ok); !s.ok()) return s;
  }
  if (!std::isfinite(o.lower_stop) || !std::isfinite(o.upper_stop) ||
      o.upper_stop - o.lower_stop <= 2.0 * o.stop_margin) {
    return absl::InvalidArgumentError(absl::StrCat(
        "braking envelope stops [", o.lower_stop, ", ", o.upper_stop, "] with stop_margin ",
        o.stop_margin, " leave no room: need upper_stop - lower_stop > 2 stop_margin"));
  }
  BrakingEnvelope e(o);
  const int n = static_cast<int>(std::ceil((o.upper_stop - o.lower_stop) / o.resolution)) + 1;
  e.step_ = (o.upper_stop - o.lower_stop) / (n - 1);
  e.up_.assign(n, 0.0);
  e.down_.assign(n, 0.0);
  const double cap2 = o.speed_cap * o.speed_cap;
  const auto theta_at = [&](int i) { return o.lower_stop + i * e.step_; };
  // Toward the upper stop: at rest at upper_stop - margin, integrate s^2 backwards (decreasing
  // theta), using the midpoint of each interval for the gravity term.
  double s2 = 0.0;
  for (int i = n - 1; i >= 0; --i) {
    const double theta = theta_at(i);
    if (theta >= o.upper_stop - o.stop_margin) {
      s2 = 0.0;
    } else {
      const double mid = theta + 0.5 * e.step_;
      // Backwards along the motion: s^2(x - h) = s^2(x) - 2 h a_along, a_along = (G sin - b)/I.
      s2 -= 2.0 * e.step_ * (o.gravity_torque * std::sin(mid) - o.brake_torque) / o.inertia;
      s2 = std::clamp(s2, 0.0, cap2);
    }
    e.up_[i] = std::sqrt(s2);
  }
  s2 = 0.0;
  for (int i = 0; i < n; ++i) {
    const double theta = theta_at(i);
    if (theta <= o.lower_stop + o.stop_margin) {
      s2 = 0.0;
    } else {
      const double mid = theta - 0.5 * e.step_;
      // Moving toward decreasing theta: a_along = (-G sin - b) / I.
      s2 -= 2.0 * e.step_ * (-o.gravity_torque * std::sin(mid) - o.brake_torque) / o.inertia;
      s2 = std::clamp(s2, 0.0, cap2);
    }
    e.down_[i] = std::sqrt(s2);
  }
  return e;
}

double BrakingEnvelope::WithDelay(double speed, double theta, int direction) const {
  const BrakingEnvelopeOptions& o = options_;
  if (o.reaction_time == 0.0) return speed;
  const double gain =
      std::max(0.0, o.motor_torque + direction * o.gravity_torque * std::sin(theta)) / o.inertia;
  return std::max(0.0, speed - o.reaction_time * gain);
}

double BrakingEnvelope::Lookup(const std::vector<double>& table, double theta) const {
  const double x = (theta - options_.lower_stop) / step_;
  if (!(x >= 0.0) || x > static_cast<double>(table.size() - 1)) return 0.0;
  const int i = std::min(static_cast<int>(x), static_cast<int>(table.size()) - 2);
  const double f = x - i;
  return (1.0 - f) * table[i] + f * table[i + 1];
}

}  // namespace reps
