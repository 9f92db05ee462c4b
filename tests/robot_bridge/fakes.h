// Fakes for the robot bridge's interfaces (DESIGN §7): a scripted camera and a kinematic robot
// on a ManualClock, a settable policy source and a recording uploader. Single-threaded use.
#ifndef REPS_TESTS_ROBOT_BRIDGE_FAKES_H_
#define REPS_TESTS_ROBOT_BRIDGE_FAKES_H_

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "robot_bridge/camera_source.h"
#include "robot_bridge/clock.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/robot_interface.h"
#include "robot_bridge/rollout_buffer.h"

namespace reps {

// Frame k (k = 1, 2, ...) arrives at start + k * period + jitter(k) (|jitter| < period / 2) with
// timestamp arrival - lag(k). A waiter moves the clock to the arrival it waits for, or to its
// deadline if none comes; only the newest arrived frame is ever returned.
class FakeCamera : public CameraSource {
 public:
  FakeCamera(ManualClock* clock, absl::Duration period, cv::Mat image)
      : clock_(clock), period_(period), start_(clock->Now()), image_(std::move(image)) {}

  std::function<absl::Duration(int64_t)> jitter;  // default none
  std::function<absl::Duration(int64_t)> lag;     // default none
  std::function<cv::Mat(int64_t)> render;         // default: the constructor's image
  int64_t last_frame = std::numeric_limits<int64_t>::max();  // nothing after this one
  absl::Status end_status;  // returned after last_frame instead of DeadlineExceeded, if not OK
  // What frame_period() says, if set: a camera whose nominal rate is not its real one.
  std::optional<absl::Duration> nominal_period;

  absl::Time Arrival(int64_t k) const {
    return start_ + k * period_ + (jitter ? jitter(k) : absl::ZeroDuration());
  }

  absl::StatusOr<Frame> WaitForFrame(int64_t after, absl::Time deadline) override {
    const absl::Time now = clock_->Now();
    const int64_t k = NewestArrived(now);
    if (k > after) return MakeFrame(k);
    const int64_t j = std::max(after, k) + 1;
    if (j <= last_frame && Arrival(j) <= deadline) {
      clock_->AdvanceTo(Arrival(j));
      return MakeFrame(j);
    }
    clock_->AdvanceTo(deadline);
    if (j > last_frame && !end_status.ok()) return end_status;
    return absl::DeadlineExceededError(absl::StrCat("fake camera: nothing after #", after));
  }
  absl::Duration frame_period() const override { return nominal_period.value_or(period_); }

 private:
  int64_t NewestArrived(absl::Time now) const {
    if (now < start_) return 0;
    int64_t k = (now - start_) / period_ + 1;
    k = std::min(k, last_frame);
    while (k > 0 && Arrival(k) > now) --k;
    while (k < last_frame && Arrival(k + 1) <= now) ++k;
    return k;
  }
  Frame MakeFrame(int64_t k) const {
    Frame f;
    f.image = render ? render(k) : image_;
    f.timestamp = Arrival(k) - (lag ? lag(k) : absl::ZeroDuration());
    f.sequence = k;
    return f;
  }

  ManualClock* clock_;
  absl::Duration period_;
  absl::Time start_;
  cv::Mat image_;
};

// A robot that stays where it is put: tests set position/velocity (directly or from hooks).
class FakeRobot : public RobotInterface {
 public:
  explicit FakeRobot(ManualClock* clock) : clock_(clock) {}

  struct Command {
    double torque;
    absl::Duration ramp;
    absl::Time time;
  };
  double position = -3.14159265358979323846;
  double velocity = 0.0;
  double holding_torque = 0.25;                     // returned by MoveToStart
  absl::Duration reset_duration = absl::Seconds(2);  // MoveToStart takes this long
  std::function<void(int)> on_read;     // called with the 1-based read count
  std::function<void(int)> on_command;  // called with the 1-based command count
  std::function<void()> on_move_to_start;  // called while MoveToStart runs
  absl::Status read_error, command_error;
  std::vector<Command> commands;
  std::vector<double> starts;
  std::vector<std::string> estops;
  int reads = 0;

  absl::StatusOr<JointState> ReadJointState() override {
    ++reads;
    if (on_read) on_read(reads);
    if (!read_error.ok()) return read_error;
    return JointState{position, velocity, clock_->Now()};
  }
  absl::Status CommandTorque(double torque, absl::Duration ramp) override {
    if (!estops.empty()) return absl::FailedPreconditionError("emergency stopped");
    if (!command_error.ok()) return command_error;
    commands.push_back({torque, ramp, clock_->Now()});
    if (on_command) on_command(static_cast<int>(commands.size()));
    return absl::OkStatus();
  }
  absl::StatusOr<double> MoveToStart(double angle, absl::Time deadline) override {
    if (!estops.empty()) return absl::FailedPreconditionError("emergency stopped");
    clock_->AdvanceBy(reset_duration);
    if (on_move_to_start) on_move_to_start();
    if (clock_->Now() > deadline) return absl::DeadlineExceededError("fake reset too slow");
    starts.push_back(angle);
    position = angle;
    velocity = 0.0;
    return holding_torque;
  }
  void EmergencyStop(std::string_view reason) override { estops.emplace_back(reason); }
  // With servo_capable the fake accepts (and records) the servo feedback; without it, the
  // interface's default refusal.
  bool servo_capable = false;
  std::vector<SafetyFeedbackOptions> servo_feedback;
  absl::Status SetServoFeedback(const SafetyFeedbackOptions& options) override {
    if (!servo_capable) return RobotInterface::SetServoFeedback(options);
    servo_feedback.push_back(options);
    return absl::OkStatus();
  }

 private:
  ManualClock* clock_;
};

class FakePolicySource : public PolicySource {
 public:
  std::shared_ptr<const Policy> policy;
  int64_t version = 0;
  uint64_t fingerprint = 0;
  bool exploratory = false;
  absl::Time last_contact = absl::InfinitePast();
  Current GetPolicy() override { return {policy, version, fingerprint, exploratory}; }
  absl::Time LastContact() override { return last_contact; }
};

class FakeUploader : public RolloutSender {
 public:
  absl::Status failure;
  std::vector<std::string> ids;
  absl::StatusOr<UploadOutcome> Upload(const std::vector<Rollout>& batch, absl::Time) override {
    if (!failure.ok()) return failure;
    for (const Rollout& r : batch) ids.push_back(r.id);
    return UploadOutcome{};
  }
};

}  // namespace reps

#endif  // REPS_TESTS_ROBOT_BRIDGE_FAKES_H_
