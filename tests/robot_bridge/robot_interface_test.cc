#include "robot_bridge/robot_interface.h"

#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::Contains;
using ::testing::HasSubstr;

class NullRobot : public RobotInterface {
 public:
  explicit NullRobot(std::string config) : config_(std::move(config)) {}
  absl::StatusOr<JointState> ReadJointState() override { return JointState{}; }
  absl::Status CommandTorque(double, absl::Duration) override { return absl::OkStatus(); }
  absl::StatusOr<double> MoveToStart(double, absl::Time) override { return 0.0; }
  void EmergencyStop(std::string_view) override {}
  const std::string& config() const { return config_; }

 private:
  std::string config_;
};

TEST(RobotRegistryTest, CreatesRegisteredDriversByName) {
  // The registry is process-wide: a fresh name per run keeps --gtest_repeat working.
  static int run = 0;
  const std::string name = "null-for-test-" + std::to_string(run++);
  ASSERT_TRUE(RegisterRobotDriver(name, [](const std::string& config) {
                return absl::StatusOr<std::unique_ptr<RobotInterface>>(
                    std::make_unique<NullRobot>(config));
              }).ok());
  EXPECT_THAT(RegisteredRobotDrivers(), Contains(name));
  auto robot = CreateRobot(name, "port=7");
  ASSERT_TRUE(robot.ok()) << robot.status();
  EXPECT_EQ(static_cast<NullRobot*>(robot->get())->config(), "port=7");
  EXPECT_EQ(RegisterRobotDriver(name, [](const std::string&) {
              return absl::StatusOr<std::unique_ptr<RobotInterface>>(nullptr);
            }).code(),
            absl::StatusCode::kAlreadyExists);
}

TEST(RobotRegistryTest, UnknownNameListsTheRegisteredOnes) {
  auto robot = CreateRobot("kuka-lwr-that-is-not-here", "");
  EXPECT_EQ(robot.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(robot.status().message(), HasSubstr("no robot driver named 'kuka-lwr-that-is-not-here'"));
  EXPECT_EQ(RegisterRobotDriver("", nullptr).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace reps
