// reps-robot-bridge: the robot side of Sec. 3.8 against a reps-server. Camera frames become the
// vision state (or the joint state), the policy's torque increment goes through the App. C
// feedback to the robot every third frame, finished 50-step roll-outs go to an on-disk buffer
// and from there through the client library's uploader to the learner; the policy is refreshed
// between roll-outs. Thin: flags -> objects (robot_bridge/*, client/rpc/*) -> ControlLoop::Tick.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <deque>
#include <map>
#include <memory>
#include <string>
#include <thread>

#include "absl/flags/flag.h"
#include "absl/flags/usage.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "client/cli/connection_flags.h"
#include "client/cli/help_flags.h"
#include "client/rpc/experiment_name.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/rollout_uploader.h"
#include "client/runtime/policy.h"
#include "robot_bridge/camera_source.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/learner_link.h"
#include "robot_bridge/live_view.h"
#include "robot_bridge/robot_interface.h"
#include "robot_bridge/rollout_buffer.h"
#include "robot_bridge/safety_feedback.h"
#include "robot_bridge/simulated_camera.h"
#include "robot_bridge/simulated_robot.h"
#include "sim/robot_pendulum.h"

ABSL_FLAG(std::string, experiment, "robot-vision",
          "The experiment on the server (deploy/experiments/robot-vision.textproto or "
          "robot-joints.textproto).");
ABSL_FLAG(std::string, observation, "vision",
          "vision: the 601 numbers of Fig. 7 (15x20 image, its difference to the previous "
          "control step, previous torque); joints: [theta, theta_dot, previous torque]. Must "
          "match the experiment's observation dim (checked when the server answers).");
ABSL_FLAG(std::string, robot, "sim",
          "sim: the simulated robot pendulum (sim/robot_pendulum.h). No real driver is built into "
          "this binary: a real robot plugs in by implementing reps::RobotInterface "
          "(robot_bridge/robot_interface.h: ReadJointState, CommandTorque with a ramp, "
          "MoveToStart, EmergencyStop), registering a factory with RegisterRobotDriver(name, ...) "
          "in a binary linked with it, and choosing --robot=<name> --robot_config=<string>.");
ABSL_FLAG(std::string, robot_config, "",
          "Configuration string passed to a registered driver's factory (ignored for sim).");
ABSL_FLAG(std::string, camera, "sim",
          "sim: frames rendered from the simulated robot (needs --robot=sim); otherwise a "
          "device index (\"0\"), a video file or a stream URL (contains \"://\"), read by "
          "OpenCvCamera's grabber thread (640x480 BGR expected).");
ABSL_FLAG(double, camera_fps, 30.0,
          "Nominal camera frame rate (the simulated camera's rate; a device's requested rate).");
ABSL_FLAG(int, frames_per_step, 3,
          "Loop rate: a control step at every Nth camera frame (3 at 30 Hz: ~10 Hz); 1..100.");
ABSL_FLAG(int, steps_per_rollout, 50, "Control steps per roll-out before the reset.");
ABSL_FLAG(std::string, safety, "paper",
          "App. C feedback constants: paper (the printed constants; the damper opposes the "
          "motion toward a limit, the reading of App. C's damper whose two printed branches "
          "disagree, see robot_bridge/safety_feedback.h), sim-tuned (motor limit 2.5 N m, bound "
          "rate 1 N m/step, +-2 rad/s set-points, gravity term -4.5 sin theta) or sim-envelope "
          "(sim-tuned with the paper's set-points lowered by a braking envelope for the "
          "simulated rod where the brake cannot win), both applied by the bridge once per "
          "control step, or servo (App. C's printed constants plus a braking envelope near the "
          "stops, run by the drive every 1 ms on the commanded torque, which the policy moves "
          "within +-2.5 N m or +-max_abs_torque; the drive may use up to 20 N m for the "
          "feedback terms; needs a driver with SetServoFeedback, as --robot=sim has); see "
          "robot_bridge/README.md for why the simulated motor needs them.");
ABSL_FLAG(double, max_abs_torque, 0.0,
          "Overrides the preset's motor limit |tau| <= this in N m (0: the preset's; paper: "
          "none; servo: the commanded torque's limit, the drive's peak staying 20 N m).");
ABSL_FLAG(double, safe_max_speed, 4.2,
          "|theta_dot| above this (rad/s) holds and ends the roll-out.");
ABSL_FLAG(double, max_increment, 1.0,
          "Largest torque increment |u| (N m per step) the bridge accepts: the experiment's "
          "action bounds must lie inside [-this, this].");
ABSL_FLAG(double, intensity_scale, 1.0 / 255.0,
          "--observation=vision: feature units per 8-bit intensity level of the red-minus-"
          "brightness image (Fig. 7). The experiment's fixed value bandwidths of the image and "
          "the difference image (robot-vision: 0.5 and 1.4, Sec. 3.8) are in these units (the "
          "torque's 4.0 is in N m), so a camera that sees the rod smaller or larger than the "
          "paper's may need another scale; the iterations' dual dimension (reps-cli curve) "
          "shows how many principal components the dual keeps (the paper: 100-200).");
ABSL_FLAG(double, sim_disturbance_std, 0.0,
          "--robot=sim: the sd (N m) of an external torque on the simulated rod, redrawn every "
          "100 ms of simulated time from --seed (process noise: vibration, cable drag); 0, the "
          "default: none, so the frame timing is the only transition noise (Sec. 3.8). With an "
          "sd above the gear's friction (0.1 N m) a rod at rest near upright on its holding "
          "torque falls, as a real one would.");
ABSL_FLAG(bool, lockstep, false,
          "Simulated robot and camera on a manual clock that jumps to each frame: faster than "
          "real time, same control loop (needs --robot=sim --camera=sim).");
ABSL_FLAG(std::string, pace, "auto",
          "learner: between roll-outs wait (clock frozen) until the server still needs data "
          "for its next update, so --lockstep does not outrun the learner; free: never wait. "
          "auto: learner with --lockstep, free otherwise (learner needs --lockstep).");
ABSL_FLAG(uint64_t, seed, 1,
          "Seeds the policy's exploration noise and the simulated camera's timing and noise.");
ABSL_FLAG(int64_t, max_rollouts, 0,
          "Stop after this many roll-outs were recorded (0: no limit).");
ABSL_FLAG(int64_t, until_iteration, 0,
          "Stop once the server has completed this many learner updates (0: no limit).");
ABSL_FLAG(double, max_seconds, 0.0,
          "Begin the stop after this many seconds of real time: the roll-out is cut, the robot "
          "parked and the buffer drained, which takes a little longer (0: no limit).");
ABSL_FLAG(std::string, buffer_dir, "reps-robot-buffer",
          "Directory of the offline buffer: every finished roll-out is stored durably in "
          "<buffer_dir>/<experiment>/ first and removed once the learner acknowledged it; a "
          "bridge restarted with the same --buffer_dir and --experiment sends what is left. A "
          "roll-out the learner refuses for good is moved to <buffer_dir>/<experiment>/refused/ "
          "with the reason beside it, never deleted.");
ABSL_FLAG(absl::Duration, hold_after_unreachable, absl::Seconds(30),
          "Safe hold once the learner has not answered for this long (on the loop's clock: "
          "simulated time with --lockstep).");
ABSL_FLAG(absl::Duration, policy_poll, absl::Seconds(1),
          "Real-time runs: how often a background thread asks for a newer policy (used from "
          "the next roll-out on). --lockstep asks between roll-outs instead.");
