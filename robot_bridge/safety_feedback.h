// The joint-limit and velocity-limit feedback of Appendix C: turns the policy's torque increment
// u into the torque actually applied,
//   tau(t+1) = max(min(tau(t) + u + tau_s(t) + tau_d(t), tau_max(t)), tau_min(t)),
// with a spring term tau_s and a damper term tau_d inside the regions theta < -5/4 pi and
// theta > 1/4 pi (the joint limit sits at 1/2 pi == -3/2 pi), and torque bounds that keep the
// velocity inside its limit and may relax by only 0.05 per control step:
//   tau_max(t) = min(tau_max(t-1) + 0.05, 20 (3.85 - theta_dot) + 4.5 cos theta)
//   tau_min(t) = max(tau_min(t-1) - 0.05, 20 (-3.7 - theta_dot) + 4.5 cos theta).
// Units: radians, rad/s, N m; theta = 0 is upright and positive torque accelerates theta
// positively (the spring and the velocity bounds are only restoring under that convention).
// "Time step" is the control step: Apply() is called once per step. Before the first step after
// Reset() the previous bounds are taken as +/- infinity, so the first bounds are the velocity
// bounds alone. Because tau(t) is the previously *applied* torque, the feedback terms accumulate
// from step to step while the joint stays inside a region (the published form; integral-like).
//
// The damper's published sign/condition pairs disagree with each other: the upper branch,
// 0.3 (1/4 pi - theta) theta_dot for theta_dot < 0, opposes the motion (dissipates while the joint
// leaves the region), while the lower branch, 0.3 (-5/4 pi - theta) theta_dot for theta_dot > 0,
// pushes along the motion (adds energy while leaving). At least one is a typo. DamperMode selects
// the reading; see DamperMode below. The default is the one the text describes ("the feedback has
// to be higher when the pendulum has a high velocity"): a damper that opposes motion *toward* the
// limit, -0.3 * depth * theta_dot, which always has the spring's sign.
//
// Where it runs: the bridge's control step (Apply, the default), or the drive's servo loop
// (in_servo_loop: ServoTick every servo_period on the commanded torque, the bridge's Apply then
// only accumulating increments into that command). At 10 Hz the printed constants do not keep
// the simulated drive safe; in a 1 ms servo loop with the drive's own torque behind them, and a
// braking envelope near the stops, they do (README "App. C in the drive's servo loop").
//
// Not thread-safe (holds the previous bounds); one instance per control loop (and one in the
// drive's servo loop).
#ifndef REPS_ROBOT_BRIDGE_SAFETY_FEEDBACK_H_
#define REPS_ROBOT_BRIDGE_SAFETY_FEEDBACK_H_

#include <limits>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "robot_bridge/braking_envelope.h"
#include "sim/robot_pendulum.h"

