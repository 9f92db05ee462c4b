#include "robot_bridge/safety_feedback.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "client/runtime/status_macros.h"

namespace reps {
namespace {

absl::Status CheckFinite(const char* field, double v) {
  if (!std::isfinite(v)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFeedbackOptions.", field, " is ", v, "; it must be finite"));
  }
  return absl::OkStatus();
}

absl::Status CheckNonNegative(const char* field, double v) {
  if (!std::isfinite(v) || v < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFeedbackOptions.", field, " is ", v,
                                                   "; it must be finite and >= 0"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status SafetyFeedbackOptions::Validate() const {
  for (auto [name, v] : {std::pair<const char*, double>{"lower_threshold", lower_threshold},
                         {"upper_threshold", upper_threshold},
                         {"max_velocity", max_velocity},
                         {"min_velocity", min_velocity},
                         {"gravity_gain", gravity_gain},
                         {"gravity_phase", gravity_phase}}) {
    if (absl::Status s = CheckFinite(name, v); !s.ok()) return s;
  }
  for (auto [name, v] : {std::pair<const char*, double>{"spring_gain", spring_gain},
                         {"damper_gain", damper_gain},
                         {"velocity_gain", velocity_gain}}) {
    if (absl::Status s = CheckNonNegative(name, v); !s.ok()) return s;
  }
  if (!(lower_threshold < upper_threshold)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFeedbackOptions.lower_threshold (", lower_threshold,
                     ") must be below upper_threshold (", upper_threshold, ")"));
  }
  if (!(min_velocity < max_velocity)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SafetyFeedbackOptions.min_velocity (", min_velocity,
                     ") must be below max_velocity (", max_velocity, ")"));
  }
  if (!std::isfinite(bound_rate) || !(bound_rate > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFeedbackOptions.bound_rate is ",
                                                   bound_rate, "; it must be finite and > 0"));
  }
  if (std::isnan(max_abs_torque) || !(max_abs_torque > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFeedbackOptions.max_abs_torque is ",
                                                   max_abs_torque,
                                                   "; it must be > 0 (infinity disables it)"));
  }
  if (!std::isfinite(servo_period) || !(servo_period > 0.0 && servo_period <= 0.1)) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFeedbackOptions.servo_period is ",
                                                   servo_period, " s; it must be in (0, 0.1]"));
  }
  if (std::isnan(command_limit) || !(command_limit > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("SafetyFeedbackOptions.command_limit is ",
                                                   command_limit,
                                                   "; it must be > 0 (infinity disables it)"));
  }
  if (in_servo_loop && command_limit > max_abs_torque) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SafetyFeedbackOptions.command_limit (", command_limit,
        " N m) is above max_abs_torque (", max_abs_torque,
        " N m), the drive's peak in the servo loop"));
  }
  return absl::OkStatus();
}

double SpringTorque(const SafetyFeedbackOptions& o, double theta) {
  if (theta < o.lower_threshold) return o.spring_gain * (o.lower_threshold - theta);
  if (theta > o.upper_threshold) return o.spring_gain * (o.upper_threshold - theta);
  return 0.0;
}

double DamperTorque(const SafetyFeedbackOptions& o, double theta, double theta_dot) {
  switch (o.damper_mode) {
    case DamperMode::kAsPublished:
      if (theta < o.lower_threshold && theta_dot > 0.0) {
        return o.damper_gain * (o.lower_threshold - theta) * theta_dot;
      }
      if (theta > o.upper_threshold && theta_dot < 0.0) {
        return o.damper_gain * (o.upper_threshold - theta) * theta_dot;
      }
      return 0.0;
    case DamperMode::kOpposeApproach:
      if (theta < o.lower_threshold && theta_dot < 0.0) {
        return -o.damper_gain * (o.lower_threshold - theta) * theta_dot;  // > 0
      }
      if (theta > o.upper_threshold && theta_dot > 0.0) {
        return -o.damper_gain * (theta - o.upper_threshold) * theta_dot;  // < 0
      }
      return 0.0;
  }
  return 0.0;
}