ABSL_FLAG(std::string, show, "",
          "Directory for the live view: live.png (camera frame, the two 15x20 feature images, "
          "torque trace) every --show_every steps, trajectories.csv (the measured joint at "
          "every step) and phase.png (theta vs theta_dot coloured by torque, Fig. 8a) after "
          "every roll-out. Each run starts these files afresh; the learner's stored roll-outs "
          "keep every run's joint states (reps-cli rollouts phase-plot). Empty: none.");
ABSL_FLAG(int, show_every, 10, "--show: write live.png every this many control steps.");
ABSL_FLAG(double, progress_seconds, 2.0,
          "A line per roll-out always; while holding, a status line every this many seconds "
          "(0: none).");
ABSL_FLAG(std::string, worker_id, "",
          "Worker id reported to the server; also the start of the roll-out ids. Empty: "
          "robot-<hostname>.");
ABSL_FLAG(int, evaluate, 0,
          "Instead of learning: run this many roll-outs with the current policy's mean action "
          "(no exploration noise), upload nothing, and report how many end within "
          "--eval_radius of upright for the last --eval_last_steps steps (the issue's swing-up "
          "criterion: at least half of 20). 0: off.");
ABSL_FLAG(std::string, eval_action, "mean",
          "--evaluate: mean (the policy's mean action, no exploration noise) | sample (actions "
          "drawn from the policy with its noise, as in learning; the offline runner reports "
          "both).");
ABSL_FLAG(double, eval_radius, 0.3, "--evaluate: |theta| <= this (rad) counts as upright.");
ABSL_FLAG(int, eval_last_steps, 10, "--evaluate: the roll-out's last this many steps must be upright.");
ABSL_FLAG(absl::Duration, drain_timeout, absl::Seconds(15),
          "On stop: how long to keep uploading buffered roll-outs, the upload in flight at the "
          "stop included (what is left stays on disk).");

