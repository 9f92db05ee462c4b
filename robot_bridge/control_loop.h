// The bridge's control loop (Sec. 3.8, DESIGN §6 and §8): camera frames set the clock and the
// arrival of every third frame is a control step (about 10 Hz). At each step the loop reads the
// joint, builds the observation (the 601-number vision state of preprocessor.h, or the joint
// state [theta, theta_dot, tau_prev]), samples the policy's torque increment, passes it through
// the App. C feedback (safety_feedback.h) and commands the torque, ramped over one step. Every
// 50 steps the roll-out ends and the robot is reset to the next of ten start angles at rest.
//
// Timing. The schedule is absolute in frame numbers: a roll-out's control frames are
// s0, s0 + 3, s0 + 6, ... (next += period, in frames), so processing latency never shifts the
// phase. A control frame the loop did not get to before the camera replaced it, or a step whose
// command is not sent within step_budget of its frame's arrival, is an overrun: counted, the
// cycle is skipped (never run late and never caught up in a burst) and the loop holds. While
// holding outside a roll-out the loop ticks on the steady clock at the control period, also with
// absolute deadlines (next += period; missed ticks are skipped and counted). The interval
// between consecutive control frames is recorded (stats().period).
//
// Safe hold: with no policy, a policy whose layout does not match, the learner unreachable for
// longer than learner_timeout, a stale frame (older than stale_frame_periods frame periods, or
// none in time), an overrun, an unusable frame, or the joint outside its safe range, the loop
// commands a zero torque increment (App. C feedback still applied), ends the roll-out (kept,
// marked ended_by_reset = false, with only the transitions whose next state arrived in time), and
// logs why. A joint past its hard limit, a non-finite joint reading or a robot error is an
// emergency stop: RobotInterface::EmergencyStop, and every later Tick() fails.
//
// Finished roll-outs go to the RolloutBuffer (durable); an UploadPump moves them to the learner.
// The policy is refreshed between roll-outs only.
//
// Not thread-safe: one thread calls Tick()/Run(); stats() may be called from that thread only
// (copy it out for others). Dependencies are borrowed and must outlive the loop.
#ifndef REPS_ROBOT_BRIDGE_CONTROL_LOOP_H_
#define REPS_ROBOT_BRIDGE_CONTROL_LOOP_H_

#include <array>
#include <atomic>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "client/runtime/policy.h"
#include "client/runtime/rng.h"
#include "client/runtime/rollout.h"
#include "robot_bridge/camera_source.h"
#include "robot_bridge/clock.h"
#include "robot_bridge/preprocessor.h"
#include "robot_bridge/robot_interface.h"
#include "robot_bridge/rollout_buffer.h"
#include "robot_bridge/safety_feedback.h"
#include "sim/robot_pendulum.h"

