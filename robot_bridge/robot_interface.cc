#include "robot_bridge/robot_interface.h"

#include <map>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/synchronization/mutex.h"
#include "robot_bridge/safety_feedback.h"

namespace reps {
namespace {

struct Registry {
  absl::Mutex mu;
  std::map<std::string, RobotFactory> drivers ABSL_GUARDED_BY(mu);
};

Registry& GetRegistry() {
  static Registry* const registry = new Registry();
  return *registry;
}

}  // namespace

absl::Status RobotInterface::SetServoFeedback(const SafetyFeedbackOptions& /*options*/) {
  return absl::UnimplementedError(
      "this robot driver cannot run the App. C feedback in its servo loop "
      "(RobotInterface::SetServoFeedback); choose a preset the bridge applies per control step");
}

absl::Status HandFeedbackToDriver(RobotInterface& robot, const SafetyFeedbackOptions& feedback) {
  if (!feedback.in_servo_loop) return absl::OkStatus();
  absl::Status s = robot.SetServoFeedback(feedback);
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat("the App. C feedback in the drive's servo loop "
                                             "(in_servo_loop, the \"servo\" preset): ",
                                             s.message()));
}

absl::Status RegisterRobotDriver(const std::string& name, RobotFactory factory) {
  if (name.empty()) return absl::InvalidArgumentError("robot driver name is empty");
  if (!factory) {
    return absl::InvalidArgumentError(absl::StrCat("robot driver '", name, "' has no factory"));
  }
  Registry& r = GetRegistry();
  absl::MutexLock lock(&r.mu);
  if (!r.drivers.emplace(name, std::move(factory)).second) {
    return absl::AlreadyExistsError(
        absl::StrCat("robot driver '", name, "' is already registered"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<RobotInterface>> CreateRobot(const std::string& name,
                                                            const std::string& config) {
  RobotFactory factory;
  {
    Registry& r = GetRegistry();
    absl::MutexLock lock(&r.mu);
    auto it = r.drivers.find(name);
    if (it == r.drivers.end()) {
      std::vector<std::string> names;
      for (const auto& [n, f] : r.drivers) names.push_back(n);
      return absl::NotFoundError(absl::StrCat("no robot driver named '", name,
                                              "'; registered: [", absl::StrJoin(names, ", "),
                                              "]"));
    }
    factory = it->second;
  }
  return factory(config);  // outside the lock: a factory may take time to connect
}

std::vector<std::string> RegisteredRobotDrivers() {
  Registry& r = GetRegistry();
  absl::MutexLock lock(&r.mu);
  std::vector<std::string> names;
  for (const auto& [n, f] : r.drivers) names.push_back(n);
  return names;
}

}  // namespace reps
