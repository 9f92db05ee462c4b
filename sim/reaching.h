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

#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/environment.h"

namespace reps {

struct ReachingOptions {
  // Control period (s). The paper does not state it; 0.05 s (20 Hz, as the pendulum) lets the
  // arm cross its workspace within the ~24 steps of an average roll-out at the 50 rad/s^2 limit
  // (50 * 0.05^2 / 2 = 0.06 rad per step from rest, 2.5 rad/s gained per step).
  double dt = 0.05;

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

  // End-effector position for joint angles (theta1, theta2).
  static Eigen::Vector2d EndEffector(double theta1, double theta2);
  static Eigen::Vector2d Target() { return Eigen::Vector2d(0.5, 0.0); }
  // The reward of Sec. 3.4 at joint angles `angles` and acceleration `action` (both 2-D).
  static double Reward(const Eigen::Vector2d& angles, const Eigen::Vector2d& action);

 private:
  explicit Reaching(const ReachingOptions& options) : options_(options) {}

  ReachingOptions options_;
  Eigen::VectorXd state_ = Eigen::VectorXd::Zero(4);
};

// Maps an angle into [-pi, pi).
double WrapAngle(double theta);

}  // namespace reps

#endif  // REPS_SIM_REACHING_H_
