#include "sim/environments.h"

#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"
#include "absl/synchronization/mutex.h"

namespace reps {
namespace {

absl::Status CheckOnlyInit(const std::string& env, const std::string& init,
                           const std::string& valid) {
  if (init.empty() || init == valid) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("init '", init, "' is not valid for environment '", env, "'; valid: ", valid));
}

struct Registry {
  absl::Mutex mu;
  std::vector<std::pair<std::string, EnvironmentFactory>> entries ABSL_GUARDED_BY(mu);
};

Registry& GetRegistry() {
  static Registry* registry = new Registry;
  return *registry;
}

const std::vector<std::string>& BuiltInNames() {
  static const std::vector<std::string>* names =
      new std::vector<std::string>{"pendulum", "reaching", "puddle"};
  return *names;
}

}  // namespace

std::vector<std::string> EnvironmentNames() {
  std::vector<std::string> names = BuiltInNames();
  Registry& r = GetRegistry();
  absl::MutexLock lock(&r.mu);
  for (const auto& [name, factory] : r.entries) names.push_back(name);
  return names;
}

absl::Status RegisterEnvironment(const std::string& name, EnvironmentFactory factory) {
  Registry& r = GetRegistry();
  absl::MutexLock lock(&r.mu);  // check and insert under one lock
  bool taken = false;
  for (const std::string& n : BuiltInNames()) taken = taken || n == name;
  for (const auto& entry : r.entries) taken = taken || entry.first == name;
  if (taken) {
    return absl::AlreadyExistsError(
        absl::StrCat("environment '", name, "' is already registered"));
  }
  r.entries.emplace_back(name, std::move(factory));
  return absl::OkStatus();
}

absl::StatusOr<ReachingOptions> ReachingOptionsFor(const EnvironmentOptions& options) {
  ReachingOptions o = options.reaching;
  // "stretched" or "stretched:DT", DT the control period in seconds (a study's knob; the
  // default period is ReachingOptions::dt's).
  absl::string_view dt = options.init;
  if (absl::ConsumePrefix(&dt, "stretched:")) {
    if (!absl::SimpleAtod(dt, &o.dt)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "init '", options.init, "': the control period '", dt, "' is not a number (seconds)"));
    }
  } else if (absl::Status s = CheckOnlyInit("reaching", options.init, "stretched"); !s.ok()) {
    return s;
  }
  return o;
}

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
    absl::StatusOr<ReachingOptions> o = ReachingOptionsFor(options);
    if (!o.ok()) return o.status();
    absl::StatusOr<std::unique_ptr<Reaching>> env = Reaching::Create(*o);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Environment>(std::move(*env));
  }
  if (name == "puddle") {
    if (absl::Status s = CheckOnlyInit(name, options.init, "uniform"); !s.ok()) return s;
    absl::StatusOr<std::unique_ptr<PuddleWorld>> env = PuddleWorld::Create(options.puddle);
    if (!env.ok()) return env.status();
    return std::unique_ptr<Environment>(std::move(*env));
  }
  EnvironmentFactory factory;
  {
    Registry& r = GetRegistry();
    absl::MutexLock lock(&r.mu);
    for (const auto& [n, f] : r.entries) {
      if (n == name) factory = f;
    }
  }
  if (factory) return factory(options);
  return absl::InvalidArgumentError(absl::StrCat(
      "environment '", name, "' is unknown; valid: ", absl::StrJoin(EnvironmentNames(), ", ")));
}

}  // namespace reps
