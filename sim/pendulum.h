// The under-powered pendulum swing-up of Sec. 3.5, exactly as the paper states it:
// theta'' = (g l m sin(theta) + u - k theta') / (m l^2 / 3), theta = 0 upright, control at 20 Hz,
// |a| <= 30 Nm, additive control noise of variance 1/dt, reward -10 theta^2 - 0.1 theta'^2 -
// 1e-3 a^2 with theta in [-pi/2, 3pi/2), gamma = 0.98. Units: radians, seconds, newton metres.
// Not thread-safe (one instance per thread; Clone()).
#ifndef REPS_SIM_PENDULUM_H_
#define REPS_SIM_PENDULUM_H_

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/environment.h"

namespace reps {

struct PendulumOptions {
  enum class Init {
    kUniform,  // theta uniform on the circle, theta' = 0 (the starts of Fig. 3)
    kDown,     // hanging at rest: theta = pi, theta' = 0
  };
  Init init = Init::kUniform;
  // k of Sec. 3.5 (N m s). Tests set 0 to check energy conservation.
  double friction = 0.25;
  // Variance of the additive torque noise (N^2 m^2). Sec. 3.5: 1/dt = 20, i.e. a standard
  // deviation of about 4.5 Nm. One draw per control step, held for the whole step (the noise
  // disturbs the control, which is itself held for the step). 0 turns the noise off.
  double control_noise_variance = 20.0;
  // RK4 sub-steps per 0.05 s control step. 10 (h = 5 ms) keeps omega*h below 0.08 even at the
  // fastest reachable speed (~16 rad/s), so the per-step integration error (~(omega h)^5) is far
  // below the noise; the energy test bounds the drift.
  int substeps = 10;

  absl::Status Validate() const;
};

// Parses "uniform" | "down"; InvalidArgument naming the value otherwise.
absl::StatusOr<PendulumOptions::Init> ParsePendulumInit(const std::string& name);

class Pendulum : public Environment {
 public:
  static constexpr double kLength = 0.5;      // l (m)
  static constexpr double kMass = 10.0;       // m (kg)
  static constexpr double kGravity = 9.81;    // g (m/s^2)
  static constexpr double kDt = 0.05;         // control period (s): 20 Hz
  static constexpr double kMaxTorque = 30.0;  // |a| bound (Nm)
  static constexpr double kGamma = 0.98;
  // The paper's equation (not the textbook rod, whose gravity term is g m l/2): inertia m l^2/3
  // and gravity coefficient g l m.
  static constexpr double kInertia = kMass * kLength * kLength / 3.0;
  static constexpr double kGravityTorque = kGravity * kLength * kMass;

  static absl::StatusOr<std::unique_ptr<Pendulum>> Create(const PendulumOptions& options);

  std::string name() const override { return "pendulum"; }
  int observation_dim() const override { return 2; }
  std::vector<bool> periodic() const override { return {true, false}; }
  ActionBounds action_bounds() const override;
  double gamma() const override { return kGamma; }

  // Observation [theta, theta'], theta wrapped into [-pi/2, 3pi/2).
  Eigen::VectorXd Reset(Rng& rng) override;
  // Clips the torque to +-30, adds the control noise, integrates 0.05 s. The reward is that of
  // the state the action was chosen in and of the clipped agent action (not the noisy torque
  // actually applied, which the agent neither chooses nor sees): r(s, a) as in the paper.
  StepResult Step(const Eigen::VectorXd& action, Rng& rng) override;
  Eigen::VectorXd state() const override { return Observation(); }
  std::unique_ptr<Environment> Clone() const override;

  // Places the pendulum (tests, Fig. 3 trajectories from chosen starts). Any finite theta.
  void SetState(double theta, double theta_dot);
  double theta() const { return theta_; }  // wrapped into [-pi/2, 3pi/2)
  double theta_dot() const { return theta_dot_; }
  const PendulumOptions& options() const { return options_; }

  // theta'' for a total applied torque u (agent torque plus noise).
  static double Acceleration(double theta, double theta_dot, double u, double friction);
  // The reward of Sec. 3.5; theta is wrapped first, so any representative may be passed.
  static double Reward(double theta, double theta_dot, double action);
  // Total mechanical energy 1/2 I theta'^2 + g l m cos(theta) (J), conserved without
  // friction, noise and torque.
  static double Energy(double theta, double theta_dot);

 private:
  explicit Pendulum(const PendulumOptions& options) : options_(options) {}
  Eigen::VectorXd Observation() const;

  PendulumOptions options_;
  double theta_ = M_PI;
  double theta_dot_ = 0.0;
};

// Maps an angle into [-pi/2, 3pi/2) (Sec. 3.5: so that clockwise and counter-clockwise
// swing-ups get different rewards).
double WrapPendulumAngle(double theta);

}  // namespace reps

#endif  // REPS_SIM_PENDULUM_H_
