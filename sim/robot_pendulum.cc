#include "sim/robot_pendulum.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace {

constexpr int kDrawShift = 8;  // 1/256-pixel precision for the polygon and the hub
constexpr double kMaxDuration = 10.0;
// Irwin-Hall: four uniform bytes sum to mean 510 and variance 4 (256^2 - 1) / 12.
constexpr double kByteSumMean = 510.0;
const double kByteSumStd = std::sqrt(4.0 * (256.0 * 256.0 - 1.0) / 12.0);

absl::Status CheckPositive(double v, const char* field) {
  if (!std::isfinite(v) || v <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum ", field, " must be finite and > 0, got ", v));
  }
  return absl::OkStatus();
}

absl::Status CheckNonNegative(double v, const char* field) {
  if (!std::isfinite(v) || v < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum ", field, " must be finite and >= 0, got ", v));
  }
  return absl::OkStatus();
}

absl::Status CheckLevel(int v, const char* field) {
  if (v < 0 || v > 255) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum ", field, " must be in [0, 255], got ", v));
  }
  return absl::OkStatus();
}

cv::Point Fixed(double x, double y) {
  const double s = static_cast<double>(1 << kDrawShift);
  return cv::Point(static_cast<int>(std::lround(x * s)), static_cast<int>(std::lround(y * s)));
}

}  // namespace

absl::Status RobotPendulumOptions::Validate() const {
  for (const auto& [v, field] : {std::pair{rod_mass, "rod_mass"},
                                 {rod_length, "rod_length"},
                                 {gravity, "gravity"},
                                 {coulomb_smoothing_velocity, "coulomb_smoothing_velocity"},
                                 {torque_limit, "torque_limit"},
                                 {velocity_limit, "velocity_limit"},
                                 {max_substep, "max_substep"},
                                 {pixels_per_metre, "pixels_per_metre"},
                                 {rod_width, "rod_width"}}) {
    if (absl::Status s = CheckPositive(v, field); !s.ok()) return s;
  }
  for (const auto& [v, field] : {std::pair{drive_inertia, "drive_inertia"},
                                 {viscous_friction, "viscous_friction"},
                                 {coulomb_friction, "coulomb_friction"},
                                 {hub_radius, "hub_radius"},
                                 {noise_std, "noise_std"}}) {
    if (absl::Status s = CheckNonNegative(v, field); !s.ok()) return s;
  }
  if (max_substep > 0.1) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum max_substep must be <= 0.1 s, got ", max_substep));
  }
  if (image_width < 16 || image_width > 8192 || image_height < 16 || image_height > 8192) {
    return absl::InvalidArgumentError(absl::StrCat("robot pendulum image size must be in ",
                                                   "[16, 8192]^2, got ", image_width, " x ",
                                                   image_height));
  }
  if (!(pivot_x >= 0.0 && pivot_x < image_width && pivot_y >= 0.0 && pivot_y < image_height)) {
    return absl::InvalidArgumentError(absl::StrCat("robot pendulum pivot (", pivot_x, ", ", pivot_y,
                                                   ") must lie inside the image"));
  }
  for (const auto& [v, field] : {std::pair{background_level, "background_level"},
                                 {hub_level, "hub_level"},
                                 {rod_blue, "rod_blue"},
                                 {rod_green, "rod_green"},
                                 {rod_red, "rod_red"}}) {
    if (absl::Status s = CheckLevel(v, field); !s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::StatusOr<RobotPendulum> RobotPendulum::Create(const RobotPendulumOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  return RobotPendulum(options);
}

double RobotPendulum::inertia() const {
  return options_.rod_mass * options_.rod_length * options_.rod_length / 3.0 +
         options_.drive_inertia;
}

double RobotPendulum::gravity_torque() const {
  return options_.rod_mass * options_.gravity * 0.5 * options_.rod_length;
}

absl::Status RobotPendulum::SetTorqueLimit(double torque_limit) {
  if (!std::isfinite(torque_limit) || !(torque_limit > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RobotPendulum::SetTorqueLimit: torque_limit is ", torque_limit,
        "; it must be finite and > 0"));
  }
  options_.torque_limit = torque_limit;
  return absl::OkStatus();
}

absl::Status RobotPendulum::SetDisturbanceTorque(double torque) {
  if (!std::isfinite(torque)) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum disturbance torque must be finite, got ", torque));
  }
  disturbance_torque_ = torque;
  return absl::OkStatus();
}

