// A simulated stand-in for the real robot of Sec. 3.8: a ~1 kg, 0.8 m rod on the last joint of
// an arm, its physics (joint range, velocity limit, torque saturation, friction) and the camera
// that watches it (640 x 480 BGR frames of a red rod on grey, with sensor noise). The robot
// bridge builds the control loop, the App. C feedback and the vision on top; this is only physics
// and rendering, not an Environment. Units: radians, seconds, newton metres, pixels.
// Not thread-safe (one instance per thread); RenderFrame is const and draws noise from the Rng.
//
// Coordinates (Fig. 6b, seen from the camera): theta = 0 upright, clockwise positive in the
// image, hanging is theta = -pi. The joint range is the open interval (-3pi/2, pi/2): the hard
// stop sits at the horizontal position to the right of the pivot, pi/2 == -3pi/2, so the rod can
// reach upright only through the left half (theta rising from -pi through -pi/2).
//
// Physics, integrated with RK4 at sub-steps of at most max_substep:
//   (I_rod + I_drive) theta'' = m g (L/2) sin(theta) + tau - b theta' - f_c tanh(theta' / v_c),
//   + d,
// tau the commanded torque saturated at +-torque_limit, d the external torque of
// SetDisturbanceTorque (0 unless set). The dynamics are deterministic given d; transition noise
// comes from the caller's varying step durations (Sec. 3.8: frame arrival sets the clock) and,
// where the caller draws one, from d (robot_bridge/ SimulatedRobot's process noise).
//
// Faults (latched, like a real drive's safety stop): leaving the joint range (reaching either
// side of the stop) raises kJointLimit with theta clamped at the stop; |theta'| above
// velocity_limit raises kVelocityLimit. Either way the brakes engage at once: theta' = 0, theta
// held, commanded torques ignored, until ClearFault() (or Reset()). A fault is a state of the
// robot, not an error of the call: Advance() still returns OK.
#ifndef REPS_SIM_ROBOT_PENDULUM_H_
#define REPS_SIM_ROBOT_PENDULUM_H_

#include <cmath>
#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/rng.h"
#include "opencv2/core.hpp"

namespace reps {

struct RobotPendulumOptions {
  // --- physics ---
  double rod_mass = 1.0;    // kg (Sec. 3.8: "roughly 1 kg")
  double rod_length = 0.8;  // m (Sec. 3.8: "80 cm"); a uniform rod pivoted at one end
  // Reflected inertia of the wrist joint's rotor, gear and flange (kg m^2). A guess of the order
  // of a harmonic-drive wrist; it slows the free swing (hanging period 2.04 s) so that a
  // swing-up that respects the 4.2 rad/s limit exists (see the tests). Total inertia 0.413.
  double drive_inertia = 0.2;
  double gravity = 9.81;           // m/s^2
  double viscous_friction = 0.05;  // b, N m s / rad
  double coulomb_friction = 0.1;   // f_c, N m (gear friction)
  // The Coulomb term is smoothed as tanh(theta' / v_c) so RK4 sees a smooth right-hand side.
  double coulomb_smoothing_velocity = 0.01;  // v_c, rad/s
  // Torque saturation (N m). Gravity's peak torque m g L/2 is 3.92 N m; a constant torque can
  // swing the rod up from hanging only above 0.7246 * 3.92 = 2.84 N m (without friction), so
  // 2.5 N m forces pumping, while leaving enough to climb against gravity near the top.
  double torque_limit = 2.5;
  double velocity_limit = 4.2;  // rad/s (Sec. 3.8: "less than about 4.2/s")
  double max_substep = 1e-3;    // s, RK4 sub-step bound

  // --- camera ---
  int image_width = 640;
  int image_height = 480;
  // The pivot's pixel (centre of the image, so the rod fits in every pose).
  double pivot_x = 320.0;
  double pivot_y = 240.0;
  double pixels_per_metre = 250.0;  // the 0.8 m rod is 200 px long
  double rod_width = 0.05;          // m (12.5 px): red cardboard on the wooden rod
  double hub_radius = 0.04;         // m: the dark grey flange drawn over the pivot
  // Colours (B, G, R). Grey background and hub are neutral: red - mean brightness = 0.
  int background_level = 128;
  int hub_level = 70;
  int rod_blue = 30, rod_green = 30, rod_red = 190;
  // Per pixel and channel sensor noise (levels of 255), approximately Gaussian (Irwin-Hall sum
  // of four uniform bytes), from the Rng passed to RenderFrame. 0: no noise.
  double noise_std = 4.0;

