// The environment interface every simulator implements (paper Sec. 3.4-3.8): observation and
// action layout, the initial-state distribution, and one control step. Randomness comes only
// from the Rng passed in, so a seed fixes a run. The roll-out loop (rollout_loop.h), not the
// environment, ends a roll-out: with probability 1 - gamma after every step (Sec. 2.3), or
// after a fixed number of steps where termination() says so (the robot, Sec. 3.8).
// Not thread-safe: one instance per worker thread (Clone()).
#ifndef REPS_SIM_ENVIRONMENT_H_
#define REPS_SIM_ENVIRONMENT_H_

#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "client/runtime/policy.h"
#include "client/runtime/rng.h"

namespace reps {

struct StepResult {
  Eigen::VectorXd observation;  // the next observation
  double reward = 0.0;          // reward of the step just taken
};

struct Termination {
  enum class Kind {
    kRandomReset,  // end after every step with probability 1 - gamma
    kFixedLength,  // end after exactly `length` steps (the robot resets every 50 steps)
  };
  Kind kind = Kind::kRandomReset;
  int length = 0;  // for kFixedLength
};

class Environment {
 public:
  virtual ~Environment() = default;

  virtual std::string name() const = 0;
  virtual int observation_dim() const = 0;
  // Per observation dim: true for an angle (radians) whose kernel is periodic.
  virtual std::vector<bool> periodic() const = 0;
  // Per observation dim: the bandwidth group whose bandwidth it shares (Sec. 3.6, 3.8 tie the
  // pixels of an image together). Default: every dim its own group.
  virtual std::vector<int> bandwidth_groups() const;
  virtual ActionBounds action_bounds() const = 0;
  // gamma of Sec. 2.3: 1 - reset probability, also the learner's gamma.
  virtual double gamma() const = 0;
  virtual Termination termination() const { return {}; }

  // Draws an initial state; returns its observation.
  virtual Eigen::VectorXd Reset(Rng& rng) = 0;
  // Applies `action` (already clipped to action_bounds() by the policy) for one control step.
  virtual StepResult Step(const Eigen::VectorXd& action, Rng& rng) = 0;

  // The simulator's true state, for tests, plots and task metrics (e.g. whether the puddle
  // world's agent is in the goal, which its image observation does not say directly). Not what
  // the learner sees. Default: empty (not available), so a real robot need not provide it.
  virtual Eigen::VectorXd state() const { return Eigen::VectorXd(); }

  virtual std::unique_ptr<Environment> Clone() const = 0;
};

}  // namespace reps

#endif  // REPS_SIM_ENVIRONMENT_H_