double RobotPendulum::Saturate(double torque) const {
  return std::clamp(torque, -options_.torque_limit, options_.torque_limit);
}

double RobotPendulum::Acceleration(double theta, double theta_dot, double torque) const {
  const double friction =
      options_.viscous_friction * theta_dot +
      options_.coulomb_friction * std::tanh(theta_dot / options_.coulomb_smoothing_velocity);
  return (gravity_torque() * std::sin(theta) + torque + disturbance_torque_ - friction) /
         inertia();
}

absl::Status RobotPendulum::SetState(double theta, double theta_dot) {
  if (!std::isfinite(theta) || !(theta > kLowerLimit && theta < kUpperLimit)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "robot pendulum theta must be inside the joint range (-3pi/2, pi/2), got ", theta));
  }
  if (!std::isfinite(theta_dot) || std::abs(theta_dot) > options_.velocity_limit) {
    return absl::InvalidArgumentError(absl::StrCat("robot pendulum theta_dot must be within +-",
                                                   options_.velocity_limit, " rad/s, got ",
                                                   theta_dot));
  }
  theta_ = theta;
  theta_dot_ = theta_dot;
  return absl::OkStatus();
}

absl::Status RobotPendulum::Reset(double theta) {
  if (absl::Status s = SetState(theta, 0.0); !s.ok()) return s;
  ClearFault();
  applied_torque_ = 0.0;
  return absl::OkStatus();
}

absl::Status RobotPendulum::Advance(double torque, double duration) {
  return AdvanceRamp(torque, torque, duration);
}

absl::Status RobotPendulum::AdvanceRamp(double torque_from, double torque_to, double duration) {
  if (!std::isfinite(torque_from) || !std::isfinite(torque_to)) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot pendulum torque must be finite, got ", torque_from, " -> ", torque_to));
  }
  if (!std::isfinite(duration) || duration < 0.0 || duration > kMaxDuration) {
    return absl::InvalidArgumentError(absl::StrCat("robot pendulum duration must be in [0, ",
                                                   kMaxDuration, "] s, got ", duration));
  }
  if (duration == 0.0) return absl::OkStatus();
  const int n = static_cast<int>(std::ceil(duration / options_.max_substep));
  const double h = duration / n;
  const double slope = (torque_to - torque_from) / duration;
  auto torque_at = [&](double t) { return Saturate(torque_from + slope * t); };
  double applied_sum = 0.0;
  for (int i = 0; i < n; ++i) {
    const double t0 = i * h;
    if (fault_ != Fault::kNone) continue;  // braked: the joint holds, torque ignored
    const double tau0 = torque_at(t0);
    const double tau_mid = torque_at(t0 + 0.5 * h);
    const double tau1 = torque_at(t0 + h);
    applied_sum += (tau0 + 4.0 * tau_mid + tau1) / 6.0;
    const double th = theta_;
    const double w = theta_dot_;
    const double k1t = w;
    const double k1w = Acceleration(th, w, tau0);
    const double k2t = w + 0.5 * h * k1w;
    const double k2w = Acceleration(th + 0.5 * h * k1t, k2t, tau_mid);
    const double k3t = w + 0.5 * h * k2w;
    const double k3w = Acceleration(th + 0.5 * h * k2t, k3t, tau_mid);
    const double k4t = w + h * k3w;
    const double k4w = Acceleration(th + h * k3t, k4t, tau1);
    theta_ = th + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
    theta_dot_ = w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
    if (theta_ >= kUpperLimit || theta_ <= kLowerLimit) {
      theta_ = std::clamp(theta_, kLowerLimit, kUpperLimit);
      theta_dot_ = 0.0;
      fault_ = Fault::kJointLimit;
    } else if (std::abs(theta_dot_) > options_.velocity_limit) {
      theta_dot_ = 0.0;
      fault_ = Fault::kVelocityLimit;
    }
  }
  time_ += duration;
  applied_torque_ = applied_sum / n;  // the mean over the interval (0 for braked sub-steps)
  return absl::OkStatus();
}