namespace reps {
namespace {

std::atomic<int> g_signal{0};

void OnSignal(int sig) {
  if (g_signal.exchange(sig) != 0) {
    static const char kMsg[] = "reps-robot-bridge: second signal, exiting now\n";
    (void)!write(STDERR_FILENO, kMsg, sizeof(kMsg) - 1);
    _exit(130);
  }
}

// One line of the loop's or the upload pump's log, "[robot-bridge] ...", on stdout.
void BridgeLog(std::string_view line) {
  std::printf("[robot-bridge] %.*s\n", static_cast<int>(line.size()), line.data());
  std::fflush(stdout);
}

int Fail(const absl::Status& s, int code = 1) {
  std::fprintf(stderr, "reps-robot-bridge: %s\n", std::string(s.message()).c_str());
  return code;
}

std::string Sanitize(std::string s) {
  for (char& c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) c = '-';
  }
  if (s.size() > 60) s.resize(60);
  if (!s.empty() && s[0] == '.') s[0] = '_';
  return s;
}

std::string DefaultWorkerId() {
  char host[256] = {0};
  if (gethostname(host, sizeof(host) - 1) != 0 || host[0] == '\0') std::strcpy(host, "host");
  return absl::StrCat("robot-", Sanitize(host));
}

// Everything the flags decide, checked before anything starts.
struct Settings {
  LearnerClientOptions client;
  std::string experiment;
  ControlLoopOptions loop;
  std::string robot, robot_config, camera;
  double camera_fps = 30;
  double max_increment = 1;
  double sim_disturbance_std = 0;
  bool lockstep = false;
  bool pace_learner = false;
  uint64_t seed = 1;
  int64_t max_rollouts = 0, until_iteration = 0;
  double max_seconds = 0, progress_seconds = 0;
  std::string buffer_dir, show;
  int show_every = 10;
  absl::Duration policy_poll, drain_timeout;
  int evaluate = 0;
  bool eval_sample = false;  // --eval_action=sample
  double eval_radius = 0.3;
  int eval_last_steps = 10;
};

absl::StatusOr<Settings> SettingsFromFlags() {
  Settings s;
  absl::StatusOr<LearnerClientOptions> co = ClientOptionsFromFlags();
  if (!co.ok()) return co.status();
  s.client = *co;
  s.experiment = absl::GetFlag(FLAGS_experiment);
  if (s.experiment.empty()) return absl::InvalidArgumentError("--experiment is empty");
  // The server's rule for names; the name is also a directory of the offline buffer, so "a/b"
  // or ".." must not get that far.
  if (!ValidateExperimentName(s.experiment, "--experiment").ok()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--experiment='", s.experiment, "' is not an experiment name (1-64 of [a-z0-9_-], "
        "first a letter or digit)"));
  }
  const std::string obs = absl::GetFlag(FLAGS_observation);
  if (obs == "vision") {
    s.loop.observation = ObservationKind::kVision;
  } else if (obs == "joints") {
    s.loop.observation = ObservationKind::kJoints;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("--observation='", obs, "' is not valid; valid: vision, joints"));
  }
  s.loop.preprocessor.intensity_scale = absl::GetFlag(FLAGS_intensity_scale);
  if (!std::isfinite(s.loop.preprocessor.intensity_scale) ||
      !(s.loop.preprocessor.intensity_scale > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("--intensity_scale=",
                                                   s.loop.preprocessor.intensity_scale,
                                                   " is not valid; need finite > 0"));
  }
  s.robot = absl::GetFlag(FLAGS_robot);
  s.robot_config = absl::GetFlag(FLAGS_robot_config);
  s.camera = absl::GetFlag(FLAGS_camera);
  if (s.robot.empty()) return absl::InvalidArgumentError("--robot is empty; valid: sim");
  s.sim_disturbance_std = absl::GetFlag(FLAGS_sim_disturbance_std);
  if (!std::isfinite(s.sim_disturbance_std) || s.sim_disturbance_std < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--sim_disturbance_std=", s.sim_disturbance_std, " is not valid; need finite >= 0"));
  }
  if (s.sim_disturbance_std > 0 && s.robot != "sim") {
    return absl::InvalidArgumentError(absl::StrCat(
        "--sim_disturbance_std=", s.sim_disturbance_std,
        " is for the simulated robot; got --robot=", s.robot));
  }
  if (s.camera.empty()) {
    return absl::InvalidArgumentError("--camera is empty; valid: sim, a device index, a file, a URL");
  }
  if (s.camera == "sim" && s.robot != "sim") {
    return absl::InvalidArgumentError(absl::StrCat(
        "--camera=sim renders the simulated robot and needs --robot=sim (got --robot=", s.robot,
        ")"));
  }
  s.camera_fps = absl::GetFlag(FLAGS_camera_fps);
  if (!(s.camera_fps > 0 && s.camera_fps <= 1000)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--camera_fps=", s.camera_fps, " is not valid; need (0, 1000]"));
  }
  if (s.camera == "sim") {
    // The simulated camera's arrival jitter (3 ms) must stay below half a frame period.
    const double max_fps = 0.5 / absl::ToDoubleSeconds(SimulatedCameraOptions().jitter);
    if (s.camera_fps >= max_fps) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "--camera_fps=%g is not valid with --camera=sim; need < %.1f (its 3 ms frame jitter "
          "must stay below half a frame period)", s.camera_fps, max_fps));
    }
  }
  s.lockstep = absl::GetFlag(FLAGS_lockstep);
  if (s.lockstep && (s.robot != "sim" || s.camera != "sim")) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--lockstep needs --robot=sim --camera=sim (got --robot=", s.robot, " --camera=",
        s.camera, "): a real robot or camera cannot wait for a manual clock"));
  }
  const std::string pace = absl::GetFlag(FLAGS_pace);
  if (pace == "auto") {
    s.pace_learner = s.lockstep;
  } else if (pace == "learner") {
    if (!s.lockstep) {
      return absl::InvalidArgumentError(
          "--pace=learner needs --lockstep (a real-time robot cannot be paused between "
          "roll-outs without a hold); use --pace=free or add --lockstep");
    }
    s.pace_learner = true;
  } else if (pace != "free") {
    return absl::InvalidArgumentError(
        absl::StrCat("--pace='", pace, "' is not valid; valid: auto, learner, free"));
  }
  s.loop.frames_per_step = absl::GetFlag(FLAGS_frames_per_step);
  if (s.loop.frames_per_step < 1 || s.loop.frames_per_step > 100) {
    // 100 frames at 30 fps is a 3.3 s control period, far beyond any swing-up controller.
    return absl::InvalidArgumentError(absl::StrCat(
        "--frames_per_step=", s.loop.frames_per_step, " is not valid; need 1..100"));
  }
  s.loop.steps_per_rollout = absl::GetFlag(FLAGS_steps_per_rollout);
  if (s.loop.steps_per_rollout < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--steps_per_rollout=", s.loop.steps_per_rollout, " is not valid; need >= 1"));
  }
  const std::string safety = absl::GetFlag(FLAGS_safety);
  const double max_abs_torque = absl::GetFlag(FLAGS_max_abs_torque);
  // The sim presets are built for the simulated robot's motor, or for --max_abs_torque's.
  RobotPendulumOptions rod;
  if (max_abs_torque > 0 && std::isfinite(max_abs_torque)) rod.torque_limit = max_abs_torque;
  absl::StatusOr<SafetyFeedbackOptions> fb = FeedbackPreset(safety, rod);
  if (!fb.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--safety='", safety, "' is not valid: ", fb.status().message()));
  }
  s.loop.feedback = *fb;
  if (max_abs_torque < 0 || !std::isfinite(max_abs_torque)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--max_abs_torque=", max_abs_torque, " is not valid; need > 0 (or 0: the preset's)"));
  }
  // The paper's preset has no motor limit of its own. With servo the rod's torque_limit above
  // already set the command limit, and max_abs_torque stays the drive's peak.
  if (max_abs_torque > 0 && !s.loop.feedback.in_servo_loop) {
    s.loop.feedback.max_abs_torque = max_abs_torque;
  }
  s.loop.safe_max_speed = absl::GetFlag(FLAGS_safe_max_speed);
  if (!(s.loop.safe_max_speed > 0) || !std::isfinite(s.loop.safe_max_speed)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--safe_max_speed=", s.loop.safe_max_speed, " is not valid; need finite > 0"));
  }
  s.max_increment = absl::GetFlag(FLAGS_max_increment);
  if (!(s.max_increment > 0) || !std::isfinite(s.max_increment)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max_increment=", s.max_increment, " is not valid; need finite > 0"));
  }
  s.loop.learner_timeout = absl::GetFlag(FLAGS_hold_after_unreachable);
  if (!(s.loop.learner_timeout > absl::ZeroDuration()) ||
      s.loop.learner_timeout == absl::InfiniteDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--hold_after_unreachable=", absl::FormatDuration(s.loop.learner_timeout),
                     " is not valid; need finite > 0"));
  }
  s.seed = absl::GetFlag(FLAGS_seed);
  s.loop.seed = s.seed;
  s.max_rollouts = absl::GetFlag(FLAGS_max_rollouts);
  s.until_iteration = absl::GetFlag(FLAGS_until_iteration);
  s.max_seconds = absl::GetFlag(FLAGS_max_seconds);
  s.progress_seconds = absl::GetFlag(FLAGS_progress_seconds);
  for (auto [name, v] : {std::pair<const char*, double>{"max_rollouts", double(s.max_rollouts)},
                         {"until_iteration", double(s.until_iteration)},
                         {"max_seconds", s.max_seconds},
                         {"progress_seconds", s.progress_seconds}}) {
    if (!(v >= 0) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(absl::StrCat("--", name, "=", v, " is not valid; need >= 0"));
    }
  }
  s.buffer_dir = absl::GetFlag(FLAGS_buffer_dir);
  if (s.buffer_dir.empty()) return absl::InvalidArgumentError("--buffer_dir is empty");
  s.show = absl::GetFlag(FLAGS_show);
  s.show_every = absl::GetFlag(FLAGS_show_every);
  if (s.show_every < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("--show_every=", s.show_every, " is not valid; need >= 1"));
  }
  s.policy_poll = absl::GetFlag(FLAGS_policy_poll);
  if (!(s.policy_poll > absl::ZeroDuration()) || s.policy_poll == absl::InfiniteDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--policy_poll=", absl::FormatDuration(s.policy_poll), " is not valid; need finite > 0"));
  }
  s.drain_timeout = absl::GetFlag(FLAGS_drain_timeout);
  if (s.drain_timeout < absl::ZeroDuration() || s.drain_timeout > absl::Hours(24)) {
    return absl::InvalidArgumentError(absl::StrCat("--drain_timeout=",
                                                   absl::FormatDuration(s.drain_timeout),
                                                   " is not valid; need 0 to 24h"));
  }
  s.evaluate = absl::GetFlag(FLAGS_evaluate);
  const std::string eval_action = absl::GetFlag(FLAGS_eval_action);
  if (eval_action != "mean" && eval_action != "sample") {
    return absl::InvalidArgumentError(
        absl::StrCat("--eval_action='", eval_action, "' is not valid; valid: mean, sample"));
  }
  s.eval_sample = eval_action == "sample";
  s.eval_radius = absl::GetFlag(FLAGS_eval_radius);
  s.eval_last_steps = absl::GetFlag(FLAGS_eval_last_steps);
  if (s.evaluate < 0) {
    return absl::InvalidArgumentError(absl::StrCat("--evaluate=", s.evaluate, " is not valid; need >= 0"));
  }
  if (!(s.eval_radius > 0) || !std::isfinite(s.eval_radius)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--eval_radius=", s.eval_radius, " is not valid; need finite > 0"));
  }
  if (s.eval_last_steps < 1 || s.eval_last_steps > s.loop.steps_per_rollout) {
    return absl::InvalidArgumentError(absl::StrCat("--eval_last_steps=", s.eval_last_steps,
                                                   " is not valid; need 1..--steps_per_rollout"));
  }
  if (s.evaluate > 0) s.pace_learner = false;
  std::string worker = absl::GetFlag(FLAGS_worker_id);
  if (worker.empty()) worker = DefaultWorkerId();
  if (worker.size() > 100) {
    return absl::InvalidArgumentError(absl::StrCat("--worker_id is ", worker.size(),
                                                   " characters; at most 100"));
  }
  s.loop.worker_id = worker;
  // Unique per run: a restarted bridge never reuses an id its predecessor may have sent.
  s.loop.rollout_id_prefix =
      absl::StrFormat("%s-%d-%d", Sanitize(worker), absl::ToUnixMillis(absl::Now()), getpid());
  if (absl::Status v = s.loop.Validate(); !v.ok()) return v;
  return s;
}