namespace reps {

// Where the loop gets its policy (the service client library's policy cache will implement it).
class PolicySource {
 public:
  virtual ~PolicySource() = default;
  struct Current {
    std::shared_ptr<const Policy> policy;  // null: none yet
    int64_t version = 0;
    uint64_t fingerprint = 0;  // of the policy's feature map (0: unknown, not checked)
    bool exploratory = false;  // the experiment's initial exploratory policy
  };
  // The newest policy held. Never blocks: implementations refresh in the background.
  virtual Current GetPolicy() = 0;
  // When the learner last answered, on the loop's clock; absl::InfinitePast() if never.
  virtual absl::Time LastContact() = 0;
};

enum class ObservationKind {
  kVision,  // preprocessor output: [image, difference, tau_prev] (601 by default)
  kJoints,  // [theta, theta_dot, tau_prev]
};

enum class HoldReason {
  kNone = 0,
  kNoPolicy,
  kPolicyMismatch,
  kLearnerUnreachable,
  kStaleFrame,
  kMissedDeadline,
  kBadFrame,
  kJointOutOfRange,
  kCameraRate,
  kShutdown,
};
inline constexpr int kNumHoldReasons = 10;
const char* HoldReasonName(HoldReason r);

// The ten start angles used by default: -pi + {-0.45, -0.35, ..., 0.45} (the paper does not list
// its ten; these spread around hanging down).
std::vector<double> DefaultStartAngles();
// Ten start angles spread over the joint's safe range instead, evenly from -3.7 to 0.5 rad
// (inside App. C's -5/4 pi and 1/4 pi; -0.43, 0.03 and 0.5 near upright), so that
// learning sees the states near upright from the start, as the pendulum's `uniform` does: a
// curriculum for learning runs, scored from DefaultStartAngles().
std::vector<double> SpreadStartAngles();
// Start angles in radians from text, separated by `separator` ("-0.3/0/0.3" with '/'):
// InvalidArgument naming the entry that is not a finite number. Range checks are the
// options' Validate().
absl::StatusOr<std::vector<double>> ParseStartAngles(absl::string_view text, char separator);

// The observation of one control step, shared by the control loop and the offline robot
// environment (robot_environment.h) so that both produce the same numbers: kVision ->
// preprocessor->Process(frame, tau_prev) ([image, difference, tau_prev], 601 by default);
// kJoints -> [theta, theta_dot, tau_prev] (the frame is not used). Errors from the preprocessor.
absl::Status BuildObservation(ObservationKind kind, const cv::Mat& frame, const JointState& joint,
                              double tau_prev, Preprocessor* preprocessor, Eigen::VectorXd* out);

// One control step as it happened, for the live view, logs and benchmarks.
struct StepRecord {
  int64_t rollout_index = 0;
  int64_t policy_version = 0;  // of the policy this roll-out runs (taken at its start)
  int step = 0;             // within the roll-out
  int64_t frame_sequence = 0;
  absl::Time frame_time;
  absl::Time command_time;  // when the torque was commanded
  JointState joint;
  double u = 0.0;           // the policy's increment, clipped to its bounds
  bool clipped = false;
  FeedbackTerms feedback;   // feedback.applied is the commanded torque
  double reward = 0.0;
};

struct ControlLoopOptions {
  ObservationKind observation = ObservationKind::kVision;
  PreprocessorOptions preprocessor;  // used for kVision
  SafetyFeedbackOptions feedback;
  int frames_per_step = 3;
  int steps_per_rollout = 50;
  std::vector<double> start_angles = DefaultStartAngles();  // used in turn
  double stale_frame_periods = 2.0;  // a frame older than this many frame periods is stale
  // The camera's real rate: when the last `rate_window_steps` control frames (at most a
  // roll-out's steps; counted across roll-outs) came, on average, more than `rate_tolerance` (a
  // fraction) sooner or later than the control period, the camera does not run at its nominal
  // rate (a device that ignores the requested rate, a stream at its own rate) and the loop
  // holds (kCameraRate): its steps would come too often or too seldom (before, a 60 fps stream
  // read as 30 ran the loop at 20 Hz without a word). The roll-out is not recorded, and no new
  // one starts until the rate, measured again over as many frames, is right.
  int rate_window_steps = 10;
  double rate_tolerance = 0.15;
  // The command must be sent within this many frame periods of its control frame's arrival.
  double step_budget_frame_periods = 1.0;
  absl::Duration learner_timeout = absl::Seconds(30);
  absl::Duration reset_timeout = absl::Seconds(30);
  // Safe range: leaving it holds and ends the roll-out. Hard limits: passing them is an
  // emergency stop. The joint's mechanical limit is at 1/2 pi == -3/2 pi.
  double safe_min_angle = -1.5 * 3.14159265358979323846 + 0.1;
  double safe_max_angle = 0.5 * 3.14159265358979323846 - 0.1;
  double safe_max_speed = 4.2;  // rad/s
  double hard_min_angle = -1.5 * 3.14159265358979323846;
  double hard_max_angle = 0.5 * 3.14159265358979323846;
  std::string worker_id = "robot-bridge";
  // Roll-out ids are "<prefix>-<6-digit counter>"; make the prefix unique per bridge run (the
  // binary uses the worker id and the start time) so ids never repeat across restarts.
  std::string rollout_id_prefix = "robot-bridge";
  uint64_t seed = 1;  // the policy's exploration noise
  // ExperimentConfig.exploration_hold_steps: while the policy is the exploratory one, each draw
  // is kept for this many control steps (client/runtime/held_draw_policy.h), as reps-sim's
  // workers do; 1 draws anew every step. Learned policies always draw every step.
  int exploration_hold_steps = 1;
  // The reward of Sec. 3.8 (sim/robot_pendulum.h): exp(-(1.5 theta)^2) - 2 (theta - 0.25)
  // [theta > 0.25] - 0.0005 u^2, theta measured at the step, u the torque increment.
  std::function<double(double theta, double u)> reward = RobotReward;
  std::function<void(const StepRecord&)> on_step;  // optional
  std::function<void(std::string_view)> log;       // default: one line to stderr

