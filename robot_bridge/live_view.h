// What `reps-robot-bridge --show=DIR` writes: a live view and the true joint trajectories.
//   DIR/live.png         every `every` control steps: the camera frame, the two 15 x 20 feature
//                        images of the vision state (the current image and its difference to
//                        the previous control step, as the preprocessor computes them), and the
//                        torque trace (applied torque and the policy's increment u) of the last
//                        `trace_steps` steps. Replaced atomically (a viewer never sees half).
//   DIR/trajectories.csv one row per control step: rollout,step,policy_version,theta,theta_dot,
//                        u,torque,reward (the joint as measured, which the vision state does not
//                        contain; the server's roll-outs hold only the observations).
//   DIR/phase.png        after every roll-out: the last `phase_rollouts` roll-outs' (theta,
//                        theta_dot) trajectories coloured by the applied torque (Fig. 8a).
// FrameTap is a CameraSource decorator that remembers the frames it hands out, so the view can
// show the frame of the step the loop just took. LiveView is called from the loop thread only
// (not thread-safe); writing a PNG takes a few milliseconds, so with a real-time loop keep
// `every` large or accept the overruns it may cause.
#ifndef REPS_ROBOT_BRIDGE_LIVE_VIEW_H_
#define REPS_ROBOT_BRIDGE_LIVE_VIEW_H_

#include <cstdint>
#include <deque>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "opencv2/core.hpp"
#include "robot_bridge/camera_source.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/preprocessor.h"

namespace reps {

class FrameTap : public CameraSource {
 public:
  explicit FrameTap(CameraSource* inner) : inner_(inner) {}
  absl::StatusOr<Frame> WaitForFrame(int64_t after_sequence, absl::Time deadline) override
      ABSL_LOCKS_EXCLUDED(mu_);
  absl::Duration frame_period() const override { return inner_->frame_period(); }
  // The last frame handed out (empty image before the first).
  Frame last() const ABSL_LOCKS_EXCLUDED(mu_);

 private:
  CameraSource* const inner_;
  mutable absl::Mutex mu_;
  Frame last_ ABSL_GUARDED_BY(mu_);
};

struct LiveViewOptions {
  std::string directory;     // created if missing
  int every = 10;            // live.png every this many control steps; >= 1
  int trace_steps = 100;     // steps in the torque trace; >= 2
  int phase_rollouts = 10;   // roll-outs in phase.png; >= 1
  PreprocessorOptions preprocessor;  // the feature images shown (the loop's own options)
  absl::Status Validate() const;
};

// One roll-out's measured joint trajectory.
struct JointTrajectory {
  int64_t rollout_index = 0;
  int64_t policy_version = 0;
  std::vector<double> theta, theta_dot, torque;
};

// The phase plot of Fig. 8a: theta vs theta_dot, each trajectory a line coloured by the applied
// torque. InvalidArgument if there is no point at all.
absl::Status WritePhasePlot(const std::vector<JointTrajectory>& trajectories,
                            const std::string& title, const std::string& path);

class LiveView {
 public:
  static absl::StatusOr<std::unique_ptr<LiveView>> Create(const LiveViewOptions& options,
                                                          FrameTap* tap);

  // A control step as the loop reports it (ControlLoopOptions::on_step), with the policy
  // version in use. Writes live.png when due. Errors (a full disk) are returned, not fatal.
  absl::Status OnStep(const StepRecord& rec, int64_t policy_version);
  // The roll-out `rollout_index` ended: rewrites phase.png.
  absl::Status OnRolloutEnd(int64_t rollout_index);

  int64_t images_written() const { return images_; }
  const std::vector<JointTrajectory>& recent() const { return recent_; }

 private:
  LiveView(const LiveViewOptions& options, FrameTap* tap, Preprocessor pre);

  const LiveViewOptions options_;
  FrameTap* const tap_;
  Preprocessor preprocessor_;
  std::ofstream csv_;
  int64_t steps_ = 0;
  int64_t images_ = 0;
  // Feature image of the previous control step in the same roll-out (for the difference).
  cv::Mat previous_feature_;
  int64_t previous_rollout_ = -1;
  std::deque<StepRecord> trace_;
  std::vector<JointTrajectory> recent_;  // newest last; at most phase_rollouts
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_LIVE_VIEW_H_