namespace reps {

enum class DamperMode {
  // tau_d = -gain * depth * theta_dot while moving toward the limit (theta < lower and
  // theta_dot < 0, or theta > upper and theta_dot > 0), 0 otherwise; depth = distance past the
  // threshold (>= 0). Always adds to the spring's restoring torque.
  kOpposeApproach,
  // Appendix C as printed: gain (lower - theta) theta_dot if theta < lower and theta_dot > 0;
  // gain (upper - theta) theta_dot if theta > upper and theta_dot < 0; 0 otherwise.
  kAsPublished,
};

struct SafetyFeedbackOptions {
  double lower_threshold = -1.25 * 3.14159265358979323846;  // -5/4 pi: lower feedback region
  double upper_threshold = 0.25 * 3.14159265358979323846;   //  1/4 pi: upper feedback region
  double spring_gain = 15.0;   // N m / rad past the threshold
  double damper_gain = 0.3;    // N m / (rad * rad/s)
  DamperMode damper_mode = DamperMode::kOpposeApproach;
  double bound_rate = 0.05;      // N m per step the bounds may relax (grow apart) at most
  double velocity_gain = 20.0;   // N m / (rad/s) in the velocity bounds
  double max_velocity = 3.85;    // rad/s in tau_max
  double min_velocity = -3.7;    // rad/s in tau_min
  double gravity_gain = 4.5;     // N m: the 4.5 cos(theta) term of both bounds
  // Not printed in App. C (0 there): the bounds' gravity term is gravity_gain cos(theta +
  // gravity_phase). With theta = 0 upright the rod's gravity torque is m g L/2 sin(theta), and
  // 4.5 N m is about the rod's m g L/2, so the printed cos(theta) looks like a gravity
  // compensation written in a joint coordinate 90 degrees away; gravity_phase = pi/2 gives
  // -gravity_gain sin(theta), the compensation in Fig. 6b's coordinates. See README.
  double gravity_phase = 0.0;    // rad
  // Not in Appendix C: an optional symmetric motor limit |tau| <= max_abs_torque applied after
  // the bounds. Infinity (the default) disables it.
  double max_abs_torque = std::numeric_limits<double>::infinity();
  // Not in Appendix C: a braking envelope (braking_envelope.h) that lowers the velocity
  // set-points where the brake could not stop the rod before the stop or under the speed cap:
  // tau_max uses min(max_velocity, envelope.MaxSpeedUp(theta)) and tau_min
  // max(min_velocity, -envelope.MaxSpeedDown(theta)). Unset (the default): App. C's constant
  // set-points.
  std::optional<BrakingEnvelopeOptions> envelope;
  // Not in Appendix C: remember tau_max / tau_min clamped to +-max_abs_torque. A bound beyond
  // the motor's range limits nothing now, but remembered unclamped it takes many bound_rate
  // steps to relax, and meanwhile it can push the rod (crossed bounds give tau_min). Needed
  // with an envelope, whose zero set-points near the stop make bounds of 20 |theta_dot| N m.
  bool clamp_remembered_bounds = false;
  // Not in Appendix C: when the bounds cross (tau_max < tau_min), apply the one that brakes the
  // current motion (tau_max while theta_dot > 0, tau_min otherwise) instead of the printed
  // order's tau_min. A bound left high by a fast approach to one stop otherwise keeps pushing
  // the rod along its rebound, past the speed limit.
  bool crossed_bounds_brake = false;
  // Where the feedback runs (not printed in App. C; its constants decide it, README "App. C in
  // the drive's servo loop"). false (the default): once per control step in the bridge, on
  // tau_prev + u as printed (Apply). true: in the drive's own servo loop, every servo_period,
  // on the torque the bridge commands (ServoTick; RobotInterface::SetServoFeedback), and the
  // bridge's Apply only accumulates the policy's increments into that command,
  // c = clamp(tau_prev + u, -command_limit, command_limit). The bounds then relax by
  // bound_rate per servo tick, and max_abs_torque is the drive's peak torque, which the spring,
  // damper and bounds may use beyond command_limit.
  bool in_servo_loop = false;
  double servo_period = 1e-3;  // s, in (0, 0.1] (in_servo_loop only)
  double command_limit = std::numeric_limits<double>::infinity();  // N m, > 0 (in_servo_loop)