  // frames_per_step, steps_per_rollout >= 1; >= 1 start angle, each inside the safe range;
  // periods and timeouts > 0; safe range inside the hard limits; sub-options valid; a reward.
  absl::Status Validate() const;
  int observation_dim() const;
};

struct IntervalStats {
  int64_t count = 0;
  absl::Duration last, min = absl::InfiniteDuration(), max, sum;
  absl::Duration mean() const { return count > 0 ? sum / count : absl::ZeroDuration(); }
  void Add(absl::Duration d);
};

struct LoopStats {
  int64_t control_steps = 0;
  int64_t rollouts_started = 0;
  int64_t rollouts_completed = 0;  // ended by the 50-step reset
  int64_t rollouts_cut = 0;        // ended by a hold (kept if they had a transition)
  int64_t rollouts_buffered = 0;
  // The roll-out that ended last, as recorded: its transitions (an action whose next
  // observation never came is dropped) and the sum of their rewards.
  int last_rollout_transitions = 0;
  double last_rollout_reward_sum = 0;
  int64_t buffer_errors = 0;
  int64_t overruns = 0;            // control cycles skipped because the loop was late
  int64_t hold_ticks = 0;
  int64_t hold_ticks_skipped = 0;  // hold ticks missed because a tick overran
  std::array<int64_t, kNumHoldReasons> holds{};  // hold events by reason
  HoldReason holding = HoldReason::kNone;        // current hold, kNone while running
  std::string last_hold_detail;
  IntervalStats period;   // between consecutive control frames within a roll-out
  IntervalStats latency;  // control frame arrival -> torque command
  bool emergency_stopped = false;
};

class ControlLoop {
 public:
  struct Deps {
    Clock* clock = nullptr;
    CameraSource* camera = nullptr;
    RobotInterface* robot = nullptr;
    PolicySource* policy = nullptr;
    RolloutBuffer* buffer = nullptr;
    UploadPump* pump = nullptr;  // optional: notified after each buffered roll-out
  };
  static absl::StatusOr<std::unique_ptr<ControlLoop>> Create(const ControlLoopOptions& options,
                                                             const Deps& deps);

  // kSourceEnded: the camera's recorded video ended (a replay's normal end, not a fault): the
  // robot holds, the partial roll-out is kept, and the caller stops (Shutdown parks the robot).
  enum class Event { kRolloutStarted, kStep, kRolloutCompleted, kHold, kSourceEnded };
  struct TickResult {
    Event event = Event::kStep;
    HoldReason reason = HoldReason::kNone;  // for kHold
  };
  // One unit of work: start a roll-out (reset, first step), one control step, or one hold tick.
  // Errors are fatal (emergency stop, camera gone for good): the robot is stopped.
  absl::StatusOr<TickResult> Tick();
  // Ticks until *stop is set or a fatal error; then holds, keeps the partial roll-out.
  absl::Status Run(const std::atomic<bool>* stop);
  // The experiment's exploration_hold_steps when the bridge learns it after Create (the learner
  // did not answer at start): used from the next roll-out on. Loop thread only; k < 1 means 1.
  void SetExplorationHoldSteps(int k) { hold_steps_ = k < 1 ? 1 : k; }
  // Holds and ends the current roll-out (kShutdown). Safe to call at any time from the loop thread.
  absl::Status Shutdown();

