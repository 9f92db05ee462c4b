#include "robot_bridge/simulated_robot.h"

#include <algorithm>
#include <limits>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace reps {
namespace {

// RobotPendulum::AdvanceRamp takes at most 10 s per call.
const absl::Duration kMaxSegment = absl::Seconds(10);

}  // namespace

absl::Status SimulatedRobotOptions::Validate() const {
  if (absl::Status s = pendulum.Validate(); !s.ok()) return s;
  if (reset_duration < absl::ZeroDuration() || reset_duration == absl::InfiniteDuration()) {
    return absl::InvalidArgumentError(absl::StrCat("SimulatedRobotOptions.reset_duration is ",
                                                   absl::FormatDuration(reset_duration),
                                                   "; it must be finite and >= 0"));
  }
  if (!(std::isfinite(disturbance_std) && disturbance_std >= 0)) {
    return absl::InvalidArgumentError(absl::StrCat("SimulatedRobotOptions.disturbance_std is ",
                                                   disturbance_std,
                                                   " N m; it must be finite and >= 0"));
  }
  if (disturbance_period < absl::Milliseconds(1) ||
      disturbance_period == absl::InfiniteDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SimulatedRobotOptions.disturbance_period is ", absl::FormatDuration(disturbance_period),
        "; it must be finite and >= 1ms (each period is an integration segment)"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<SimulatedRobot>> SimulatedRobot::Create(
    const SimulatedRobotOptions& options, Clock* clock) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (clock == nullptr) return absl::InvalidArgumentError("SimulatedRobot::Create: clock is null");
  absl::StatusOr<RobotPendulum> pendulum = RobotPendulum::Create(options.pendulum);
  if (!pendulum.ok()) return pendulum.status();
  return std::unique_ptr<SimulatedRobot>(
      new SimulatedRobot(options, clock, *std::move(pendulum)));
}

SimulatedRobot::SimulatedRobot(const SimulatedRobotOptions& options, Clock* clock,
                               RobotPendulum pendulum)
    : options_(options),
      clock_(clock),
      pendulum_(std::move(pendulum)),
      disturbance_rng_(options.disturbance_seed) {
  const absl::Time now = clock_->Now();
  sim_time_ = now;
  ramp_start_ = now;
  ramp_end_ = now;
}

double SimulatedRobot::CommandAt(absl::Time t) const {
  if (t >= ramp_end_) return ramp_to_;
  if (t <= ramp_start_) return ramp_from_;
  const double s = absl::FDivDuration(t - ramp_start_, ramp_end_ - ramp_start_);
  return ramp_from_ + s * (ramp_to_ - ramp_from_);
}

absl::Status SimulatedRobot::CheckArmed() const {
  if (estopped_) {
    return absl::AbortedError(
        absl::StrCat("simulated robot is emergency-stopped (", estop_reason_, ")"));
  }
  if (pendulum_.fault() != RobotPendulum::Fault::kNone) {
    return absl::AbortedError(absl::StrCat("simulated drive fault latched: ", last_fault_));
  }
  return absl::OkStatus();
}

absl::Time SimulatedRobot::DisturbanceLocked() {
  if (options_.disturbance_std <= 0) return absl::InfiniteFuture();
  if (sim_time_ >= next_disturbance_) {
    // Finite by construction (Validate), so SetDisturbanceTorque cannot fail.
    pendulum_.SetDisturbanceTorque(disturbance_rng_.Normal(0.0, options_.disturbance_std))
        .IgnoreError();
    next_disturbance_ = sim_time_ + options_.disturbance_period;
  }
  return next_disturbance_;
}

void SimulatedRobot::ReseedDisturbance(uint64_t seed) {
  absl::MutexLock lock(&mu_);
  if (options_.disturbance_std <= 0) return;
  disturbance_rng_ = Rng(seed);
  next_disturbance_ = absl::InfinitePast();
}

absl::Status SimulatedRobot::AdvanceLocked(absl::Time t) {
  if (t <= sim_time_) return absl::OkStatus();
  if (estopped_ || positioning_ || pendulum_.fault() != RobotPendulum::Fault::kNone) {
    sim_time_ = t;  // braked or held by the position controller: the joint does not move
    return absl::OkStatus();
  }
  if (servo_.has_value()) return AdvanceServoLocked(t);
  while (sim_time_ < t) {
    absl::Time end = std::min({t, sim_time_ + kMaxSegment, DisturbanceLocked()});
    if (sim_time_ < ramp_end_ && ramp_end_ < end) end = ramp_end_;  // ramp, then hold
    const double from = CommandAt(sim_time_);
    const double to = CommandAt(end);
    const double theta = pendulum_.theta(), theta_dot = pendulum_.theta_dot();
    if (absl::Status s =
            pendulum_.AdvanceRamp(from, to, absl::ToDoubleSeconds(end - sim_time_));
        !s.ok()) {
      return s;
    }
    sim_time_ = end;
    if (pendulum_.fault() != RobotPendulum::Fault::kNone) {
      RecordFaultLocked(t, theta, theta_dot, from, to);
      break;
    }
  }
  return absl::OkStatus();
}

absl::Status SimulatedRobot::AdvanceServoLocked(absl::Time t) {
  while (sim_time_ < t) {
    if (sim_time_ >= next_tick_) {
      servo_torque_ =
          servo_->ServoTick(CommandAt(sim_time_), pendulum_.theta(), pendulum_.theta_dot())
              .applied;
      next_tick_ = sim_time_ + servo_period_;
    }
    const absl::Time end = std::min({t, next_tick_, DisturbanceLocked()});
    const double theta = pendulum_.theta(), theta_dot = pendulum_.theta_dot();
    if (absl::Status s = pendulum_.Advance(servo_torque_, absl::ToDoubleSeconds(end - sim_time_));
        !s.ok()) {
      return s;
    }
    sim_time_ = end;
    if (pendulum_.fault() != RobotPendulum::Fault::kNone) {
      // "torque c -> tau": the command and what the servo feedback applied for it.
      RecordFaultLocked(t, theta, theta_dot, CommandAt(sim_time_), servo_torque_);
      break;
    }
  }
  return absl::OkStatus();
}

void SimulatedRobot::RecordFaultLocked(absl::Time t, double theta, double theta_dot, double from,
                                       double to) {
  ++fault_count_;
  last_fault_ = absl::StrFormat(
      "%s at theta = %.4f (segment started at theta = %.4f, theta_dot = %.4f, torque %.3f -> "
      "%.3f N m)",
      FaultName(pendulum_.fault()), pendulum_.theta(), theta, theta_dot, from, to);
  sim_time_ = t;
}

absl::Status SimulatedRobot::SetServoFeedback(const SafetyFeedbackOptions& options) {
  if (!options.in_servo_loop) {
    return absl::InvalidArgumentError(
        "SimulatedRobot::SetServoFeedback: options.in_servo_loop is false");
  }
  if (!std::isfinite(options.max_abs_torque)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SimulatedRobot::SetServoFeedback: options.max_abs_torque is ", options.max_abs_torque,
        "; the simulated drive needs a finite peak torque"));
  }
  absl::StatusOr<SafetyFeedback> servo = SafetyFeedback::Create(options);
  if (!servo.ok()) return servo.status();
  absl::MutexLock lock(&mu_);
  if (absl::Status s = AdvanceLocked(clock_->Now()); !s.ok()) return s;
  if (absl::Status s = pendulum_.SetTorqueLimit(options.max_abs_torque); !s.ok()) return s;
  servo_ = *std::move(servo);
  servo_period_ = absl::Seconds(options.servo_period);
  ResetServoLocked();
  return absl::OkStatus();
}