  // Finite values, lower_threshold < upper_threshold, gains >= 0, bound_rate > 0,
  // min_velocity < max_velocity, max_abs_torque > 0 (may be +inf), servo_period in (0, 0.1],
  // command_limit > 0 (may be +inf).
  absl::Status Validate() const;
};

// App. C's form with constants for the simulated robot (sim/robot_pendulum.h: 2.5 N m motor,
// 0.41 kg m^2, velocity limit 4.2 rad/s) when the feedback runs once per ~10 Hz control step, as
// the bridge does. With the paper's constants there, about half of all vigorous random roll-outs
// end in a drive fault (README "App. C on the simulated robot"); these change only constants:
//   max_abs_torque = motor_limit  the applied (and remembered) torque is what the motor gives,
//                                 so the feedback terms do not wind up far beyond it;
//   bound_rate = 1 N m per step   the bounds relax within ~0.5 s instead of tens of seconds;
//   max/min_velocity = +-2 rad/s  margin for one step of gravity (up to 3.9 N m) beating the
//                                 2.5 N m brake, plus the ramp's delay;
//   gravity_phase = pi/2          the 4.5 N m term becomes -4.5 sin(theta): gravity compensation
//                                 in Fig. 6b's coordinates (braking starts earlier where gravity
//                                 accelerates the fall).
// Spring, damper and thresholds keep the paper's values.
SafetyFeedbackOptions SimTunedFeedbackOptions(double motor_limit = 2.5);
// "sim-envelope": SimTunedFeedbackOptions(motor_limit) with the paper's set-points (3.85 / -3.7
// rad/s) made safe by a braking envelope for the rod (`inertia`, `gravity_torque` = m g L/2):
// braking counted at 80 % of the motor, a speed cap of 3.9 rad/s, rest 0.15 rad before the stop,
// and a reaction time of 0.2 s (the speed is seen once per 0.1 s step and a new command ramps
// over the next one), plus remembered bounds clamped to the motor and crossed bounds resolved
// toward braking. Where the brake can win the set-points are App. C's less the reaction
// allowance (~2.7 rad/s through hanging); approaching upright from below they fall to ~0.6
// rad/s, and where gravity beats the brake on the way to the stop (past ~0.5 rad on the stop
// side, and falling from upright) to 0. Measured (robot_bridge/README.md): no drive fault over
// the property test's 1500 adversarial roll-outs, and a fault-free swing-up and hold within 50
// steps exists from 6 of the 10 start angles (sim-tuned: 0).
SafetyFeedbackOptions SimEnvelopeFeedbackOptions(double inertia, double gravity_torque,
                                                 double motor_limit = 2.5);
// The drive's peak torque the "servo" preset lets App. C's terms use (N m): enough for the
// spring at the stop (15 N m/rad * pi/4 = 11.8 N m) plus the damper; a KUKA LWR's wrist joint
// gives about 40.
inline constexpr double kServoDrivePeakTorque = 20.0;
// "servo": App. C with the printed constants (SafetyFeedbackOptions{}'s), run in the drive's
// 1 ms servo loop on the commanded torque, which the policy's increments move within
// +-rod.torque_limit (the motor limit that rules out a direct swing-up); the spring, damper and
// velocity bounds may use the drive's peak torque kServoDrivePeakTorque. One addition: a
// braking envelope (braking_envelope.h) for `rod` (its inertia and m g L/2) counting on half
// that peak, with no reaction time, lowers the set-points near the stops only. Without it
// App. C's spring (at most 11.8 N m at the stop) cannot stop a rod that comes over the top at
// the set-point speed with the motor pushing: 399 of the property test's 1500 adversarial
// roll-outs hit the stop (README). Remembered bounds are not clamped and crossed bounds keep
// the printed order (sim-envelope changes both): per 1 ms tick the bounds relax by bound_rate,
// 50 N m/s, so a bound left at -80 N m by a fast approach has relaxed to 0 within 1.6 s, and the
// property test finds no fault with the printed behaviour.
// `rod`'s own error if it is invalid.
absl::StatusOr<SafetyFeedbackOptions> ServoFeedbackOptions(const RobotPendulumOptions& rod = {});
// "paper" (SafetyFeedbackOptions{}) | "sim-tuned" (SimTunedFeedbackOptions) | "sim-envelope"
// (SimEnvelopeFeedbackOptions) | "servo" (ServoFeedbackOptions), the sim presets built for
// `rod` (sim/robot_pendulum.h: its torque_limit is the motor limit, for "servo" the command
// limit; its inertia and m g L/2 shape the envelope; the default is the simulated robot).
// InvalidArgument naming the value otherwise, or `rod`'s own error.
absl::StatusOr<SafetyFeedbackOptions> FeedbackPreset(const std::string& name,
                                                     const RobotPendulumOptions& rod = {});

// One line for logs: the motor limit (if any), the velocity set-points and the envelope's
// braking torque and cap (if any), e.g. "motor limit 2.5 N m, set-points -3.7 / 3.85 rad/s,
// braking envelope (2 N m, cap 3.9 rad/s)".
std::string DescribeFeedback(const SafetyFeedbackOptions& o);

// Everything one Apply() computed, for logging, the live view and the tests.
struct FeedbackTerms {
  double spring = 0.0;     // tau_s
  double damper = 0.0;     // tau_d
  double tau_max = 0.0;    // bound after the rate limit
  double tau_min = 0.0;
  // tau_prev + u (or the servo command) + tau_s + tau_d, before the bounds
  double requested = 0.0;
  double applied = 0.0;    // the torque to command (in_servo_loop's Apply: the command c)
  bool limited = false;    // the bounds (or max_abs_torque) changed the requested torque
  bool bounds_crossed = false;  // tau_max < tau_min: the printed order (min, then max) gives tau_min
  double upper_set_point = 0.0;  // rad/s in tau_max: max_velocity, or lower with an envelope
  double lower_set_point = 0.0;  // rad/s in tau_min
};

// The terms as pure functions of the state (exposed for tests and the simulated environment).
double SpringTorque(const SafetyFeedbackOptions& o, double theta);
double DamperTorque(const SafetyFeedbackOptions& o, double theta, double theta_dot);
// The unrate-limited velocity bounds: velocity_gain (max_velocity - theta_dot) + gravity_gain
// cos(theta + gravity_phase), and the same with min_velocity.
double VelocityUpperBound(const SafetyFeedbackOptions& o, double theta, double theta_dot);
double VelocityLowerBound(const SafetyFeedbackOptions& o, double theta, double theta_dot);
// The same with an explicit set-point (rad/s) in place of max_velocity / min_velocity.
double VelocityBound(const SafetyFeedbackOptions& o, double set_point, double theta,
                     double theta_dot);

class SafetyFeedback {
 public:
  static absl::StatusOr<SafetyFeedback> Create(const SafetyFeedbackOptions& options);

