// SimulatedRobot: the RobotInterface of the sim/ robot pendulum (Sec. 3.8), so `--robot=sim`
// runs the bridge without hardware. The physics run on the bridge's Clock: the pendulum's state
// belongs to an instant (sim_time()), and every call first integrates the commanded torque up to
// clock->Now(). With a SteadyClock that is real time; with a ManualClock nothing moves until
// someone advances or sleeps on the clock (the camera's frame waits do), which is the --lockstep
// mode: faster than real time, same code path.
//
// Commands behave like the servo interpolator of robot_interface.h: CommandTorque(tau, ramp)
// ramps linearly from the torque commanded at that instant to tau over `ramp`
// (RobotPendulum::AdvanceRamp), then holds tau; the pendulum saturates it at its torque_limit.
// MoveToStart is a simulated position controller: it takes reset_duration on the clock, leaves
// the rod at rest at the angle and commands (and returns) the holding torque -m g L/2 sin(angle).
// SetServoFeedback makes the drive run App. C at its servo rate, as a real robot's controller
// would (robot_interface.h).
// A drive fault latched by the pendulum (joint stop reached, |theta_dot| > velocity limit)
// brakes the joint; while it is latched CommandTorque and MoveToStart fail with Aborted naming
// the fault, ReadJointState still reports the (braked) joint. EmergencyStop brakes and latches
// too. Both stay until ClearFaults() (the operator re-arming the robot; the offline environment
// does this at every reset). fault_count() counts every fault ever latched (the property test).
// Units: rad, rad/s, N m, seconds. Thread-safe (one mutex); the clock must outlive the robot.
#ifndef REPS_ROBOT_BRIDGE_SIMULATED_ROBOT_H_
#define REPS_ROBOT_BRIDGE_SIMULATED_ROBOT_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/runtime/rng.h"
#include "opencv2/core.hpp"
#include "robot_bridge/clock.h"
#include "robot_bridge/robot_interface.h"
#include "robot_bridge/safety_feedback.h"
#include "sim/robot_pendulum.h"

namespace reps {

struct SimulatedRobotOptions {
  RobotPendulumOptions pendulum;  // physics and camera rendering (sim/robot_pendulum.h)
  // How long the simulated position controller takes to bring the rod to a start angle.
  absl::Duration reset_duration = absl::Seconds(2);
  // Process noise: an external torque on the rod, N(0, disturbance_std^2) N m, drawn anew every
  // disturbance_period of simulated time and held in between (RobotPendulum::
  // SetDisturbanceTorque), while the joint moves; the draws come from disturbance_seed
  // (ReseedDisturbance); MoveToStart draws afresh when it lets the rod go. 0: none, the
  // default, so that the frame timing is the only transition noise as in Sec. 3.8. A real rod
  // is never free of it: with an sd above the gear's Coulomb friction (0.1 N m) a rod at rest
  // near upright on its holding torque falls (the tests).
  double disturbance_std = 0.0;
  absl::Duration disturbance_period = absl::Milliseconds(100);
  uint64_t disturbance_seed = 1;

  // pendulum valid; reset_duration finite and >= 0; disturbance_std finite and >= 0;
  // disturbance_period finite and >= 1 ms.
  absl::Status Validate() const;
};

// Everything about the simulated joint at one instant (tests, the environment's state()).
struct SimulatedJoint {
  double theta = 0.0;
  double theta_dot = 0.0;
  double commanded_torque = 0.0;  // the interpolator's value at sim_time (before saturation)
  RobotPendulum::Fault fault = RobotPendulum::Fault::kNone;
  bool emergency_stopped = false;
  absl::Time sim_time;
};

class SimulatedRobot : public RobotInterface {
 public:
  static absl::StatusOr<std::unique_ptr<SimulatedRobot>> Create(
      const SimulatedRobotOptions& options, Clock* clock);

  // RobotInterface. Joint state timestamps are clock->Now().
  absl::StatusOr<JointState> ReadJointState() override ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status CommandTorque(double torque, absl::Duration ramp) override ABSL_LOCKS_EXCLUDED(mu_);
  absl::StatusOr<double> MoveToStart(double angle, absl::Time deadline) override
      ABSL_LOCKS_EXCLUDED(mu_);
  void EmergencyStop(std::string_view reason) override ABSL_LOCKS_EXCLUDED(mu_);
  // The simulated drive runs App. C every options.servo_period on the interpolated command
  // (SafetyFeedback::ServoTick, the bounds reset by MoveToStart, SetState and ClearFaults) and
  // saturates at options.max_abs_torque, its peak torque, instead of the pendulum's
  // torque_limit; MoveToStart then commands (and returns) the holding torque clamped to
  // +-options.command_limit. For the life of the robot: there is no way back to the plain
  // drive. InvalidArgument unless options.in_servo_loop, the options are valid and
  // max_abs_torque is finite.
  absl::Status SetServoFeedback(const SafetyFeedbackOptions& options) override
      ABSL_LOCKS_EXCLUDED(mu_);