  const LoopStats& stats() const { return stats_; }

 private:
  ControlLoop(const ControlLoopOptions& options, const Deps& deps, Preprocessor preprocessor,
              SafetyFeedback feedback);

  absl::StatusOr<TickResult> StartRollout();
  absl::StatusOr<TickResult> ContinueRollout();
  // Reads the joint, builds the observation, appends it; finishes or acts. `frame` arrived on
  // schedule.
  absl::StatusOr<TickResult> ControlStep(const Frame& frame);
  // Commands the hold torque (u = 0, feedback applied), ends any roll-out (EndRollout drops an
  // action whose next observation never arrived), counts and logs; paces idle hold ticks.
  absl::StatusOr<TickResult> Hold(HoldReason reason, const std::string& detail);
  absl::Status CommandHold();
  absl::Status EmergencyStop(const std::string& why);
  absl::StatusOr<TickResult> SourceEnded(const absl::Status& why);
  // What a failed WaitForFrame means: DeadlineExceeded a stale-frame hold (`stale_detail`),
  // OutOfRange the end of a recorded video (SourceEnded), anything else a lost camera.
  absl::StatusOr<TickResult> CameraProblem(const absl::Status& s, const std::string& stale_detail);
  // The camera's frame interval over the next `frames` frames, or WaitForFrame's error.
  absl::StatusOr<absl::Duration> MeasureFrameInterval(int frames);
  // The frame interval's problem, if it is off the nominal one by more than rate_tolerance
  // (`how` says how it was measured), for the camera-rate hold.
  std::optional<std::string> RateProblem(absl::Duration frame_interval,
                                         const std::string& how) const;
  int RateWindow() const;
  void EndRollout(bool completed);
  std::optional<std::string> LearnerProblem() const;
  void Log(const std::string& line) const;
  absl::Duration frame_period() const;
  absl::Duration control_period() const { return frame_period() * options_.frames_per_step; }

  const ControlLoopOptions options_;
  int hold_steps_;  // options_.exploration_hold_steps, or SetExplorationHoldSteps's
  const Deps deps_;
  Preprocessor preprocessor_;
  SafetyFeedback feedback_;
  Rng rng_;
  LoopStats stats_;

  enum class State { kIdle, kRunning, kStopped };
  State state_ = State::kIdle;
  std::string stop_reason_;
  bool logged_held_exploration_ = false;  // the first held roll-out says so, once
  double tau_prev_ = 0.0;
  int64_t last_sequence_ = 0;     // newest frame sequence seen
  int64_t next_control_seq_ = 0;  // the control frame the schedule expects next
  absl::Time last_control_time_;  // arrival of the previous control frame
  std::deque<absl::Duration> recent_intervals_;  // the last control intervals (across roll-outs)
  bool rate_suspect_ = false;    // a camera-rate hold happened: measure before the next roll-out
  bool discard_rollout_ = false;  // EndRollout drops the roll-out (taken at the wrong rate)
  std::optional<absl::Time> next_hold_tick_;
  int64_t rollout_index_ = 0;     // roll-outs started so far
  // The roll-out being recorded.
  std::shared_ptr<const Policy> policy_;
  int64_t policy_version_ = 0;
  uint64_t policy_fingerprint_ = 0;  // of that policy's feature map (Current::fingerprint)
  int step_ = 0;
  std::vector<Eigen::VectorXd> observations_;
  std::vector<double> actions_, raw_actions_, rewards_;  // applied u, its Gaussian draw, r
  std::vector<uint8_t> clipped_;
  std::vector<std::array<double, 3>> measured_;  // per step: theta, theta_dot, applied torque
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_CONTROL_LOOP_H_
