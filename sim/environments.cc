#include "sim/environments.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace reps {
namespace {

absl::Status CheckOnlyInit(const std::string& env, const std::string& init,
                           const std::string& valid) {
  if (init.empty() || init == valid) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("init '", init, "' is not valid for environment '", env, "'; valid: ", valid));
}

}  // namespace

std::vector<std::string> EnvironmentNames() { return {"pendulum", "reaching", "puddle"}; }

absl::StatusOr<std::unique_ptr<Environment>> MakeEnvironment(const std::string& name,
                                                             const EnvironmentOptions& options) {
  if (name == "pendulum") {
    PendulumOptions o = options.pendulum;
    if (!options.init.empty()) {
      absl::StatusOr<PendulumOptions::Init> init = ParsePendulumInit(options.init);
      if (!init.ok()) return init.status();
      o.init = *init;
    }
    absl::StatusOr<std::unique_ptr<Pendulum>> env = Pendulum::Create(o);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Environment>(std::move(*env));
  }
  if (name == "reaching") {
    if (absl::Status s = CheckOnlyInit(name, options.init, "stretched"); !s.ok()) return s;
    absl::StatusOr<std::unique_ptr<Reaching>> env = Reaching::Create(options.reaching);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Environment>(std::move(*env));
  }
  if (name == "puddle") {
    if (absl::Status s = CheckOnlyInit(name, options.init, "uniform"); !s.ok()) return s;
    absl::StatusOr<std::unique_ptr<PuddleWorld>> env = PuddleWorld::Create(options.puddle);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Environment>(std::move(*env));
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "environment '", name, "' is unknown; valid: ", absl::StrJoin(EnvironmentNames(), ", "),
      " (the robot environment is in robot_bridge/)"));
}

}  // namespace reps
