// The factory that turns an experiment's environment name into a simulator: "pendulum" (Sec.
// 3.5, init "uniform" | "down"), "reaching" (3.4), "puddle" (3.6), plus any environment a
// binary registered with RegisterEnvironment: the "robot" environment (robot pendulum plus the
// App. C feedback) lives in robot_bridge/ and registers itself there
// (RegisterRobotEnvironment), since sim/ may not depend on robot_bridge/.
// Thread-safe; each call returns a new, independent environment.
#ifndef REPS_SIM_ENVIRONMENTS_H_
#define REPS_SIM_ENVIRONMENTS_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "sim/environment.h"
#include "sim/pendulum.h"
#include "sim/puddle_world.h"
#include "sim/reaching.h"

namespace reps {

struct EnvironmentOptions {
  // Initial-state distribution by name; empty means the environment's default. Valid values:
  // pendulum "uniform" (default) | "down"; reaching "stretched" (default, the only start;
  // "stretched:DT" also sets the control period to DT seconds);
  // puddle "uniform" (default: uniform outside the goal, the only one).
  std::string init;
  // Further settings of each environment; pendulum.init is overridden by `init` when set.
  PendulumOptions pendulum;
  ReachingOptions reaching;
  PuddleWorldOptions puddle;
};

// The names MakeEnvironment accepts, in a stable order (the built-in ones, then the registered
// ones in registration order).
std::vector<std::string> EnvironmentNames();

// Makes a registered environment from the options' `init` (the registered environment's own
// names; empty: its default).
using EnvironmentFactory =
    std::function<absl::StatusOr<std::unique_ptr<Environment>>(const EnvironmentOptions&)>;
// Adds `name` to MakeEnvironment. AlreadyExists if the name is taken (built-in or registered).
absl::Status RegisterEnvironment(const std::string& name, EnvironmentFactory factory);

// InvalidArgument naming the value and listing the valid ones for an unknown name or init, or
// the failing option when an environment's options do not validate.
absl::StatusOr<std::unique_ptr<Environment>> MakeEnvironment(
    const std::string& name, const EnvironmentOptions& options = {});

// The reaching task's options as MakeEnvironment("reaching", options) uses them: `reaching` with
// the control period of an init "stretched:DT". For whatever simulates the task outside the
// environment (reps-experiment's --plot_policy; before, its plot kept the default period after
// --init=stretched:DT). InvalidArgument as MakeEnvironment's for a bad init.
absl::StatusOr<ReachingOptions> ReachingOptionsFor(const EnvironmentOptions& options);

}  // namespace reps

#endif  // REPS_SIM_ENVIRONMENTS_H_
