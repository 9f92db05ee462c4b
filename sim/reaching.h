// The two-link planar reaching task of Sec. 3.4: unit link lengths (and masses, which do not
// matter because the actions set the joint accelerations directly), |a_i| <= 50 rad/s^2,
// deterministic, reward -1e-4 |a|^2 - |x - x_des|^2 with x_des = [0.5, 0], start stretched out
// with the end-effector at [0, 2], gamma = 0.96. Units: radians, seconds, link lengths.
// Not thread-safe (one instance per thread; Clone()).
//
// Angle convention: theta1 is the first link's angle from the +x axis, theta2 the second link's
// angle relative to the first, both counter-clockwise, so x = [cos t1 + cos(t1 + t2),
// sin t1 + sin(t1 + t2)] and the stretched-out start [0, 2] is theta = [pi/2, 0]. Angles are
// reported wrapped into [-pi, pi).
#ifndef REPS_SIM_REACHING_H_
#define REPS_SIM_REACHING_H_

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/environment.h"

namespace reps {

struct ReachingOptions {
  // Control period (s). The paper does not state it. It decides whether the task's target can
  // be met at all: roll-outs end with probability 1 - gamma = 0.04 after every step, so half of
  // them last 17 steps or fewer, and the arm must fold its elbow by 2.6 rad (from the
  // stretched-out start to x_des) at no more than 50 rad/s^2. Measured on the evaluation
  // protocol (100 roll-outs, seed 12345) with the reference controller below
  // (ReachingReferencePolicy, gains from dt alone), the end-effector distance over the last half
  // of the steps is 1.10 at 0.02 s, 0.48 at 0.05 s (20 Hz, the pendulum's rate), 0.041 at 0.1 s,
  // 0.012 at 0.15 s and 0.007 at 0.2 s. At 0.05 s the best of a grid of PD gains and of a
  // switching-curve (bang-bang) controller reached 0.11 (4000 roll-outs): no controller we
  // wrote met the task's 0.1 there. So 0.1 s (10 Hz, the robot's control rate), the shortest
  // period at which the target is reachable with room to spare: 50 * 0.1^2 / 2 = 0.25 rad per
  // step from rest, 5 rad/s gained per step.
  double dt = 0.1;

  absl::Status Validate() const;
};

class Reaching : public Environment {
 public:
  static constexpr double kMaxAcceleration = 50.0;  // rad/s^2 per joint
  static constexpr double kGamma = 0.96;

  static absl::StatusOr<std::unique_ptr<Reaching>> Create(const ReachingOptions& options);

  std::string name() const override { return "reaching"; }
  // [theta1, theta2, theta1', theta2'].
  int observation_dim() const override { return 4; }
  std::vector<bool> periodic() const override { return {true, true, false, false}; }
  ActionBounds action_bounds() const override;
  double gamma() const override { return kGamma; }

  // Deterministic: the stretched-out start [pi/2, 0, 0, 0] (the Rng is not used).
  Eigen::VectorXd Reset(Rng& rng) override;
  // Holds the (clipped) accelerations for dt; the double integrator is solved exactly
  // (theta += theta' dt + a dt^2 / 2, theta' += a dt), so there is no integration error.
  // The reward is that of the state the action was chosen in, r(s, a).
  StepResult Step(const Eigen::VectorXd& action, Rng& rng) override;
  Eigen::VectorXd state() const override { return state_; }
  std::unique_ptr<Environment> Clone() const override;

  void SetState(const Eigen::Vector4d& state);
  double dt() const { return options_.dt; }

  // End-effector position for joint angles (theta1, theta2).
  static Eigen::Vector2d EndEffector(double theta1, double theta2);
  static Eigen::Vector2d Target() { return Eigen::Vector2d(0.5, 0.0); }
  // The reward of Sec. 3.4 at joint angles `angles` and acceleration `action` (both 2-D).
  static double Reward(const Eigen::Vector2d& angles, const Eigen::Vector2d& action);
  // The two joint-angle solutions (theta1, theta2) that put the end-effector on x_des: elbow
  // bent one way (theta2 > 0) and the other.
  static std::array<Eigen::Vector2d, 2> TargetAngles();

 private:
  explicit Reaching(const ReachingOptions& options) : options_(options) {}

  ReachingOptions options_;
  Eigen::VectorXd state_ = Eigen::VectorXd::Zero(4);
};

// A reference controller, not learned: it tells what the task allows, so a learned policy's
// score can be read against it. PD control in joint space towards the nearer (in wrapped joint
// distance) of the two inverse-kinematics solutions, a = kp (theta* - theta) - kd theta' with
// kp = 1 / dt^2 and kd = 1.5 / dt: the dead-beat gains of the exactly discretised double
// integrator (both closed-loop eigenvalues 0, so an unsaturated error is gone in two steps; a
// grid over kp and kd found nothing clearly better on the evaluation protocol), clipped at +-50
// by Policy::Sample. `stddev` adds Gaussian action noise
// (0: deterministic). Immutable; thread-safe.
class ReachingReferencePolicy : public Policy {
 public:
  ReachingReferencePolicy(double dt, double stddev = 0.0);
  int state_dim() const override { return 4; }
  int action_dim() const override { return 2; }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;

 private:
  double kp_, kd_, variance_;
  ActionBounds bounds_;
};

// Maps an angle into [-pi, pi).
double WrapAngle(double theta);

}  // namespace reps

#endif  // REPS_SIM_REACHING_H_