cv::Point2d RobotPendulum::TipPixel() const {
  const double len = options_.rod_length * options_.pixels_per_metre;
  // Image y points down; clockwise theta from "up" turns the rod to the right.
  return {options_.pivot_x + len * std::sin(theta_), options_.pivot_y - len * std::cos(theta_)};
}

cv::Mat RobotPendulum::RenderFrame(Rng& rng) const {
  const RobotPendulumOptions& o = options_;
  const int bg = o.background_level;
  cv::Mat frame(o.image_height, o.image_width, CV_8UC3, cv::Scalar(bg, bg, bg));

  const cv::Point2d tip = TipPixel();
  const double half_width = 0.5 * o.rod_width * o.pixels_per_metre;
  const double nx = std::cos(theta_) * half_width;  // normal to the rod, in pixels
  const double ny = std::sin(theta_) * half_width;
  const std::vector<cv::Point> rod = {Fixed(o.pivot_x + nx, o.pivot_y + ny),
                                      Fixed(tip.x + nx, tip.y + ny), Fixed(tip.x - nx, tip.y - ny),
                                      Fixed(o.pivot_x - nx, o.pivot_y - ny)};
  cv::fillConvexPoly(frame, rod, cv::Scalar(o.rod_blue, o.rod_green, o.rod_red), cv::LINE_AA,
                     kDrawShift);
  if (o.hub_radius > 0.0) {
    cv::circle(frame, Fixed(o.pivot_x, o.pivot_y),
               static_cast<int>(std::lround(o.hub_radius * o.pixels_per_metre * (1 << kDrawShift))),
               cv::Scalar(o.hub_level, o.hub_level, o.hub_level), cv::FILLED, cv::LINE_AA,
               kDrawShift);
  }

  if (o.noise_std > 0.0) {
    // Two noise values per 64-bit draw keep a 640 x 480 x 3 frame at ~0.5 M draws; the offset
    // of each byte sum is tabulated (pixels are integers, so rounding the offset alone is exact).
    const double gain = o.noise_std / kByteSumStd;
    int offset[1021];
    for (int sum = 0; sum <= 1020; ++sum) {
      offset[sum] = static_cast<int>(std::lround(gain * (sum - kByteSumMean)));
    }
    uint8_t* p = frame.ptr<uint8_t>(0);  // a freshly allocated Mat is continuous
    const size_t count = frame.total() * frame.elemSize();
    uint64_t bits = 0;
    for (size_t i = 0; i < count; ++i) {
      if ((i & 1) == 0) bits = rng.NextU64();
      const uint64_t b = (i & 1) ? bits >> 32 : bits;
      const int sum = static_cast<int>((b & 0xFF) + ((b >> 8) & 0xFF) + ((b >> 16) & 0xFF) +
                                       ((b >> 24) & 0xFF));
      p[i] = static_cast<uint8_t>(std::clamp(p[i] + offset[sum], 0, 255));
    }
  }
  return frame;
}

std::string FaultName(RobotPendulum::Fault fault) {
  switch (fault) {
    case RobotPendulum::Fault::kNone:
      return "none";
    case RobotPendulum::Fault::kJointLimit:
      return "joint_limit";
    case RobotPendulum::Fault::kVelocityLimit:
      return "velocity_limit";
  }
  return "unknown";
}

double RobotReward(double theta, double action) {
  const double upright = std::exp(-(1.5 * theta) * (1.5 * theta));
  const double limit = theta > 0.25 ? 2.0 * (theta - 0.25) : 0.0;
  return upright - limit - 0.0005 * action * action;
}

}  // namespace reps
