// SimulatedCamera: the CameraSource of `--camera=sim`, frames of a SimulatedRobot rendered at
// about 30 Hz. Frame k (sequence numbers 1, 2, ...) arrives at
//   origin + (k - k0) * period + jitter_k,   jitter_k ~ U(-jitter, +jitter), |jitter| < period/2,
// drawn, with the frame's sensor noise, from Rng(seed).Fork(k - k0): the schedule and the images
// are fixed by the seed, whichever frames a reader happens to fetch and however many frames came
// before the last Restart. Because the control loop acts on every third frame, the time between
// control steps varies by up to +-2 jitter: the transition noise of Sec. 3.8. Restart() moves the
// origin to Now() with a new seed (the offline environment draws one per roll-out from its Rng);
// sequence numbers keep growing.
//
// Frames are rendered lazily, when WaitForFrame returns them: the camera sleeps on the clock
// until the frame's arrival and renders the robot's pose at that instant. On a ManualClock the
// sleep is a jump of the clock (--lockstep: no thread, no real waiting, exact poses); on a
// SteadyClock it is a real sleep, bounded by the caller's deadline. A frame that had already
// arrived when asked for is rendered at the robot's current time (at most one frame period after
// its timestamp; only a late reader sees that). render = false gives frames with an empty image
// (timing only: joint-state runs skip the ~2 ms rendering).
// Thread-safe (one mutex, never held while sleeping); robot and clock must outlive the camera.
#ifndef REPS_ROBOT_BRIDGE_SIMULATED_CAMERA_H_
#define REPS_ROBOT_BRIDGE_SIMULATED_CAMERA_H_

#include <cstdint>
#include <memory>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/runtime/rng.h"
#include "robot_bridge/camera_source.h"
#include "robot_bridge/clock.h"
#include "robot_bridge/simulated_robot.h"

namespace reps {

struct SimulatedCameraOptions {
  double fps = 30.0;                              // nominal frame rate
  absl::Duration jitter = absl::Milliseconds(3);  // bound of each arrival's uniform deviation
  uint64_t seed = 1;                              // schedule and sensor noise
  bool render = true;                             // false: frames carry an empty image

  // fps finite in (0, 1000]; 0 <= jitter < period / 2 (frames stay in order).
  absl::Status Validate() const;
  absl::Duration period() const { return absl::Seconds(1.0 / fps); }
};

class SimulatedCamera : public CameraSource {
 public:
  static absl::StatusOr<std::unique_ptr<SimulatedCamera>> Create(
      const SimulatedCameraOptions& options, SimulatedRobot* robot, Clock* clock);

  // As CameraSource: the newest frame after `after_sequence`, sleeping on the clock until its
  // arrival if none has arrived yet; DeadlineExceeded (the clock then at the deadline) if the
  // next frame arrives after `deadline`; errors of the robot's physics are passed on.
  absl::StatusOr<Frame> WaitForFrame(int64_t after_sequence, absl::Time deadline) override
      ABSL_LOCKS_EXCLUDED(mu_);
  absl::Duration frame_period() const override { return period_; }

  // A new schedule from clock->Now() with a new seed; the next frame is the newest sequence so
  // far + 1, arriving one period (+ jitter) from now.
  void Restart(uint64_t seed) ABSL_LOCKS_EXCLUDED(mu_);
  // When frame `sequence` arrives (sequences before the current schedule's first: InfinitePast).
  absl::Time Arrival(int64_t sequence) const ABSL_LOCKS_EXCLUDED(mu_);
  int64_t frames_rendered() const ABSL_LOCKS_EXCLUDED(mu_);

 private:
  SimulatedCamera(const SimulatedCameraOptions& options, SimulatedRobot* robot, Clock* clock);

  absl::Time ArrivalLocked(int64_t k) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Frame k's generator: base_.Fork(k - k0), its jitter draw first, then its sensor noise.
  Rng FrameRngLocked(int64_t k) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The newest sequence arrived by `t` (k0 if none of this schedule yet).
  int64_t NewestArrivedLocked(absl::Time t) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const SimulatedCameraOptions options_;
  const absl::Duration period_;
  SimulatedRobot* const robot_;
  Clock* const clock_;

  mutable absl::Mutex mu_;
  Rng base_ ABSL_GUARDED_BY(mu_);  // Rng(seed); frame k draws from base_.Fork(k - k0_)
  absl::Time origin_ ABSL_GUARDED_BY(mu_);
  int64_t k0_ ABSL_GUARDED_BY(mu_) = 0;  // the schedule's frames are k0 + 1, k0 + 2, ...
  int64_t rendered_ ABSL_GUARDED_BY(mu_) = 0;
};

// The simulated robot and camera on one clock: what `--robot=sim --camera=sim` builds.
// lockstep = true runs them on an owned ManualClock (faster than real time, deterministic);
// false on the process's SteadyClock. Members are destroyed in reverse order: camera first.
struct SimulatedRig {
  std::unique_ptr<ManualClock> manual_clock;  // set when lockstep
  Clock* clock = nullptr;                     // manual_clock.get() or RealClock()
  std::unique_ptr<SimulatedRobot> robot;
  std::unique_ptr<SimulatedCamera> camera;
};
absl::StatusOr<SimulatedRig> MakeSimulatedRig(const SimulatedRobotOptions& robot,
                                              const SimulatedCameraOptions& camera,
                                              bool lockstep);

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_SIMULATED_CAMERA_H_