double VelocityBound(const SafetyFeedbackOptions& o, double set_point, double theta,
                     double theta_dot) {
  return o.velocity_gain * (set_point - theta_dot) +
         o.gravity_gain * std::cos(theta + o.gravity_phase);
}

double VelocityUpperBound(const SafetyFeedbackOptions& o, double theta, double theta_dot) {
  return VelocityBound(o, o.max_velocity, theta, theta_dot);
}

double VelocityLowerBound(const SafetyFeedbackOptions& o, double theta, double theta_dot) {
  return VelocityBound(o, o.min_velocity, theta, theta_dot);
}

SafetyFeedbackOptions SimTunedFeedbackOptions(double motor_limit) {
  SafetyFeedbackOptions o;
  o.max_abs_torque = motor_limit;
  o.bound_rate = 1.0;
  o.max_velocity = 2.0;
  o.min_velocity = -2.0;
  o.gravity_phase = 0.5 * 3.14159265358979323846;
  return o;
}

SafetyFeedbackOptions SimEnvelopeFeedbackOptions(double inertia, double gravity_torque,
                                                 double motor_limit) {
  SafetyFeedbackOptions o = SimTunedFeedbackOptions(motor_limit);
  o.max_velocity = 3.85;
  o.min_velocity = -3.7;
  BrakingEnvelopeOptions e;
  e.inertia = inertia;
  e.gravity_torque = gravity_torque;
  e.brake_torque = 0.8 * motor_limit;  // the share of the motor counted on for braking
  e.speed_cap = 3.9;
  e.stop_margin = 0.15;
  e.reaction_time = 0.2;
  e.motor_torque = motor_limit;
  o.envelope = e;
  o.clamp_remembered_bounds = true;
  o.crossed_bounds_brake = true;
  return o;
}

absl::StatusOr<SafetyFeedbackOptions> ServoFeedbackOptions(const RobotPendulumOptions& rod) {
  ASSIGN_OR_RETURN(const RobotPendulum pendulum, RobotPendulum::Create(rod));
  SafetyFeedbackOptions o;
  o.in_servo_loop = true;
  o.command_limit = rod.torque_limit;
  o.max_abs_torque = kServoDrivePeakTorque;
  BrakingEnvelopeOptions e;
  e.inertia = pendulum.inertia();
  e.gravity_torque = pendulum.gravity_torque();
  e.brake_torque = 0.5 * kServoDrivePeakTorque;  // half the drive's peak counted on
  e.speed_cap = 3.9;
  e.stop_margin = 0.15;
  e.reaction_time = 0.0;  // the bound acts every millisecond
  o.envelope = e;
  return o;
}

std::string DescribeFeedback(const SafetyFeedbackOptions& o) {
  if (o.in_servo_loop) {
    std::string s = absl::StrCat("App. C in the drive's ", o.servo_period * 1e3,
                                 " ms servo loop (drive peak ", o.max_abs_torque,
                                 " N m), commanded torque within +-", o.command_limit,
                                 " N m, set-points ", o.min_velocity, " / ", o.max_velocity,
                                 " rad/s");
    if (o.envelope.has_value()) {
      absl::StrAppend(&s, ", braking envelope near the stops (", o.envelope->brake_torque,
                      " N m)");
    }
    return s;
  }
  std::string s = std::isfinite(o.max_abs_torque)
                      ? absl::StrCat("motor limit ", o.max_abs_torque, " N m, ")
                      : std::string("no motor limit, ");
  absl::StrAppend(&s, "set-points ", o.min_velocity, " / ", o.max_velocity, " rad/s");
  if (o.envelope.has_value()) {
    absl::StrAppend(&s, ", braking envelope (", o.envelope->brake_torque, " N m, cap ",
                    o.envelope->speed_cap, " rad/s)");
  }
  return s;
}

