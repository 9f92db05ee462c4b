// The robot swing-up of Sec. 3.8 as an offline Environment ("robot") for the experiment runner:
// the bridge's own pipeline on a lockstep SimulatedRig (simulated_camera.h). Reset() moves the
// rod to one of the ten start angles at rest (the index drawn from the Rng) and restarts the
// camera's schedule with a seed drawn from the Rng; Step(u) reads the joint, passes the torque
// increment u through the App. C feedback (safety_feedback.h), commands the result ramped over
// the nominal control period, waits for the third camera frame from now (so a step lasts three
// jittered frame intervals, about 100 +- 6 ms: the paper's transition noise) and builds the next
// observation with BuildObservation (control_loop.h), exactly as the control loop does.
//
// Observations: kVision, the 601 numbers of Fig. 7, bandwidth groups {0: the 300 image pixels,
// 1: the 300 difference pixels, 2: tau_prev} (Sec. 3.8 ties each image's bandwidths); kJoints,
// [theta, theta_dot, tau_prev], one group each. No dim is periodic: the joint range is < 2 pi.
// Action: the torque increment u in N m per control step, bounded by |u| <= max_increment.
// Reward: RobotReward(theta, u) (Sec. 3.8) with theta measured when u is chosen. Roll-outs have
// exactly 50 steps (Termination::kFixedLength); gamma = 0.98 is the learner's discount.
// Randomness: Reset() takes exactly two values from the Rng (three with robot.disturbance_std >
// 0: the disturbance's seed), Step() none, so roll-outs with the same seed see the same start
// angle, frame timing, sensor noise and disturbance whatever the policy does.
// Feedback constants: the paper's by default; with them about half of all vigorous random
// roll-outs on this simulated motor end in a drive fault (joint stop or velocity limit), with
// SimTunedFeedbackOptions() none did in the property test (safety_feedback.h, README). A fault
// brakes the joint until the next Reset(); state() shows it, fault_count() counts it.
// Not thread-safe; Clone() for other threads.
#ifndef REPS_ROBOT_BRIDGE_ROBOT_ENVIRONMENT_H_
#define REPS_ROBOT_BRIDGE_ROBOT_ENVIRONMENT_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/preprocessor.h"
#include "robot_bridge/safety_feedback.h"
#include "robot_bridge/simulated_camera.h"
#include "robot_bridge/simulated_robot.h"
#include "sim/environment.h"

namespace reps {

struct RobotEnvironmentOptions {
  ObservationKind observation = ObservationKind::kVision;
  PreprocessorOptions preprocessor;  // Fig. 7 (used by kVision)
  // App. C with the paper's constants; FeedbackPreset("servo") for learning runs (the registered
  // "robot" environment's default since 2026-12-24; "sim-envelope" before).
  SafetyFeedbackOptions feedback;
  // sim/robot_pendulum.h physics and rendering; robot.disturbance_seed is ignored (every Reset()
  // draws one).
  SimulatedRobotOptions robot;
  // Frame rate and jitter; the seed is ignored (every Reset() draws one); render is forced to
  // what the observation needs (off for kJoints).
  SimulatedCameraOptions camera;
  int frames_per_step = 3;   // a control step every third frame (~10 Hz)
  int steps_per_rollout = 50;
  std::vector<double> start_angles = DefaultStartAngles();  // -pi + {-0.45, ..., 0.45}
  // |u| <= max_increment N m per step. 1 N m lets the torque cross the motor's +-2.5 N m range
  // in five steps (half a second, a quarter of the 2 s swing period), fast enough to pump
  // energy, while the jerk penalty 0.0005 u^2 stays small against the reward's scale of 1.
  double max_increment = 1.0;
  double gamma = 0.98;

  // Sub-options valid; frames_per_step, steps_per_rollout >= 1; >= 1 start angle, each inside
  // the joint range and outside the App. C feedback regions; max_increment finite > 0;
  // gamma in (0, 1].
  absl::Status Validate() const;
};

// "vision" | "joints" (the experiment config's observation mode); InvalidArgument otherwise.
absl::StatusOr<ObservationKind> ParseObservationKind(const std::string& name);

class RobotEnvironment : public Environment {
 public:
  static absl::StatusOr<std::unique_ptr<RobotEnvironment>> Create(
      const RobotEnvironmentOptions& options);

  std::string name() const override { return "robot"; }
  int observation_dim() const override;
  std::vector<bool> periodic() const override;
  std::vector<int> bandwidth_groups() const override;
  ActionBounds action_bounds() const override;
  double gamma() const override { return options_.gamma; }
  Termination termination() const override;

  Eigen::VectorXd Reset(Rng& rng) override;
  StepResult Step(const Eigen::VectorXd& action, Rng& rng) override;
  // [theta, theta_dot, tau_prev (the torque last commanded, N m), fault (0 none, 1 joint limit,
  // 2 velocity limit)], at the latest control step.
  Eigen::VectorXd state() const override;
  std::unique_ptr<Environment> Clone() const override;

  // Drive faults latched since Create() (the property test's measure).
  int64_t fault_count() const { return rig_.robot->fault_count(); }
  std::string last_fault() const { return rig_.robot->last_fault(); }
  // The App. C terms of the latest step (for tests and plots).
  const FeedbackTerms& last_feedback() const { return last_feedback_; }
  // The first internal error (robot or camera); OK in every valid use. Reset/Step keep going.
  const absl::Status& status() const { return status_; }
  const RobotEnvironmentOptions& options() const { return options_; }
  SimulatedRobot& robot() { return *rig_.robot; }
  Clock& clock() { return *rig_.clock; }

 private:
  RobotEnvironment(const RobotEnvironmentOptions& options, SimulatedRig rig,
                   Preprocessor preprocessor, SafetyFeedback feedback);
  // Waits for the frame `frames` after the current one and builds its observation.
  Eigen::VectorXd Observe(int frames);
  void Record(const absl::Status& s);

  const RobotEnvironmentOptions options_;
  SimulatedRig rig_;
  Preprocessor preprocessor_;
  SafetyFeedback feedback_;
  absl::Duration control_period_;
  bool started_ = false;
  double tau_prev_ = 0.0;
  int64_t sequence_ = 0;  // the current control frame
  JointState joint_;      // measured at the current control frame
  FeedbackTerms last_feedback_;
  absl::Status status_;
};

// The "robot" environment with the named observation mode ("vision" | "joints") over `base`.
absl::StatusOr<std::unique_ptr<Environment>> MakeRobotEnvironment(
    const std::string& observation, const RobotEnvironmentOptions& base = {});

// Registers "robot" with sim/environments.h's MakeEnvironment (for reps-experiment), once per
// process (later calls are no-ops). Its init is
// "OBSERVATION[:FEEDBACK[:STARTS[:JITTER[:SCALE[:DISTURBANCE]]]]]":
// observation vision (the default) | joints, feedback a FeedbackPreset name (servo: App. C in
// the simulated drive's servo loop, SimulatedRobot::SetServoFeedback), default "servo" (App.
// C's constants where they hold: the drive safe and the swing-up robust to the frame timing;
// robot_bridge/README.md; "sim-envelope" until 2026-12-24), the start angles (hanging | spread
// | a '/'-separated list), the camera's frame jitter bound in ms (default 3: the transition
// noise), the vision features' units per 8-bit intensity level (default 1/255;
// reps-robot-bridge --intensity_scale) and the sd of the simulated robot's external torque in
// N m (SimulatedRobotOptions::disturbance_std, default 0). Empty parts keep their defaults.
absl::Status RegisterRobotEnvironment();

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_ROBOT_ENVIRONMENT_H_