  // Integrates the physics up to `t` (nothing if t <= sim_time()) and renders the pose then:
  // a 640 x 480 BGR frame (RobotPendulum::RenderFrame) with sensor noise from `rng`. The camera's
  // path; InvalidArgument only for a physics error.
  absl::StatusOr<cv::Mat> RenderAt(absl::Time t, Rng& rng) ABSL_LOCKS_EXCLUDED(mu_);
  // Integrates up to `t` without rendering.
  absl::Status AdvanceTo(absl::Time t) ABSL_LOCKS_EXCLUDED(mu_);

  // The joint at the current sim_time (does not integrate).
  SimulatedJoint Peek() const ABSL_LOCKS_EXCLUDED(mu_);
  // Puts the rod at (theta, theta_dot) at clock->Now() with torque commanded constant at
  // `torque` (tests and benchmarks); InvalidArgument outside the joint's range.
  absl::Status SetState(double theta, double theta_dot, double torque) ABSL_LOCKS_EXCLUDED(mu_);
  // The operator re-arms the robot: clears a latched fault and an emergency stop.
  void ClearFaults() ABSL_LOCKS_EXCLUDED(mu_);
  int64_t fault_count() const ABSL_LOCKS_EXCLUDED(mu_);
  // Restarts the disturbance's draws from `seed` at the next integration (the offline
  // environment does this at every reset, from its roll-out's generator). A no-op without a
  // disturbance.
  void ReseedDisturbance(uint64_t seed) ABSL_LOCKS_EXCLUDED(mu_);
  // "joint_limit at theta = ..., theta_dot = ..." of the latest fault; empty if none ever.
  std::string last_fault() const ABSL_LOCKS_EXCLUDED(mu_);

  const SimulatedRobotOptions& options() const { return options_; }
  Clock* clock() const { return clock_; }

 private:
  SimulatedRobot(const SimulatedRobotOptions& options, Clock* clock, RobotPendulum pendulum);

  absl::Status AdvanceLocked(absl::Time t) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // AdvanceLocked with App. C in the servo loop: one constant torque per servo tick.
  absl::Status AdvanceServoLocked(absl::Time t) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Counts and describes a fault the last segment latched (it started at theta, theta_dot with
  // the torque going from -> to); the joint is braked until t.
  void RecordFaultLocked(absl::Time t, double theta, double theta_dot, double from, double to)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Forgets the servo feedback's bounds and starts a new tick at the next integration.
  void ResetServoLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  double CommandAt(absl::Time t) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // With a disturbance: draws a new one if it is due at sim_time_, and returns the end of the
  // current draw's hold; InfiniteFuture() without one.
  absl::Time DisturbanceLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Aborted if a fault or an emergency stop is latched.
  absl::Status CheckArmed() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const SimulatedRobotOptions options_;
  Clock* const clock_;

  mutable absl::Mutex mu_;
  RobotPendulum pendulum_ ABSL_GUARDED_BY(mu_);
  absl::Time sim_time_ ABSL_GUARDED_BY(mu_);
  // The interpolator: from ramp_from_ at ramp_start_ linearly to ramp_to_ at ramp_end_, then
  // ramp_to_.
  double ramp_from_ ABSL_GUARDED_BY(mu_) = 0.0;
  double ramp_to_ ABSL_GUARDED_BY(mu_) = 0.0;
  absl::Time ramp_start_ ABSL_GUARDED_BY(mu_);
  absl::Time ramp_end_ ABSL_GUARDED_BY(mu_);
  bool positioning_ ABSL_GUARDED_BY(mu_) = false;  // inside MoveToStart: the rod is held
  bool estopped_ ABSL_GUARDED_BY(mu_) = false;
  std::string estop_reason_ ABSL_GUARDED_BY(mu_);
  // SetServoFeedback: App. C in the drive's servo loop, the torque it applies until next_tick_.
  std::optional<SafetyFeedback> servo_ ABSL_GUARDED_BY(mu_);
  absl::Duration servo_period_ ABSL_GUARDED_BY(mu_);
  absl::Time next_tick_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
  double servo_torque_ ABSL_GUARDED_BY(mu_) = 0.0;
  // options.disturbance_std > 0: the draws, and when the next one is due.
  Rng disturbance_rng_ ABSL_GUARDED_BY(mu_);
  absl::Time next_disturbance_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
  int64_t fault_count_ ABSL_GUARDED_BY(mu_) = 0;
  std::string last_fault_ ABSL_GUARDED_BY(mu_);
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_SIMULATED_ROBOT_H_