  absl::Status Validate() const;
};

class RobotPendulum {
 public:
  static constexpr double kUpperLimit = 0.5 * M_PI;   // the stop, seen from the upright side
  static constexpr double kLowerLimit = -1.5 * M_PI;  // the same stop, from the hanging side
  static constexpr double kHanging = -M_PI;

  enum class Fault { kNone, kJointLimit, kVelocityLimit };

  static absl::StatusOr<RobotPendulum> Create(const RobotPendulumOptions& options = {});

  double theta() const { return theta_; }
  double theta_dot() const { return theta_dot_; }
  Fault fault() const { return fault_; }
  double time() const { return time_; }  // simulated seconds advanced so far
  // The torque actually applied during the last Advance (after saturation; 0 while faulted).
  double applied_torque() const { return applied_torque_; }
  const RobotPendulumOptions& options() const { return options_; }
  double inertia() const;         // I_rod + I_drive (kg m^2)
  double gravity_torque() const;  // m g L / 2 (N m)

  // Places the joint (the simulated counterpart of moving the arm to a start pose).
  // InvalidArgument if theta is outside the joint range or |theta'| above the velocity limit.
  // Does not clear a fault.
  absl::Status SetState(double theta, double theta_dot);
  // SetState(theta, 0) and ClearFault(): the start of a roll-out (Sec. 3.8).
  absl::Status Reset(double theta);
  void ClearFault() { fault_ = Fault::kNone; }

  // An external torque on the rod (N m; a disturbance: vibration, cable drag, the holding
  // controller's ripple), added to the drive's saturated torque in every later Advance until
  // changed. Not saturated, not in applied_torque(). InvalidArgument unless finite.
  absl::Status SetDisturbanceTorque(double torque);
  double disturbance_torque() const { return disturbance_torque_; }

  // Changes the drive's saturation (a drive whose servo loop may use more than the commanded
  // torque's limit: robot_bridge/ SimulatedRobot::SetServoFeedback). InvalidArgument unless
  // finite and > 0.
  absl::Status SetTorqueLimit(double torque_limit);

  // Applies `torque` (saturated at +-torque_limit) for `duration` seconds, 0 <= duration <= 10.
  // InvalidArgument for a non-finite torque or a duration out of range.
  absl::Status Advance(double torque, double duration);
  // As Advance, with the commanded torque ramping linearly from `torque_from` to `torque_to`
  // over the interval (Sec. 3.8 adds the torque increment smoothly over a step).
  absl::Status AdvanceRamp(double torque_from, double torque_to, double duration);

  // A camera frame of the current pose: CV_8UC3 (BGR), image_height x image_width.
  cv::Mat RenderFrame(Rng& rng) const;
  // Where the rod's tip is drawn (pixels), for tests and overlays.
  cv::Point2d TipPixel() const;

 private:
  explicit RobotPendulum(const RobotPendulumOptions& options) : options_(options) {}
  double Acceleration(double theta, double theta_dot, double torque) const;
  double Saturate(double torque) const;

  RobotPendulumOptions options_;
  double theta_ = kHanging;
  double theta_dot_ = 0.0;
  double time_ = 0.0;
  double applied_torque_ = 0.0;
  double disturbance_torque_ = 0.0;
  Fault fault_ = Fault::kNone;
};

std::string FaultName(RobotPendulum::Fault fault);

// The robot reward of Sec. 3.8: exp(-(1.5 theta)^2) - 2 (theta - 0.25) [theta > 0.25]
// - 0.0005 a^2, theta the joint angle (not wrapped: the joint is not periodic) and a the
// agent's action (on the robot, the torque increment).
double RobotReward(double theta, double action);

}  // namespace reps

#endif  // REPS_SIM_ROBOT_PENDULUM_H_