// The experiment as the server has it, checked against this bridge, and what the loop takes
// from it (exploration_hold_steps). Unavailable if the server does not answer (the bridge then
// starts holding, exploring with a new draw every step); other errors are final.
// The exit status for a failed CheckExperiment that is not UNAVAILABLE: the server answers an
// unknown experiment with INVALID_ARGUMENT (or NOT_FOUND), and a misfit is INVALID_ARGUMENT:
// a bad flag (2); anything else (a refused token, ...) is an error (1).
int CheckExitCode(const absl::Status& s) {
  return s.code() == absl::StatusCode::kInvalidArgument ||
                 s.code() == absl::StatusCode::kNotFound
             ? 2
             : 1;
}

// " (exploratory draws held K steps)" when the experiment holds its draws, else "".
std::string HeldDrawsText(int hold_steps) {
  return hold_steps > 1 ? absl::StrFormat(" (exploratory draws held %d steps)", hold_steps) : "";
}

// `timeout` bounds the call: the late check runs on the loop thread between hold ticks.
absl::Status CheckExperiment(LearnerClient& client, Settings& s,
                             absl::Duration timeout = absl::Seconds(5)) {
  CallOptions once;
  once.max_attempts = 1;
  once.timeout = timeout;
  absl::StatusOr<v1::GetExperimentResponse> got = client.GetExperiment(s.experiment, once);
  if (!got.ok()) {
    // A busy server (its thread quota: RESOURCE_EXHAUSTED) is asked again too.
    if (IsRetryable(got.status().code()) ||
        got.status().code() == absl::StatusCode::kResourceExhausted) {
      return absl::UnavailableError(got.status().message());
    }
    return absl::Status(got.status().code(),
                        absl::StrCat("--experiment=", s.experiment, ": ", got.status().message()));
  }
  const v1::ExperimentConfig& c = got->config();
  const int dim = s.loop.observation_dim();
  if (static_cast<int>(c.observation().dim()) != dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--experiment=", s.experiment, " has ", c.observation().dim(),
        "-dim observations but --observation=", absl::GetFlag(FLAGS_observation), " gives ", dim,
        " (vision: 601, joints: 3)"));
  }
  if (c.action_bounds().low_size() != 1) {
    return absl::InvalidArgumentError(absl::StrCat("--experiment=", s.experiment, " has ",
                                                   c.action_bounds().low_size(),
                                                   " action dims; the bridge applies 1"));
  }
  if (c.action_bounds().low(0) < -s.max_increment || c.action_bounds().high(0) > s.max_increment) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--experiment=", s.experiment, " allows torque increments in [", c.action_bounds().low(0),
        ", ", c.action_bounds().high(0), "] N m, outside --max_increment=", s.max_increment));
  }
  if (c.fixed_rollout_steps() != 0 &&
      static_cast<int>(c.fixed_rollout_steps()) != s.loop.steps_per_rollout) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--experiment=", s.experiment, " has fixed_rollout_steps ", c.fixed_rollout_steps(),
        " but --steps_per_rollout=", s.loop.steps_per_rollout));
  }
  // The server refuses a roll-out longer than max_rollout_steps (filled in at creation): every
  // roll-out of this run would be refused, so the misfit is a usage error now, before any data.
  if (c.max_rollout_steps() != 0 &&
      static_cast<uint32_t>(s.loop.steps_per_rollout) > c.max_rollout_steps()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--experiment=", s.experiment, " has max_rollout_steps ", c.max_rollout_steps(),
        " but --steps_per_rollout=", s.loop.steps_per_rollout,
        ": the learner would refuse every roll-out"));
  }
  // The server refuses a hold above the experiment's max_rollout_steps, so this fits an int.
  s.loop.exploration_hold_steps = std::max<int>(1, static_cast<int>(c.exploration_hold_steps()));
  return absl::OkStatus();
}

// The server's schedule, polled in the background (stop conditions, progress, contact).
class StatusMonitor {
 public:
  struct Snapshot {
    bool reachable = false;
    bool answered = false;  // at least once
    int64_t iteration = -1;
    int64_t latest_version = 0;
    int64_t until_update = -1;
    std::string state, error;
  };
  StatusMonitor(LearnerClient* client, std::string experiment, CachedPolicySource* contact)
      : client_(client), experiment_(std::move(experiment)), contact_(contact) {}
  ~StatusMonitor() { Stop(); }

  // One GetStatus now (also used directly for pacing).
  Snapshot Poll() {
    v1::GetStatusRequest req;
    req.set_experiment(experiment_);
    CallOptions once;
    once.max_attempts = 1;
    once.timeout = absl::Seconds(5);
    once.cancel = &cancel_;
    absl::StatusOr<v1::GetStatusResponse> st = client_->GetStatus(req, once);
    absl::MutexLock lock(&mu_);
    if (st.ok() && st->experiments_size() == 1) {
      const v1::ExperimentStatus& e = st->experiments(0);
      snap_.reachable = snap_.answered = true;
      snap_.iteration = e.iteration();
      snap_.latest_version = e.policy_version();
      snap_.until_update = e.rollouts_until_update();
      snap_.state = e.state();
      snap_.error.clear();
      contact_->NoteContact();
    } else {
      snap_.reachable = false;
      snap_.error = st.ok() ? "no such experiment in the status" : std::string(st.status().message());
    }
    return snap_;
  }
  Snapshot last() const {
    absl::MutexLock lock(&mu_);
    return snap_;
  }
  void Start() {
    thread_ = std::thread([this] {
      for (;;) {
        Poll();
        absl::MutexLock lock(&mu_);
        auto stopped = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stop_; };
        if (mu_.AwaitWithTimeout(absl::Condition(&stopped), absl::Milliseconds(500))) return;
      }
    });
  }
  void Stop() {
    {
      absl::MutexLock lock(&mu_);
      stop_ = true;
    }
    cancel_.Cancel();
    if (thread_.joinable()) thread_.join();
  }

 private:
  LearnerClient* const client_;
  const std::string experiment_;
  CachedPolicySource* const contact_;
  Canceller cancel_;
  mutable absl::Mutex mu_;
  Snapshot snap_ ABSL_GUARDED_BY(mu_);
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

// --evaluate runs the mean action of the served policy (MeanPolicy, client/runtime/policy.h).
class MeanPolicySource : public PolicySource {
 public:
  explicit MeanPolicySource(PolicySource* inner) : inner_(inner) {}
  Current GetPolicy() override {
    Current c = inner_->GetPolicy();
    if (c.policy != nullptr) c.policy = std::make_shared<MeanPolicy>(std::move(c.policy));
    c.exploratory = false;  // the mean is evaluated as it is, never with held draws
    return c;
  }
  absl::Time LastContact() override { return inner_->LastContact(); }

 private:
  PolicySource* const inner_;
};

std::string HoldCounts(const LoopStats& st) {
  std::string out;
  for (int r = 1; r < kNumHoldReasons; ++r) {
    if (st.holds[r] == 0) continue;
    if (!out.empty()) out += ", ";
    absl::StrAppend(&out, HoldReasonName(static_cast<HoldReason>(r)), " ", st.holds[r]);
  }
  return out.empty() ? "none" : out;
}