  // Forgets the previous bounds (start of a roll-out, after a reset).
  void Reset();
  // One control step: the torque to command given the previously commanded torque, the
  // policy's increment u and the joint state measured now. Without in_servo_loop, App. C on
  // tau_prev + u (updates the previous bounds); with it, only the command
  // clamp(tau_prev + u, +-command_limit) (spring and damper 0, bounds +-command_limit): the
  // drive applies App. C to it in ServoTick.
  FeedbackTerms Apply(double tau_prev, double u, double theta, double theta_dot);
  // One servo tick of the drive (in_servo_loop): App. C on the commanded torque,
  //   clamp(command + tau_s + tau_d, tau_min, tau_max), then +-max_abs_torque,
  // the bounds relaxing by bound_rate per tick. The same terms as Apply's App. C with
  // tau_prev + u = command. Updates the previous bounds.
  FeedbackTerms ServoTick(double command, double theta, double theta_dot);

  const SafetyFeedbackOptions& options() const { return options_; }

 private:
  SafetyFeedback(const SafetyFeedbackOptions& options, std::optional<BrakingEnvelope> envelope)
      : options_(options), envelope_(std::move(envelope)) {}

  // App. C on `base` (tau_prev + u, or the servo command).
  FeedbackTerms AppendixC(double base, double theta, double theta_dot);

  SafetyFeedbackOptions options_;
  std::optional<BrakingEnvelope> envelope_;
  double prev_max_ = std::numeric_limits<double>::infinity();
  double prev_min_ = -std::numeric_limits<double>::infinity();
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_SAFETY_FEEDBACK_H_
