#include "robot_bridge/simulated_camera.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace reps {

absl::Status SimulatedCameraOptions::Validate() const {
  if (!std::isfinite(fps) || !(fps > 0.0) || fps > 1000.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("SimulatedCameraOptions.fps is ", fps, "; it must be in (0, 1000]"));
  }
  if (jitter < absl::ZeroDuration() || !(jitter < period() / 2)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SimulatedCameraOptions.jitter is ", absl::FormatDuration(jitter),
        "; it must be >= 0 and below half the frame period (",
        absl::FormatDuration(period() / 2), ") so frames stay in order"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<SimulatedCamera>> SimulatedCamera::Create(
    const SimulatedCameraOptions& options, SimulatedRobot* robot, Clock* clock) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (robot == nullptr || clock == nullptr) {
    return absl::InvalidArgumentError("SimulatedCamera::Create: robot and clock are needed");
  }
  return std::unique_ptr<SimulatedCamera>(new SimulatedCamera(options, robot, clock));
}

SimulatedCamera::SimulatedCamera(const SimulatedCameraOptions& options, SimulatedRobot* robot,
                                 Clock* clock)
    : options_(options),
      period_(options.period()),
      robot_(robot),
      clock_(clock),
      base_(options.seed),
      origin_(clock->Now()) {}

absl::Time SimulatedCamera::ArrivalLocked(int64_t k) const {
  if (k <= k0_) return absl::InfinitePast();
  const double u = FrameRngLocked(k).Uniform();  // the first draw of frame k
  return origin_ + (k - k0_) * period_ + (2.0 * u - 1.0) * options_.jitter;
}

Rng SimulatedCamera::FrameRngLocked(int64_t k) const {
  // By the frame's place in the schedule, not its sequence number: the schedule after a
  // Restart(seed) must not depend on how many frames came before it.
  return base_.Fork(static_cast<uint64_t>(k - k0_));
}

int64_t SimulatedCamera::NewestArrivedLocked(absl::Time t) const {
  if (t < origin_) return k0_;
  // |jitter| < period / 2, so the nominal guess is off by at most one frame either way.
  int64_t k = k0_ + (t - origin_) / period_;
  while (k > k0_ && ArrivalLocked(k) > t) --k;
  while (ArrivalLocked(k + 1) <= t) ++k;
  return k;
}

absl::Time SimulatedCamera::Arrival(int64_t sequence) const {
  absl::MutexLock lock(&mu_);
  return ArrivalLocked(sequence);
}

int64_t SimulatedCamera::frames_rendered() const {
  absl::MutexLock lock(&mu_);
  return rendered_;
}

void SimulatedCamera::Restart(uint64_t seed) {
  absl::MutexLock lock(&mu_);
  const absl::Time now = clock_->Now();
  k0_ = NewestArrivedLocked(now);
  origin_ = now;
  base_ = Rng(seed);
}

absl::StatusOr<Frame> SimulatedCamera::WaitForFrame(int64_t after_sequence, absl::Time deadline) {
  for (;;) {
    absl::Time wake;
    {
      absl::MutexLock lock(&mu_);
      const absl::Time now = clock_->Now();
      const int64_t newest = NewestArrivedLocked(now);
      if (newest > after_sequence && newest > k0_) {
        Frame f;
        f.sequence = newest;
        f.timestamp = ArrivalLocked(newest);
        if (options_.render) {
          Rng rng = FrameRngLocked(newest);
          rng.Uniform();  // the arrival jitter's draw
          absl::StatusOr<cv::Mat> image = robot_->RenderAt(f.timestamp, rng);
          if (!image.ok()) return image.status();
          f.image = *std::move(image);
          ++rendered_;
        }
        return f;
      }
      if (now >= deadline) {
        return absl::DeadlineExceededError(absl::StrCat(
            "simulated camera: no frame after #", after_sequence, " by the deadline"));
      }
      const int64_t next = std::max({after_sequence, newest, k0_}) + 1;
      wake = std::min(ArrivalLocked(next), deadline);
    }
    clock_->SleepUntil(wake);  // a jump on a ManualClock, a real sleep on a SteadyClock
  }
}

absl::StatusOr<SimulatedRig> MakeSimulatedRig(const SimulatedRobotOptions& robot,
                                              const SimulatedCameraOptions& camera,
                                              bool lockstep) {
  SimulatedRig rig;
  if (lockstep) {
    rig.manual_clock = std::make_unique<ManualClock>();
    rig.clock = rig.manual_clock.get();
  } else {
    rig.clock = RealClock();
  }
  absl::StatusOr<std::unique_ptr<SimulatedRobot>> r = SimulatedRobot::Create(robot, rig.clock);
  if (!r.ok()) return r.status();
  rig.robot = *std::move(r);
  absl::StatusOr<std::unique_ptr<SimulatedCamera>> c =
      SimulatedCamera::Create(camera, rig.robot.get(), rig.clock);
  if (!c.ok()) return c.status();
  rig.camera = *std::move(c);
  return rig;
}

}  // namespace reps