int Run() {
  absl::StatusOr<Settings> settings = SettingsFromFlags();
  if (!settings.ok()) return Fail(settings.status(), 2);
  Settings& s = *settings;

  struct sigaction sa;
  std::memset(&sa, 0, sizeof(sa));
  sa.sa_handler = OnSignal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);

  // The robot, the camera and the loop's clock.
  SimulatedRig rig;
  std::unique_ptr<RobotInterface> driver;
  std::unique_ptr<SimulatedRobot> sim_robot;  // --robot=sim with a real camera
  std::unique_ptr<OpenCvCamera> opencv_camera;
  Clock* clock = RealClock();
  RobotInterface* robot = nullptr;
  CameraSource* camera = nullptr;
  SimulatedCameraOptions cam_options;
  cam_options.fps = s.camera_fps;
  cam_options.seed = s.seed * 2 + 1;  // another stream than the policy's noise
  cam_options.render = s.loop.observation == ObservationKind::kVision || !s.show.empty();
  SimulatedRobotOptions sim_options;
  sim_options.disturbance_std = s.sim_disturbance_std;
  sim_options.disturbance_seed = s.seed * 2 + 2;  // a third stream
  if (s.robot == "sim" && s.camera == "sim") {
    absl::StatusOr<SimulatedRig> r = MakeSimulatedRig(sim_options, cam_options, s.lockstep);
    if (!r.ok()) return Fail(r.status(), 2);
    rig = *std::move(r);
    clock = rig.clock;
    robot = rig.robot.get();
    camera = rig.camera.get();
  } else {
    if (s.robot == "sim") {
      absl::StatusOr<std::unique_ptr<SimulatedRobot>> r =
          SimulatedRobot::Create(sim_options, clock);
      if (!r.ok()) return Fail(r.status(), 2);
      sim_robot = *std::move(r);
      robot = sim_robot.get();
    } else {
      absl::StatusOr<std::unique_ptr<RobotInterface>> r = CreateRobot(s.robot, s.robot_config);
      if (!r.ok()) {
        return Fail(absl::InvalidArgumentError(absl::StrCat(
                        "--robot=", s.robot, ": ", r.status().message(),
                        " (this binary registers no driver; valid: sim)")),
                    2);
      }
      driver = *std::move(r);
      robot = driver.get();
    }
    OpenCvCameraOptions co;
    co.source = s.camera;
    co.fps = s.camera_fps;
    absl::StatusOr<std::unique_ptr<OpenCvCamera>> c = OpenCvCamera::Open(co, clock);
    if (!c.ok()) {
      return Fail(absl::InvalidArgumentError(
                      absl::StrCat("--camera=", s.camera, ": ", c.status().message())),
                  2);
    }
    opencv_camera = *std::move(c);
    camera = opencv_camera.get();
  }
  FrameTap tap(camera);

  // Each experiment buffers in its own sub-directory, <buffer_dir>/<experiment>: a buffered
  // roll-out is sent only to the experiment it was recorded for (before, a bridge started with
  // another --experiment sent them there, or had them refused and deleted). --evaluate keeps its
  // roll-outs apart again (<buffer_dir>/<experiment>/evaluation, which the learning buffer does
  // not index) and deletes each one once it is scored: nothing of it reaches the learner.
  const bool evaluating = s.evaluate > 0;
  const std::string experiment_buffer = absl::StrCat(s.buffer_dir, "/", s.experiment);
  absl::StatusOr<std::unique_ptr<RolloutBuffer>> buffer =
      RolloutBuffer::Open(evaluating ? experiment_buffer + "/evaluation" : experiment_buffer);
  if (!buffer.ok()) {
    return Fail(absl::InvalidArgumentError(
                    absl::StrCat("--buffer_dir=", s.buffer_dir, ": ", buffer.status().message())),
                2);
  }
  const int64_t left_over = (*buffer)->size();
  // Roll-outs a bridge before 2026-12-25 left directly in --buffer_dir carry no experiment:
  // they are not sent, and the bridge says where they are (counted only: the directory is not
  // opened as a buffer, which would delete another bridge's temporaries there).
  if (const int64_t legacy = RolloutBuffer::CountFinished(s.buffer_dir); legacy > 0) {
    std::fprintf(stderr,
                 "reps-robot-bridge: note: %lld roll-out file(s) in %s were buffered by an older "
                 "bridge, which did not record their experiment; they are not sent. If they are "
                 "'%s''s, move them into %s/ while no bridge runs (renumber a file whose leading "
                 "number is already there)\n",
                 static_cast<long long>(legacy), s.buffer_dir.c_str(), s.experiment.c_str(),
                 experiment_buffer.c_str());
  }

  absl::StatusOr<std::unique_ptr<LearnerClient>> client = LearnerClient::Connect(s.client);
  if (!client.ok()) return Fail(client.status(), 2);
  const absl::Status experiment_ok = CheckExperiment(**client, s);
  if (!experiment_ok.ok() && experiment_ok.code() != absl::StatusCode::kUnavailable) {
    return Fail(experiment_ok, CheckExitCode(experiment_ok));
  }

  PolicyCacheOptions pco;
  pco.experiment = s.experiment;
  // An evaluation uploads nothing: it fetches without a worker id, so it is not listed as one.
  pco.worker_id = s.evaluate > 0 ? "" : s.loop.worker_id;
  pco.expected_state_dim = s.loop.observation_dim();
  pco.expected_action_dim = 1;
  PolicyCache cache(client->get(), pco);
  // In --lockstep the loop's clock runs ahead of real time; the learner's silence is measured
  // in real time.
  CachedPolicySource policy(&cache, clock, RealClock());
  MeanPolicySource mean_policy(&policy);

  RolloutUploaderOptions uo;
  uo.experiment = s.experiment;
  uo.max_batch_rollouts = 10;
  uo.keep_refusals = true;  // the pump sets refused roll-outs aside by id
  if (absl::Status v = uo.Validate(); !v.ok()) return Fail(v, 2);
  RolloutUploader uploader(client->get(), uo);
  ClientRolloutSender sender(&uploader, RealClock(), [&policy] { policy.NoteContact(); });
  UploadPumpOptions pump_options;
  pump_options.log = BridgeLog;
  absl::StatusOr<std::unique_ptr<UploadPump>> pump =
      UploadPump::Create(buffer->get(), &sender, RealClock(), pump_options);
  if (!pump.ok()) return Fail(pump.status(), 2);

  std::unique_ptr<LiveView> view;
  if (!s.show.empty()) {
    LiveViewOptions vo;
    vo.directory = s.show;
    vo.every = s.show_every;
    vo.preprocessor = s.loop.preprocessor;
    absl::StatusOr<std::unique_ptr<LiveView>> v = LiveView::Create(vo, &tap);
    if (!v.ok()) return Fail(v.status(), 2);
    view = *std::move(v);
  }

  // Per roll-out bookkeeping from the loop's steps (its length and reward come from the loop's
  // record of it, LoopStats::last_rollout_*, which drops an action whose next frame never came).
  int64_t rollout_version = 0;  // the policy version of the roll-out being recorded
  std::vector<double> rollout_theta;  // measured joint angle per step (--evaluate)
  int64_t evaluated = 0, upright = 0;
  std::string view_error;
  s.loop.on_step = [&](const StepRecord& rec) {
    if (rec.step == 0) {
      // The loop's own version: the cache may have a newer one by now, installed during the
      // reset to the start angle (before, the live view and trajectories.csv named that).
      rollout_version = rec.policy_version;
      rollout_theta.clear();
    }
    rollout_theta.push_back(rec.joint.position);
    if (view) {
      if (absl::Status e = view->OnStep(rec, rollout_version); !e.ok() && view_error.empty()) {
        view_error = std::string(e.message());
        std::fprintf(stderr, "reps-robot-bridge: --show: %s\n", view_error.c_str());
      }
    }
  };
  s.loop.log = BridgeLog;
  ControlLoop::Deps deps;
  deps.clock = clock;
  deps.camera = &tap;
  deps.robot = robot;
  deps.policy = evaluating && !s.eval_sample ? static_cast<PolicySource*>(&mean_policy) : &policy;
  deps.buffer = buffer->get();
  deps.pump = evaluating ? nullptr : pump->get();
  absl::StatusOr<std::unique_ptr<ControlLoop>> loop = ControlLoop::Create(s.loop, deps);
  if (!loop.ok()) return Fail(loop.status(), 2);

  StatusMonitor monitor(client->get(), s.experiment, &policy);
  if (!evaluating) (*pump)->Start();
  monitor.Start();
  if (evaluating) policy.FreezeOnceHeld();  // one version scored throughout
  // A learner that did not answer at start has not checked the experiment against the flags
  // yet: no policy is fetched (the loop holds) until it has (below), so no roll-out is recorded
  // under settings the experiment refuses (before: 40-step roll-outs stored into a 50-step
  // experiment, or a hold forever on a 601- vs 3-dim mismatch, and held exploration ignored).
  bool experiment_checked = experiment_ok.ok();
  if (!s.lockstep && experiment_checked) policy.Start(s.policy_poll, absl::Seconds(10));

  // The control period the camera's rate gives: Sec. 3.8's loop runs at about 10 Hz, and a
  // camera at another rate (a video file's own, a device's) makes another task of the same
  // experiment, so it is said (before, a 120 fps file ran the loop at 40 Hz without a word).
  const absl::Duration control_period = camera->frame_period() * s.loop.frames_per_step;
  if (control_period < absl::Milliseconds(80) || control_period > absl::Milliseconds(125)) {
    const double fps = 1.0 / absl::ToDoubleSeconds(camera->frame_period());
    std::fprintf(stderr,
                 "reps-robot-bridge: warning: a control step every %.1f ms (%.3g Hz), not the "
                 "paper's 100 ms: the camera gives %.4g fps and --frames_per_step=%d; "
                 "--frames_per_step=%d gives about 10 Hz\n",
                 absl::ToDoubleMilliseconds(control_period),
                 1.0 / absl::ToDoubleSeconds(control_period), fps, s.loop.frames_per_step,
                 std::max(1, static_cast<int>(std::lround(fps / 10.0))));
  }
  // What the simulated robot was built with (not the flag): the start line says what runs.
  const double sim_disturbance =
      rig.robot != nullptr ? rig.robot->options().disturbance_std
      : sim_robot != nullptr ? sim_robot->options().disturbance_std
                             : 0.0;
  std::printf("reps-robot-bridge: experiment '%s' at %s, robot %s%s, camera %s%s, %s, "
              "safety %s (%s), control every %d frames (%.1f ms), %d steps per roll-out%s, pace %s, "
              "seed %llu; "
              "roll-out ids %s-NNNNNN; buffer %s (%lld left from before)%s\n",
              s.experiment.c_str(), s.client.address.c_str(), s.robot.c_str(),
              sim_disturbance > 0
                  ? absl::StrFormat(" (disturbance sd %g N m)", sim_disturbance).c_str()
                  : "",
              s.camera.c_str(),
              s.lockstep ? " (lockstep)" : "",
              s.loop.observation == ObservationKind::kVision
                  ? absl::StrFormat("vision state (intensity scale %.6g per level)",
                                    s.loop.preprocessor.intensity_scale)
                        .c_str()
                  : "joints state",
              absl::GetFlag(FLAGS_safety).c_str(), DescribeFeedback(s.loop.feedback).c_str(),
              s.loop.frames_per_step, absl::ToDoubleMilliseconds(control_period),
              s.loop.steps_per_rollout,
              HeldDrawsText(s.loop.exploration_hold_steps).c_str(),
              s.pace_learner ? "learner" : "free",
              static_cast<unsigned long long>(s.seed), s.loop.rollout_id_prefix.c_str(),
              experiment_buffer.c_str(), static_cast<long long>(left_over),
              experiment_ok.ok() ? ""
                                 : absl::StrCat("; the learner does not answer yet (",
                                                experiment_ok.message(), ")")
                                       .c_str());
  std::fflush(stdout);

  using Steady = std::chrono::steady_clock;
  const Steady::time_point start = Steady::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Steady::now() - start).count(); };
  double next_hold_line = 0;
  double next_lockstep_refresh = 0;
  bool idle = true;  // between roll-outs
  bool reachable = true;  // as last reported
  int64_t ended_before = 0;
  int64_t buffered_before = 0;
  std::string stop_reason;
  absl::Status fatal;
  int fatal_code = 1;  // 2: the experiment does not fit the flags
  double next_experiment_check = 0;
  std::deque<double> recent_rewards;

  const auto refresh_between_rollouts = [&] {
    if (!experiment_checked) return;
    CallOptions once;
    once.max_attempts = 1;
    once.timeout = absl::Seconds(10);
    (void)policy.RefreshNow(once);
  };
  // --pace=learner: wait (the manual clock stands still) while the server has all the data it
  // wants for its next update and no newer policy is out.
  const auto pace_wait = [&] {
    for (;;) {
      if (g_signal.load() != 0) return;
      if (s.max_seconds > 0 && elapsed() >= s.max_seconds) return;
      const StatusMonitor::Snapshot st = monitor.Poll();
      if (!st.reachable) return;  // free-run; the loop's learner timeout decides
      if (s.until_iteration > 0 && st.iteration >= s.until_iteration) return;
      if (st.latest_version > policy.version()) {
        refresh_between_rollouts();
        return;
      }
      if (st.until_update - (*buffer)->size() > 0) return;
      absl::SleepFor(absl::Milliseconds(50));
    }
  };

  // One line per roll-out that ended since the last call; `how` says how it ended. With
  // --evaluate, `scored` says whether it counts: a completed roll-out, or one the joint's safe
  // range cut (the policy's failure); not one cut by the stop or by a hold that is not the
  // policy's doing (the learner, the camera, a deadline), which would score the set-up.
  const auto report_rollout = [&](const std::string& how, bool scored) {
    const LoopStats& st = (*loop)->stats();
    const int64_t ended = st.rollouts_completed + st.rollouts_cut;
    if (ended > ended_before) {
      ended_before = ended;
      const int64_t index = ended - 1;
      const bool recorded = st.rollouts_buffered > buffered_before;
      buffered_before = st.rollouts_buffered;
      if (!recorded) {
        std::printf("[%7.1fs] no roll-out recorded: #%lld ended (%s) before its first "
                    "transition\n",
                    elapsed(), static_cast<long long>(index), how.c_str());
        std::fflush(stdout);
        return;
      }
      const std::string id = absl::StrFormat("%s-%06d", s.loop.rollout_id_prefix, index);
      const int rollout_steps = st.last_rollout_transitions;
      const double mean = rollout_steps > 0 ? st.last_rollout_reward_sum / rollout_steps : 0.0;
      if (rollout_steps > 0) {
        recent_rewards.push_back(mean);
        if (recent_rewards.size() > 10) recent_rewards.pop_front();
      }
      double recent = 0;
      for (double v : recent_rewards) recent += v;
      if (!recent_rewards.empty()) recent /= recent_rewards.size();
      const UploadStats ps = (*pump)->stats();
      const StatusMonitor::Snapshot ms = monitor.last();
      std::printf(
          "[%7.1fs] roll-out %s: %d steps, %s, mean reward/step %.4g (last %zu: %.4g) | "
          "roll-outs %lld done, %lld sent, %lld buffered | policy v%lld%s | holds: %s | "
          "overruns %lld\n",
          elapsed(), id.c_str(), rollout_steps,
          how.c_str(),
          mean, recent_rewards.size(), recent, static_cast<long long>(st.rollouts_buffered),
          static_cast<long long>(ps.uploaded), static_cast<long long>((*buffer)->size()),
          static_cast<long long>(rollout_version),
          ms.iteration >= 0 ? absl::StrCat(" | iteration ", ms.iteration).c_str() : "",
          HoldCounts(st).c_str(), static_cast<long long>(st.overruns));
      std::fflush(stdout);
      if (evaluating && !scored) {
        std::printf("[%7.1fs] evaluation: roll-out %s not scored (%s)\n", elapsed(), id.c_str(),
                    how.c_str());
        std::fflush(stdout);
        (void)(*buffer)->Remove(id);
      } else if (evaluating) {
        double worst = 0;
        const int n = std::min(static_cast<int>(rollout_theta.size()), rollout_steps);
        const bool long_enough = n >= s.eval_last_steps;
        for (int i = std::max(0, n - s.eval_last_steps); i < n; ++i) {
          worst = std::max(worst, std::abs(rollout_theta[i]));
        }
        const bool ok = long_enough && worst <= s.eval_radius;
        ++evaluated;
        if (ok) ++upright;
        std::printf("[%7.1fs] evaluation %lld/%d: %s (max |theta| over the last %d steps %.3f "
                    "rad, final theta %.3f)\n",
                    elapsed(), static_cast<long long>(evaluated), s.evaluate,
                    ok ? "UPRIGHT" : "not upright", s.eval_last_steps, worst,
                    n > 0 ? rollout_theta[n - 1] : 0.0);
        std::fflush(stdout);
        (void)(*buffer)->Remove(id);
      }
      if (view) {
        if (absl::Status e = view->OnRolloutEnd(index); !e.ok() && view_error.empty()) {
          view_error = std::string(e.message());
          std::fprintf(stderr, "reps-robot-bridge: --show: %s\n", view_error.c_str());
        }
      }
    }
  };

  while (stop_reason.empty()) {
    if (const int sig = g_signal.load(); sig != 0) {
      stop_reason = sig == SIGINT ? "SIGINT" : "SIGTERM";
      break;
    }
    if (s.max_seconds > 0 && elapsed() >= s.max_seconds) {
      stop_reason = absl::StrCat("--max_seconds=", s.max_seconds, " reached");
      break;
    }
    if (s.until_iteration > 0 && monitor.last().iteration >= s.until_iteration) {
      stop_reason = absl::StrCat("--until_iteration=", s.until_iteration, " reached");
      break;
    }
    if (evaluating && evaluated >= s.evaluate) {
      stop_reason = absl::StrCat("--evaluate=", s.evaluate, " done");
      break;
    }
    if (!experiment_checked && elapsed() >= next_experiment_check) {
      next_experiment_check = elapsed() + 1.0;
      const absl::Status checked = CheckExperiment(**client, s, absl::Seconds(1));
      if (checked.ok()) {
        experiment_checked = true;
        (*loop)->SetExplorationHoldSteps(s.loop.exploration_hold_steps);
        std::printf("[%7.1fs] the learner answers: experiment '%s' fits the bridge%s\n", elapsed(),
                    s.experiment.c_str(), HeldDrawsText(s.loop.exploration_hold_steps).c_str());
        std::fflush(stdout);
        if (!s.lockstep) policy.Start(s.policy_poll, absl::Seconds(10));
      } else if (checked.code() != absl::StatusCode::kUnavailable) {
        fatal = checked;
        fatal_code = CheckExitCode(checked);
        stop_reason = "error";
        break;
      }
    }
    if (s.max_rollouts > 0 && (*loop)->stats().rollouts_buffered >= s.max_rollouts) {
      stop_reason = absl::StrCat("--max_rollouts=", s.max_rollouts, " reached");
      break;
    }
    if (const StatusMonitor::Snapshot ms = monitor.last(); ms.answered && ms.reachable != reachable) {
      reachable = ms.reachable;
      if (reachable) {
        std::printf("[%7.1fs] the learner answers again; buffered roll-outs are being sent\n",
                    elapsed());
      } else {
        std::printf("[%7.1fs] the learner is unreachable (%s); finished roll-outs stay in %s "
                    "until it is back, safe hold after %s without an answer\n",
                    elapsed(), ms.error.c_str(), experiment_buffer.c_str(),
                    absl::FormatDuration(s.loop.learner_timeout).c_str());
      }
      std::fflush(stdout);
    }
    if (idle && s.lockstep && elapsed() >= next_lockstep_refresh) {
      refresh_between_rollouts();
      next_lockstep_refresh = elapsed() + 0.2;
      if (s.pace_learner) pace_wait();
      continue;  // re-check the stop conditions
    }
    absl::StatusOr<ControlLoop::TickResult> r = (*loop)->Tick();
    if (!r.ok()) {
      fatal = r.status();
      stop_reason = "error";
      break;
    }
    if (r->event == ControlLoop::Event::kSourceEnded) {
      stop_reason = "the camera's video ended";
      break;
    }
    const LoopStats& st = (*loop)->stats();
    if (r->event == ControlLoop::Event::kRolloutStarted || r->event == ControlLoop::Event::kStep) {
      idle = false;
    } else {
      idle = true;
      next_lockstep_refresh = 0;
    }
    if (r->event == ControlLoop::Event::kRolloutCompleted) {
      report_rollout("completed", true);
    } else if (r->event == ControlLoop::Event::kHold) {
      report_rollout(absl::StrCat("cut by hold (", HoldReasonName(r->reason), ")"),
                     r->reason == HoldReason::kJointOutOfRange);
    }
    if (r->event == ControlLoop::Event::kHold) {
      // --lockstep: holds pass in real time, so the simulated clock does not race ahead of
      // the learner it is waiting for (the loop paces its own hold ticks on its clock).
      if (s.lockstep) absl::SleepFor(absl::Milliseconds(100));
      if (s.progress_seconds > 0 && elapsed() >= next_hold_line) {
        next_hold_line = elapsed() + s.progress_seconds;
        const StatusMonitor::Snapshot ms = monitor.last();
        const std::string why = policy.last_error().empty()
                                    ? (ms.reachable || ms.error.empty() ? "" : ms.error)
                                    : policy.last_error();
        std::printf("[%7.1fs] holding (%s): %s%s | roll-outs %lld done, %lld sent, %lld "
                    "buffered | policy v%lld\n",
                    elapsed(), HoldReasonName(st.holding), st.last_hold_detail.c_str(),
                    why.empty() ? "" : absl::StrCat(" | learner: ", why).c_str(),
                    static_cast<long long>(st.rollouts_buffered),
                    static_cast<long long>((*pump)->stats().uploaded),
                    static_cast<long long>((*buffer)->size()),
                    static_cast<long long>(policy.version()));
        std::fflush(stdout);
      }
    }
  }

  // Stop: hold and park the robot (keeping the partial roll-out), then upload what is buffered.
  if (fatal.ok()) {
    if (absl::Status e = (*loop)->Shutdown(); !e.ok()) fatal = e;
  }
  report_rollout("cut by the stop", false);
  policy.Stop();
  // --drain_timeout counts from the stop: the background upload in flight (which Stop() waits
  // for, interrupting it at the drain's end) and the drain below together.
  const Steady::time_point drain_end =
      Steady::now() + std::chrono::microseconds(absl::ToInt64Microseconds(s.drain_timeout));
  const auto drain_left = [&drain_end] {
    return absl::FromChrono(std::max(drain_end - Steady::now(), Steady::duration::zero()));
  };
  monitor.Stop();
  (*pump)->Stop(drain_left());
  if (evaluating) {
    // A roll-out cut by the stop is not part of the evaluation.
    for (const std::string& id : (*buffer)->Ids()) (void)(*buffer)->Remove(id);
    if (evaluated < s.evaluate) {
      // No verdict from part of an evaluation (before: "0 of 0 ... -> swing-up NO", or a YES
      // from the few roll-outs run before a stop).
      std::printf("reps-robot-bridge: evaluation of '%s' policy v%lld incomplete: %lld of %d "
                  "roll-outs scored, %lld of them upright (stopped: %s) -> no verdict\n",
                  s.experiment.c_str(), static_cast<long long>(policy.version()),
                  static_cast<long long>(evaluated), s.evaluate, static_cast<long long>(upright),
                  stop_reason.c_str());
      std::fflush(stdout);
      (*client)->Shutdown();
      if (!fatal.ok()) return Fail(fatal, fatal_code);
      return Fail(absl::UnavailableError(
          absl::StrCat("--evaluate=", s.evaluate, " stopped after ", evaluated,
                       " scored roll-outs (", stop_reason, "); no verdict")));
    }
    std::printf("reps-robot-bridge: evaluation of '%s' policy v%lld (%s, seed %llu): "
                "%lld of %lld roll-outs end within %.2f rad of upright for the last %d steps -> "
                "swing-up %s (criterion: at least half)\n",
                s.experiment.c_str(), static_cast<long long>(policy.version()),
                s.eval_sample ? "sampled actions" : "mean action",
                static_cast<unsigned long long>(s.seed), static_cast<long long>(upright),
                static_cast<long long>(evaluated), s.eval_radius, s.eval_last_steps,
                2 * upright >= evaluated ? "YES" : "NO");
    std::fflush(stdout);
    (*client)->Shutdown();
    if (!fatal.ok()) return Fail(fatal, fatal_code);
    return 0;
  }
  while ((*buffer)->size() > 0 && Steady::now() < drain_end) {
    absl::StatusOr<int> n = (*pump)->PumpOnce(RealClock()->Now() + drain_left());
    if (!n.ok()) absl::SleepFor(std::min(absl::Milliseconds(200), drain_left()));
  }
  // What is left of the drain (what Close() gives up on is still on disk in the buffer).
  const int64_t unsent = uploader.Close(drain_left());
  (void)unsent;
  const LoopStats& st = (*loop)->stats();
  const UploadStats ps = (*pump)->stats();
  const RolloutUploaderStats us = uploader.stats();
  const int64_t left = (*buffer)->size();
  const std::string refused_dir = absl::StrCat(experiment_buffer, "/refused");
  const std::string corrupt_dir = absl::StrCat(experiment_buffer, "/corrupt");
  const int64_t unreadable = (*buffer)->quarantined();
  // Roll-outs started = completed + cut; a cut one is recorded only if it had a transition
  // (before, "65 recorded (65 completed, 1 cut)" counted the cut one as if recorded).
  const int64_t cut_recorded = st.rollouts_buffered - st.rollouts_completed;
  const int64_t cut_empty = st.rollouts_cut - cut_recorded;
  std::printf("reps-robot-bridge: stopped (%s) after %.1f s: %lld roll-outs recorded (%lld "
              "completed, %lld cut%s), %lld acknowledged by the learner (%lld were resubmits it "
              "already had), %lld refused%s, %lld unreadable%s, %lld left in %s | holds: %s | "
              "overruns %lld | last policy v%lld\n",
              stop_reason.c_str(), elapsed(), static_cast<long long>(st.rollouts_buffered),
              static_cast<long long>(st.rollouts_completed), static_cast<long long>(cut_recorded),
              cut_empty > 0
                  ? absl::StrCat("; ", cut_empty,
                                 " more cut and not recorded: no transition, or taken at the "
                                 "camera's wrong rate")
                        .c_str()
                  : "",
              static_cast<long long>(ps.uploaded),
              static_cast<long long>(us.duplicates), static_cast<long long>(ps.refused),
              ps.refused > 0 ? absl::StrCat(" (kept in ", refused_dir, ")").c_str() : "",
              static_cast<long long>(unreadable),
              unreadable > 0 ? absl::StrCat(" (moved to ", corrupt_dir, ")").c_str() : "",
              static_cast<long long>(left), experiment_buffer.c_str(), HoldCounts(st).c_str(),
              static_cast<long long>(st.overruns), static_cast<long long>(policy.version()));
  std::fflush(stdout);
  (*client)->Shutdown();
  if (!fatal.ok()) return Fail(fatal, fatal_code);
  if (ps.refused > 0) {
    return Fail(absl::InternalError(absl::StrCat(
        ps.refused, " roll-outs were refused by the server and kept in ", refused_dir,
        " with the reason beside each; last: ", ps.last_refusal)));
  }
  if (unreadable > 0) {
    return Fail(absl::DataLossError(absl::StrCat(
        unreadable, " buffered roll-outs were unreadable and were moved to ", corrupt_dir,
        "; last: ", ps.last_quarantine)));
  }
  if (left > 0) {
    return Fail(absl::UnavailableError(absl::StrCat(
                    left, " roll-outs could not be uploaded within --drain_timeout; they stay in ",
                    experiment_buffer, " and a bridge started with the same --buffer_dir and "
                    "--experiment sends them")),
                3);
  }
  return g_signal.load() == SIGINT ? 130 : 0;
}

}  // namespace
}  // namespace reps

