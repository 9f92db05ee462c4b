// The robot as the bridge sees it: read the joint, command a torque, move to a start angle, stop.
// Units: radians (theta = 0 upright; the joint's range is (-3/2 pi, 1/2 pi), Fig. 6b), rad/s, N m,
// positive torque accelerates theta positively. Times are on the bridge's Clock (clock.h).
//
// How a real driver plugs in: implement RobotInterface over the robot's own API and register a
// factory under a name; `reps-robot-bridge --robot=<name> --robot_config=<string>` creates it.
//   * ReadJointState(): the newest measured position and velocity from the driver's own servo
//     loop (e.g. a 1 kHz KUKA FRI callback); cache them there, so this call never blocks on I/O.
//   * CommandTorque(tau, ramp): hand the target to the servo loop, which interpolates linearly
//     from the current command to tau over `ramp` (the paper adds the increment smoothly over one
//     control step) and then holds it. Return at once; do not wait for the ramp.
//   * MoveToStart(angle, deadline): switch to the robot's position controller, move to `angle`,
//     wait until at rest, and report the torque needed to hold it there (gravity), which becomes
//     the roll-out's first "previous torque"; switch back to torque control before returning.
//   * EmergencyStop(reason): the robot's own stop (brakes / safe torque off), latched: every later
//     command fails until an operator re-arms the robot outside the bridge. Callable from any
//     thread, never blocks for long, never fails.
//   * SetServoFeedback(options) (optional): run App. C (safety_feedback.h) inside that servo
//     loop, every options.servo_period, on the commanded torque: each tick apply
//     SafetyFeedback::ServoTick(command, theta, theta_dot).applied instead of the command, and
//     call Reset() on it when a move to a start angle ends. SafetyFeedback is plain arithmetic
//     (no allocation, no locks), cheap enough for a 1 kHz callback. The default says
//     Unimplemented, and the bridge then refuses the "servo" preset.
// With the other presets the bridge applies the App. C feedback itself (safety_feedback.h)
// before CommandTorque; the driver should still enforce the motor's own torque and joint
// limits as a second line.
// Implementations must be safe to call from the control-loop thread and EmergencyStop from any.
#ifndef REPS_ROBOT_BRIDGE_ROBOT_INTERFACE_H_
#define REPS_ROBOT_BRIDGE_ROBOT_INTERFACE_H_

#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace reps {

struct SafetyFeedbackOptions;  // robot_bridge/safety_feedback.h

struct JointState {
  double position = 0.0;  // theta, rad
  double velocity = 0.0;  // theta_dot, rad/s
  absl::Time timestamp;   // when measured, on the bridge's clock
};

class RobotInterface {
 public:
  virtual ~RobotInterface() = default;
  virtual absl::StatusOr<JointState> ReadJointState() = 0;
  virtual absl::Status CommandTorque(double torque, absl::Duration ramp) = 0;
  // Returns the holding torque at rest at `angle` (N m). DeadlineExceeded if not at rest in time.
  virtual absl::StatusOr<double> MoveToStart(double angle, absl::Time deadline) = 0;
  virtual void EmergencyStop(std::string_view reason) = 0;
  // Runs App. C in the driver's servo loop from now on (see above); options.in_servo_loop is
  // set. Unimplemented unless the driver overrides it.
  virtual absl::Status SetServoFeedback(const SafetyFeedbackOptions& options);
};

// The control loop's and the offline environment's hand-over: with feedback.in_servo_loop,
// robot.SetServoFeedback(feedback), its error prefixed with what was asked; otherwise OK and
// nothing (the bridge applies the feedback per control step).
absl::Status HandFeedbackToDriver(RobotInterface& robot, const SafetyFeedbackOptions& feedback);

// Creates a driver from a free-form configuration string (the driver defines its syntax).
using RobotFactory =
    std::function<absl::StatusOr<std::unique_ptr<RobotInterface>>(const std::string& config)>;

// A process-wide registry of drivers by name. Thread-safe. Register from main() (or a static
// initialiser in an object file that is linked in; static-library registrations can be dropped).
// AlreadyExists if the name is taken; InvalidArgument for an empty name or factory.
absl::Status RegisterRobotDriver(const std::string& name, RobotFactory factory);
// NotFound (listing the registered names) for an unknown name.
absl::StatusOr<std::unique_ptr<RobotInterface>> CreateRobot(const std::string& name,
                                                            const std::string& config);
std::vector<std::string> RegisteredRobotDrivers();

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_ROBOT_INTERFACE_H_