absl::StatusOr<SafetyFeedbackOptions> FeedbackPreset(const std::string& name,
                                                     const RobotPendulumOptions& rod) {
  if (name == "paper") return SafetyFeedbackOptions{};
  if (name == "sim-tuned") return SimTunedFeedbackOptions(rod.torque_limit);
  if (name == "sim-envelope") {
    ASSIGN_OR_RETURN(const RobotPendulum pendulum, RobotPendulum::Create(rod));
    return SimEnvelopeFeedbackOptions(pendulum.inertia(), pendulum.gravity_torque(),
                                      rod.torque_limit);
  }
  if (name == "servo") return ServoFeedbackOptions(rod);
  return absl::InvalidArgumentError(absl::StrCat(
      "feedback preset '", name, "' is unknown; valid: paper, sim-tuned, sim-envelope, servo"));
}

absl::StatusOr<SafetyFeedback> SafetyFeedback::Create(const SafetyFeedbackOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  std::optional<BrakingEnvelope> envelope;
  if (options.envelope.has_value()) {
    ASSIGN_OR_RETURN(envelope, BrakingEnvelope::Create(*options.envelope));
  }
  return SafetyFeedback(options, std::move(envelope));
}

void SafetyFeedback::Reset() {
  prev_max_ = std::numeric_limits<double>::infinity();
  prev_min_ = -std::numeric_limits<double>::infinity();
}

FeedbackTerms SafetyFeedback::Apply(double tau_prev, double u, double theta, double theta_dot) {
  const SafetyFeedbackOptions& o = options_;
  if (!o.in_servo_loop) return AppendixC(tau_prev + u, theta, theta_dot);
  FeedbackTerms f;
  f.tau_max = o.command_limit;
  f.tau_min = -o.command_limit;
  f.upper_set_point = o.max_velocity;
  f.lower_set_point = o.min_velocity;
  f.requested = tau_prev + u;
  f.applied = std::clamp(f.requested, -o.command_limit, o.command_limit);
  f.limited = f.applied != f.requested;
  return f;
}

FeedbackTerms SafetyFeedback::ServoTick(double command, double theta, double theta_dot) {
  return AppendixC(command, theta, theta_dot);
}

FeedbackTerms SafetyFeedback::AppendixC(double base, double theta, double theta_dot) {
  const SafetyFeedbackOptions& o = options_;
  FeedbackTerms f;
  f.spring = SpringTorque(o, theta);
  f.damper = DamperTorque(o, theta, theta_dot);
  // inf + 0.05 stays inf, so the first step after Reset() takes the velocity bound alone.
  f.upper_set_point = o.max_velocity;
  f.lower_set_point = o.min_velocity;
  if (envelope_.has_value()) {
    f.upper_set_point = std::min(f.upper_set_point, envelope_->MaxSpeedUp(theta));
    f.lower_set_point = std::max(f.lower_set_point, -envelope_->MaxSpeedDown(theta));
  }
  f.tau_max = std::min(prev_max_ + o.bound_rate, VelocityBound(o, f.upper_set_point, theta,
                                                               theta_dot));
  f.tau_min = std::max(prev_min_ - o.bound_rate, VelocityBound(o, f.lower_set_point, theta,
                                                               theta_dot));
  prev_max_ = f.tau_max;
  prev_min_ = f.tau_min;
  if (o.clamp_remembered_bounds) {
    prev_max_ = std::clamp(prev_max_, -o.max_abs_torque, o.max_abs_torque);
    prev_min_ = std::clamp(prev_min_, -o.max_abs_torque, o.max_abs_torque);
  }
  f.requested = base + f.spring + f.damper;
  f.bounds_crossed = f.tau_max < f.tau_min;
  // The printed order: min with tau_max first, then max with tau_min (std::clamp would be
  // undefined for crossed bounds; this order makes tau_min win, as printed).
  double tau = std::max(std::min(f.requested, f.tau_max), f.tau_min);
  if (f.bounds_crossed && o.crossed_bounds_brake) tau = theta_dot > 0.0 ? f.tau_max : f.tau_min;
  tau = std::max(std::min(tau, o.max_abs_torque), -o.max_abs_torque);
  f.applied = tau;
  f.limited = tau != f.requested;
  return f;
}

}  // namespace reps
