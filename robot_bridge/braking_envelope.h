// A braking envelope for a pendulum on a joint with one stop: the fastest speed, as a function
// of the joint angle and the direction of motion, from which braking with a given torque brings
// the rod to rest before the stop without ever exceeding a speed cap. Not part of Appendix C:
// App. C's velocity set-points (3.85 / -3.7 rad/s) are the same at every angle, and on the
// simulated robot (2.5 N m motor, gravity up to 3.9 N m) no constant set-point is both safe
// (the rod cannot be stopped once it moves fast toward the stop, or falls from upright) and
// loose enough for a 50-step swing-up (robot_bridge/README.md). The envelope makes the
// set-point depend on the angle: loose where the brake can still win, tight where it cannot.
//
// Model: theta = 0 upright, I theta'' = tau + G sin(theta), the stop at both ends of
// [lower_stop, upper_stop] (one physical stop seen from both sides). Moving with speed s in
// direction d (+1: theta increasing) under full braking tau = -d * brake_torque,
//   d(s^2)/dx = 2 (G d sin(theta) - brake_torque) / I        (x: distance along the motion),
// integrated backwards from rest at stop -/+ stop_margin, capped at speed_cap, never below 0.
// Where gravity beats the brake on the way to the stop the envelope is 0: a rod there reaches
// the stop whatever the motor does, and the envelope asks for the strongest brake it has.
//
// Immutable after Create(); thread-safe.
#ifndef REPS_ROBOT_BRIDGE_BRAKING_ENVELOPE_H_
#define REPS_ROBOT_BRIDGE_BRAKING_ENVELOPE_H_

#include <vector>

#include "absl/status/statusor.h"

namespace reps {

struct BrakingEnvelopeOptions {
  double inertia = 0.0;         // kg m^2 about the joint (> 0)
  double gravity_torque = 0.0;  // G = m g L/2 (N m, >= 0)
  double brake_torque = 0.0;    // N m the envelope counts on (> 0; below the motor's, for margin)
  double speed_cap = 0.0;       // rad/s never exceeded while braking (> 0)
  double stop_margin = 0.0;     // rad before the stop where the rod must be at rest (>= 0)
  double lower_stop = -1.5 * 3.14159265358979323846;  // rad
  double upper_stop = 0.5 * 3.14159265358979323846;   // rad
  double resolution = 1e-3;     // rad between tabulated angles (> 0)
  // Control delay (s, >= 0): a controller that acts every step sees the speed only that often,
  // and in the meantime the motor (motor_torque, N m) and gravity may speed the rod up. The
  // speeds returned are lowered by reaction_time * max(0, motor_torque + G d sin(theta)) / I,
  // the worst gain along the motion before the brake acts. 0: no delay.
  double reaction_time = 0.0;
  double motor_torque = 0.0;
};

class BrakingEnvelope {
 public:
  // InvalidArgument naming the field for non-finite or out-of-range values (see above), or a
  // margin that leaves no room between the stops.
  static absl::StatusOr<BrakingEnvelope> Create(const BrakingEnvelopeOptions& options);

  // The largest safe speed (>= 0, rad/s) at `theta` while moving toward the upper stop
  // (theta' > 0) or toward the lower stop (theta' < 0). Outside the range: 0.
  double MaxSpeedUp(double theta) const { return WithDelay(Lookup(up_, theta), theta, +1); }
  double MaxSpeedDown(double theta) const { return WithDelay(Lookup(down_, theta), theta, -1); }

  const BrakingEnvelopeOptions& options() const { return options_; }

 private:
  explicit BrakingEnvelope(const BrakingEnvelopeOptions& options) : options_(options) {}
  double Lookup(const std::vector<double>& table, double theta) const;
  double WithDelay(double speed, double theta, int direction) const;

  BrakingEnvelopeOptions options_;
  double step_ = 0.0;        // rad between table entries
  std::vector<double> up_;   // speed at lower_stop + i * step_
  std::vector<double> down_;
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_BRAKING_ENVELOPE_H_