int main(int argc, char** argv) {
  reps::LimitHelpToConnectionFlagsAnd("reps_robot_bridge_main.cc", "reps-robot-bridge");
  absl::SetProgramUsageMessage(
      "the robot pendulum of Sec. 3.8 / App. C as a worker of an NP-REPS "
      "learner (reps-server).\n"
      "  reps-robot-bridge --server=127.0.0.1:50051 --experiment=robot-vision --robot=sim "
      "--camera=sim --lockstep --safety=servo --until_iteration=15\n"
      "Only --robot=sim is built in; a real robot plugs in through reps::RobotInterface (see "
      "--robot). The bridge holds (zero torque increment, App. C still applied) and says why "
      "when there is no policy, the learner is unreachable for --hold_after_unreachable, a "
      "frame is stale or unusable, a deadline is missed, or the joint leaves its safe range.\n"
      "Exit status: 0 stopped with every roll-out acknowledged (also after SIGTERM; --evaluate: "
      "all N roll-outs scored); 130 the same after SIGINT; 1 error (emergency stop, refused "
      "roll-outs, unreadable buffered roll-outs set aside in corrupt/, a server that refuses "
      "the caller, an --evaluate stopped before N); 2 a bad flag value, an experiment the server "
      "does not know or one that does not fit the bridge; 3 roll-outs left in --buffer_dir (a "
      "second signal exits at once with 130, leaving what is unsent there). "
      "The flag parser itself exits 1 on an unknown or malformed flag and after --help.");
  reps::ParseFlagsOnly(argc, argv, "reps-robot-bridge", 2);
  return reps::Run();
}