void SimulatedRobot::ResetServoLocked() {
  if (servo_.has_value()) servo_->Reset();
  next_tick_ = absl::InfinitePast();  // the next integration starts a tick
}

absl::Status SimulatedRobot::AdvanceTo(absl::Time t) {
  absl::MutexLock lock(&mu_);
  return AdvanceLocked(t);
}

absl::StatusOr<JointState> SimulatedRobot::ReadJointState() {
  absl::MutexLock lock(&mu_);
  const absl::Time now = clock_->Now();
  if (absl::Status s = AdvanceLocked(now); !s.ok()) return s;
  return JointState{pendulum_.theta(), pendulum_.theta_dot(), now};
}

absl::Status SimulatedRobot::CommandTorque(double torque, absl::Duration ramp) {
  absl::MutexLock lock(&mu_);
  if (absl::Status s = CheckArmed(); !s.ok()) return s;
  if (!std::isfinite(torque)) {
    return absl::InvalidArgumentError(absl::StrCat("CommandTorque: torque is ", torque));
  }
  if (ramp < absl::ZeroDuration() || ramp == absl::InfiniteDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("CommandTorque: ramp is ", absl::FormatDuration(ramp)));
  }
  const absl::Time now = clock_->Now();
  if (absl::Status s = AdvanceLocked(now); !s.ok()) return s;
  // A fault may have latched while integrating up to now.
  if (absl::Status s = CheckArmed(); !s.ok()) return s;
  ramp_from_ = CommandAt(now);
  ramp_to_ = torque;
  ramp_start_ = now;
  ramp_end_ = now + ramp;
  return absl::OkStatus();
}

absl::StatusOr<double> SimulatedRobot::MoveToStart(double angle, absl::Time deadline) {
  if (!std::isfinite(angle) || !(angle > RobotPendulum::kLowerLimit &&
                                 angle < RobotPendulum::kUpperLimit)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "MoveToStart: angle is ", angle, "; it must lie inside the joint range (-3pi/2, pi/2)"));
  }
  absl::Time done;
  {
    absl::MutexLock lock(&mu_);
    const absl::Time now = clock_->Now();
    if (absl::Status s = AdvanceLocked(now); !s.ok()) return s;
    if (absl::Status s = CheckArmed(); !s.ok()) return s;
    done = now + options_.reset_duration;
    if (done > deadline) {
      return absl::DeadlineExceededError(
          absl::StrCat("MoveToStart: the simulated move takes ",
                       absl::FormatDuration(options_.reset_duration), ", longer than the ",
                       absl::FormatDuration(deadline - now), " left"));
    }
    // The position controller takes over: the rod is held (AdvanceLocked does not integrate)
    // until it is placed at the start angle at the end of the move.
    positioning_ = true;
  }
  clock_->SleepUntil(done);  // without the lock: the camera may render meanwhile
  absl::MutexLock lock(&mu_);
  positioning_ = false;
  const absl::Time now = clock_->Now();
  sim_time_ = std::max(sim_time_, now);
  if (absl::Status s = CheckArmed(); !s.ok()) return s;  // stopped during the move
  if (absl::Status s = pendulum_.Reset(angle); !s.ok()) return s;
  next_disturbance_ = absl::InfinitePast();  // a fresh draw when the rod is let go
  const double holding = -pendulum_.gravity_torque() * std::sin(angle);
  // With the servo feedback only +-command_limit may be commanded: where the limited motor cannot
  // hold the rod, it starts to fall when the position controller lets go.
  const double limit = servo_.has_value() ? servo_->options().command_limit
                                          : std::numeric_limits<double>::infinity();
  const double command = std::clamp(holding, -limit, limit);
  ramp_from_ = ramp_to_ = command;
  ramp_start_ = ramp_end_ = now;
  ResetServoLocked();  // a new roll-out: App. C's bounds start afresh
  return command;
}

void SimulatedRobot::EmergencyStop(std::string_view reason) {
  absl::MutexLock lock(&mu_);
  (void)AdvanceLocked(clock_->Now());
  if (!estopped_) estop_reason_ = std::string(reason);
  estopped_ = true;
  // The brakes: the joint stops where it is (SetState only fails outside the joint range,
  // where a latched joint-limit fault already holds it).
  (void)pendulum_.SetState(pendulum_.theta(), 0.0);
}

absl::StatusOr<cv::Mat> SimulatedRobot::RenderAt(absl::Time t, Rng& rng) {
  absl::MutexLock lock(&mu_);
  if (absl::Status s = AdvanceLocked(t); !s.ok()) return s;
  return pendulum_.RenderFrame(rng);
}

SimulatedJoint SimulatedRobot::Peek() const {
  absl::MutexLock lock(&mu_);
  SimulatedJoint j;
  j.theta = pendulum_.theta();
  j.theta_dot = pendulum_.theta_dot();
  j.commanded_torque = CommandAt(sim_time_);
  j.fault = pendulum_.fault();
  j.emergency_stopped = estopped_;
  j.sim_time = sim_time_;
  return j;
}

absl::Status SimulatedRobot::SetState(double theta, double theta_dot, double torque) {
  absl::MutexLock lock(&mu_);
  if (!std::isfinite(torque)) {
    return absl::InvalidArgumentError(absl::StrCat("SetState: torque is ", torque));
  }
  if (absl::Status s = pendulum_.SetState(theta, theta_dot); !s.ok()) return s;
  const absl::Time now = clock_->Now();
  sim_time_ = std::max(sim_time_, now);
  ramp_from_ = ramp_to_ = torque;
  ramp_start_ = ramp_end_ = sim_time_;
  ResetServoLocked();
  return absl::OkStatus();
}

void SimulatedRobot::ClearFaults() {
  absl::MutexLock lock(&mu_);
  // Up to now the joint was braked; from now it integrates again (from the stop, if it is there:
  // MoveToStart before anything else, or it faults again at once).
  (void)AdvanceLocked(clock_->Now());
  pendulum_.ClearFault();
  ResetServoLocked();
  estopped_ = false;
  estop_reason_.clear();
}

int64_t SimulatedRobot::fault_count() const {
  absl::MutexLock lock(&mu_);
  return fault_count_;
}

std::string SimulatedRobot::last_fault() const {
  absl::MutexLock lock(&mu_);
  return last_fault_;
}

}  // namespace reps
