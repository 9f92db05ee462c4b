#include "robot_bridge/control_loop.h"

#include <cmath>
#include <cstdio>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "client/runtime/held_draw_policy.h"

namespace reps {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool ValidIdChars(const std::string& s) {
  for (char c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string Ms(absl::Duration d) { return absl::StrFormat("%.1f ms", absl::ToDoubleMilliseconds(d)); }

}  // namespace

const char* HoldReasonName(HoldReason r) {
  switch (r) {
    case HoldReason::kNone: return "none";
    case HoldReason::kNoPolicy: return "no policy";
    case HoldReason::kPolicyMismatch: return "policy layout mismatch";
    case HoldReason::kLearnerUnreachable: return "learner unreachable";
    case HoldReason::kStaleFrame: return "stale frame";
    case HoldReason::kMissedDeadline: return "missed deadline";
    case HoldReason::kBadFrame: return "unusable frame";
    case HoldReason::kJointOutOfRange: return "joint outside safe range";
    case HoldReason::kCameraRate: return "camera rate";
    case HoldReason::kShutdown: return "shutdown";
  }
  return "?";
}

absl::Status BuildObservation(ObservationKind kind, const cv::Mat& frame, const JointState& joint,
                              double tau_prev, Preprocessor* preprocessor, Eigen::VectorXd* out) {
  if (kind == ObservationKind::kVision) return preprocessor->Process(frame, tau_prev, out);
  // Element-wise: assigning a fixed Vector3d trips a GCC 12 -Warray-bounds false positive.
  out->resize(3);
  (*out)(0) = joint.position;
  (*out)(1) = joint.velocity;
  (*out)(2) = tau_prev;
  return absl::OkStatus();
}

std::vector<double> DefaultStartAngles() {
  std::vector<double> angles;
  for (int i = 0; i < 10; ++i) angles.push_back(-kPi - 0.45 + 0.1 * i);
  return angles;
}

std::vector<double> SpreadStartAngles() {
  std::vector<double> angles;
  for (int i = 0; i < 10; ++i) angles.push_back(-3.7 + (0.5 - -3.7) * i / 9.0);
  return angles;
}

absl::StatusOr<std::vector<double>> ParseStartAngles(absl::string_view text, char separator) {
  std::vector<double> angles;
  for (absl::string_view a : absl::StrSplit(text, separator)) {
    double x = 0.0;
    if (!absl::SimpleAtod(a, &x) || !std::isfinite(x)) {
      return absl::InvalidArgumentError(
          absl::StrCat("start angle '", a, "' (in '", text, "') is not a number"));
    }
    angles.push_back(x);
  }
  return angles;
}

void IntervalStats::Add(absl::Duration d) {
  ++count;
  last = d;
  min = std::min(min, d);
  max = std::max(max, d);
  sum += d;
}

absl::Status ControlLoopOptions::Validate() const {
  if (frames_per_step < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("ControlLoopOptions.frames_per_step is ", frames_per_step, "; need >= 1"));
  }
  if (exploration_hold_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "ControlLoopOptions.exploration_hold_steps is ", exploration_hold_steps, "; need >= 1"));
  }
  if (steps_per_rollout < 1) {
    return absl::InvalidArgumentError(absl::StrCat("ControlLoopOptions.steps_per_rollout is ",
                                                   steps_per_rollout, "; need >= 1"));
  }
  if (rate_window_steps < 1 || rate_window_steps > 1000) {
    return absl::InvalidArgumentError(absl::StrCat("ControlLoopOptions.rate_window_steps is ",
                                                   rate_window_steps, "; need 1..1000"));
  }
  if (!(rate_tolerance > 0.0 && rate_tolerance < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("ControlLoopOptions.rate_tolerance is ",
                                                   rate_tolerance, "; need (0, 1)"));
  }
  for (auto [name, v] :
       {std::pair<const char*, double>{"stale_frame_periods", stale_frame_periods},
        {"step_budget_frame_periods", step_budget_frame_periods},
        {"safe_max_speed", safe_max_speed}}) {
    if (!std::isfinite(v) || !(v > 0.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("ControlLoopOptions.", name, " is ", v, "; it must be finite and > 0"));
    }
  }
  for (auto [name, d] :
       {std::pair<const char*, absl::Duration>{"learner_timeout", learner_timeout},
        {"reset_timeout", reset_timeout}}) {
    if (!(d > absl::ZeroDuration()) || d == absl::InfiniteDuration()) {
      return absl::InvalidArgumentError(absl::StrCat("ControlLoopOptions.", name, " is ",
                                                     absl::FormatDuration(d),
                                                     "; it must be finite and > 0"));
    }
  }
  if (!(std::isfinite(hard_min_angle) && std::isfinite(hard_max_angle) &&
        hard_min_angle <= safe_min_angle && safe_min_angle < safe_max_angle &&
        safe_max_angle <= hard_max_angle)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "ControlLoopOptions: need hard_min_angle <= safe_min_angle < safe_max_angle <= "
        "hard_max_angle, all finite; got ",
        hard_min_angle, " <= ", safe_min_angle, " < ", safe_max_angle, " <= ", hard_max_angle));
  }
  if (start_angles.empty()) {
    return absl::InvalidArgumentError("ControlLoopOptions.start_angles is empty");
  }
  for (size_t i = 0; i < start_angles.size(); ++i) {
    const double a = start_angles[i];
    if (!std::isfinite(a) || a < safe_min_angle || a > safe_max_angle) {
      return absl::InvalidArgumentError(absl::StrCat("ControlLoopOptions.start_angles[", i,
                                                     "] is ", a, "; it must lie in the safe range [",
                                                     safe_min_angle, ", ", safe_max_angle, "]"));
    }
  }
  if (rollout_id_prefix.empty() || rollout_id_prefix.size() > 150 ||
      rollout_id_prefix[0] == '.' || !ValidIdChars(rollout_id_prefix)) {
    return absl::InvalidArgumentError(
        absl::StrCat("ControlLoopOptions.rollout_id_prefix is '", rollout_id_prefix,
                     "'; it must be 1-150 characters of [A-Za-z0-9._-], not starting with '.'"));
  }
  if (!reward) return absl::InvalidArgumentError("ControlLoopOptions.reward is not set");
  if (observation == ObservationKind::kVision) {
    if (absl::Status s = preprocessor.Validate(); !s.ok()) return s;
  }
  return feedback.Validate();
}

int ControlLoopOptions::observation_dim() const {
  return observation == ObservationKind::kVision ? preprocessor.feature_dim() : 3;
}

absl::StatusOr<std::unique_ptr<ControlLoop>> ControlLoop::Create(const ControlLoopOptions& options,
                                                                 const Deps& deps) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (deps.clock == nullptr || deps.camera == nullptr || deps.robot == nullptr ||
      deps.policy == nullptr || deps.buffer == nullptr) {
    return absl::InvalidArgumentError(
        "ControlLoop::Create: clock, camera, robot, policy and buffer are all needed");
  }
  if (!(deps.camera->frame_period() > absl::ZeroDuration())) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera frame_period is ", absl::FormatDuration(deps.camera->frame_period())));
  }
  absl::StatusOr<Preprocessor> pre = Preprocessor::Create(options.preprocessor);
  if (!pre.ok()) return pre.status();
  absl::StatusOr<SafetyFeedback> fb = SafetyFeedback::Create(options.feedback);
  if (!fb.ok()) return fb.status();
  if (absl::Status s = HandFeedbackToDriver(*deps.robot, options.feedback); !s.ok()) return s;
  return std::unique_ptr<ControlLoop>(
      new ControlLoop(options, deps, *std::move(pre), *std::move(fb)));
}

ControlLoop::ControlLoop(const ControlLoopOptions& options, const Deps& deps,
                         Preprocessor preprocessor, SafetyFeedback feedback)
    : options_(options),
      hold_steps_(options.exploration_hold_steps),
      deps_(deps),
      preprocessor_(std::move(preprocessor)),
      feedback_(std::move(feedback)),
      rng_(options.seed) {}

absl::Duration ControlLoop::frame_period() const { return deps_.camera->frame_period(); }

void ControlLoop::Log(const std::string& line) const {
  if (options_.log) {
    options_.log(line);
  } else {
    std::fprintf(stderr, "[robot-bridge] %s\n", line.c_str());
  }
}

std::optional<std::string> ControlLoop::LearnerProblem() const {
  const absl::Time last = deps_.policy->LastContact();
  const absl::Duration since = deps_.clock->Now() - last;
  if (last == absl::InfinitePast() || since > options_.learner_timeout) {
    return absl::StrCat("no answer from the learner for ",
                        last == absl::InfinitePast()
                            ? "ever"
                            : absl::FormatDuration(absl::Trunc(since, absl::Milliseconds(1))),
                        " (learner_timeout ", absl::FormatDuration(options_.learner_timeout),
                        ")");
  }
  return std::nullopt;
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::Tick() {
  switch (state_) {
    case State::kStopped:
      return absl::FailedPreconditionError(
          absl::StrCat("the control loop is stopped: ", stop_reason_));
    case State::kIdle:
      return StartRollout();
    case State::kRunning:
      return ContinueRollout();
  }
  return absl::InternalError("unknown control loop state");
}

absl::Status ControlLoop::Run(const std::atomic<bool>* stop) {
  while (!stop->load()) {
    absl::StatusOr<TickResult> r = Tick();
    if (!r.ok()) return r.status();
    if (r->event == Event::kSourceEnded) break;
  }
  return Shutdown();
}

absl::Status ControlLoop::Shutdown() {
  if (state_ == State::kStopped) return absl::OkStatus();
  absl::StatusOr<TickResult> held = Hold(HoldReason::kShutdown, "shutting down");
  if (!held.ok()) return held.status();
  // Leave the robot at rest under its own position controller: nothing runs the feedback now.
  absl::StatusOr<double> parked = deps_.robot->MoveToStart(
      options_.start_angles[0], deps_.clock->Now() + options_.reset_timeout);
  if (!parked.ok()) {
    return EmergencyStop(absl::StrCat("parking at shutdown failed: ", parked.status().message()));
  }
  state_ = State::kStopped;
  stop_reason_ = "shut down";
  return absl::OkStatus();
}

int ControlLoop::RateWindow() const {
  return std::max(1, std::min(options_.rate_window_steps, options_.steps_per_rollout));
}

std::optional<std::string> ControlLoop::RateProblem(absl::Duration frame_interval,
                                                    const std::string& how) const {
  const absl::Duration nominal = frame_period();
  if (frame_interval >= nominal * (1.0 - options_.rate_tolerance) &&
      frame_interval <= nominal * (1.0 + options_.rate_tolerance)) {
    return std::nullopt;
  }
  const double fps = 1.0 / absl::ToDoubleSeconds(std::max(frame_interval, absl::Microseconds(1)));
  return absl::StrFormat(
      "the camera delivers a frame every %s (about %.3g fps, %s), not every %s (its nominal "
      "%.4g fps): the control steps would come every %s, not %s; give the camera's real rate "
      "(the bridge's --camera_fps)",
      Ms(frame_interval), fps, how, Ms(nominal), 1.0 / absl::ToDoubleSeconds(nominal),
      Ms(frame_interval * options_.frames_per_step), Ms(control_period()));
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::CameraProblem(
    const absl::Status& s, const std::string& stale_detail) {
  if (absl::IsDeadlineExceeded(s)) return Hold(HoldReason::kStaleFrame, stale_detail);
  if (absl::IsOutOfRange(s)) return SourceEnded(s);
  return EmergencyStop(absl::StrCat("camera lost: ", s.message()));
}

absl::StatusOr<absl::Duration> ControlLoop::MeasureFrameInterval(int frames) {
  const absl::Duration wait = frame_period() * (4.0 + options_.stale_frame_periods);
  absl::StatusOr<Frame> first =
      deps_.camera->WaitForFrame(last_sequence_, deps_.clock->Now() + wait);
  if (!first.ok()) return first.status();
  Frame last = *first;
  while (last.sequence - first->sequence < frames) {
    absl::StatusOr<Frame> f = deps_.camera->WaitForFrame(last.sequence, deps_.clock->Now() + wait);
    if (!f.ok()) return f.status();
    last = *std::move(f);
  }
  last_sequence_ = std::max(last_sequence_, last.sequence);
  return (last.timestamp - first->timestamp) / (last.sequence - first->sequence);
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::SourceEnded(const absl::Status& why) {
  // A recorded video's end (OutOfRange) is a replay's normal end (before, an emergency stop and
  // exit 1): hold, keep the partial roll-out, and let the caller stop.
  if (absl::Status s = CommandHold(); !s.ok()) return EmergencyStop(std::string(s.message()));
  if (state_ == State::kRunning) EndRollout(/*completed=*/false);
  Log(absl::StrCat("the camera's input ended (", why.message(), "): holding; the loop stops"));
  return TickResult{Event::kSourceEnded};
}

absl::Status ControlLoop::EmergencyStop(const std::string& why) {
  deps_.robot->EmergencyStop(why);
  if (state_ == State::kRunning) EndRollout(/*completed=*/false);
  state_ = State::kStopped;
  stop_reason_ = why;
  stats_.emergency_stopped = true;
  Log(absl::StrCat("EMERGENCY STOP: ", why));
  return absl::AbortedError(absl::StrCat("emergency stop: ", why));
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::StartRollout() {
  PolicySource::Current cur = deps_.policy->GetPolicy();
  if (cur.policy == nullptr) return Hold(HoldReason::kNoPolicy, "no policy from the learner yet");
  const int dim = options_.observation_dim();
  if (cur.policy->state_dim() != dim || cur.policy->action_dim() != 1) {
    return Hold(HoldReason::kPolicyMismatch,
                absl::StrCat("policy version ", cur.version, " takes a ", cur.policy->state_dim(),
                             "-dim state and gives a ", cur.policy->action_dim(),
                             "-dim action; this bridge produces ", dim,
                             "-dim observations and applies a 1-dim torque increment"));
  }
  if (std::optional<std::string> p = LearnerProblem()) {
    return Hold(HoldReason::kLearnerUnreachable, *p);
  }
  if (rate_suspect_) {
    // After a camera-rate hold: the frame interval over as many frames as the check's window
    // has control steps, before the robot is moved.
    const int frames = RateWindow() * options_.frames_per_step;
    absl::StatusOr<absl::Duration> interval = MeasureFrameInterval(frames);
    if (!interval.ok()) {
      return CameraProblem(interval.status(), absl::StrCat("measuring the camera's rate: ",
                                                           interval.status().message()));
    }
    if (std::optional<std::string> p =
            RateProblem(*interval, absl::StrCat("measured over ", frames, " frames"))) {
      return Hold(HoldReason::kCameraRate, *p);
    }
    Log(absl::StrCat("the camera delivers a frame every ", Ms(*interval),
                     " again, as its nominal rate says"));
    rate_suspect_ = false;
    recent_intervals_.clear();
  }
  const double angle = options_.start_angles[rollout_index_ % options_.start_angles.size()];
  absl::StatusOr<double> holding =
      deps_.robot->MoveToStart(angle, deps_.clock->Now() + options_.reset_timeout);
  if (!holding.ok()) {
    return EmergencyStop(
        absl::StrCat("reset to theta = ", angle, " failed: ", holding.status().message()));
  }
  // From here the robot rests at the start angle: holds start from its holding torque.
  tau_prev_ = *holding;
  feedback_.Reset();
  // The first control frame is the first one captured after the reset finished.
  const absl::Time reset_done = deps_.clock->Now();
  const absl::Time deadline = reset_done + frame_period() * (1.0 + options_.stale_frame_periods);
  Frame frame;
  for (;;) {
    absl::StatusOr<Frame> f = deps_.camera->WaitForFrame(last_sequence_, deadline);
    if (!f.ok()) {
      return CameraProblem(f.status(),
                           absl::StrCat("no camera frame after the reset: ", f.status().message()));
    }
    last_sequence_ = f->sequence;
    if (f->timestamp >= reset_done) {
      frame = *std::move(f);
      break;
    }
  }
  policy_ = std::move(cur.policy);
  if (cur.exploratory && hold_steps_ > 1) {
    // Held exploration: one HeldDrawPolicy per roll-out, seeded from the loop's stream.
    absl::StatusOr<std::unique_ptr<HeldDrawPolicy>> held =
        HeldDrawPolicy::Create(policy_, hold_steps_, rng_.NextU64());
    if (!held.ok()) {
      return EmergencyStop(absl::StrCat("held exploration: ", held.status().message()));
    }
    policy_ = std::shared_ptr<const Policy>(*std::move(held));
    if (!logged_held_exploration_) {
      Log(absl::StrCat("exploratory policy v", cur.version, ": each draw held ",
                       hold_steps_, " control steps"));
      logged_held_exploration_ = true;
    }
  }
  policy_version_ = cur.version;
  policy_fingerprint_ = cur.fingerprint;
  preprocessor_.Reset();
  step_ = 0;
  observations_.clear();
  actions_.clear();
  raw_actions_.clear();
  rewards_.clear();
  clipped_.clear();
  measured_.clear();
  state_ = State::kRunning;
  next_hold_tick_.reset();
  if (stats_.holding != HoldReason::kNone) {
    Log(absl::StrCat("hold over (", HoldReasonName(stats_.holding), "); starting roll-out ",
                     rollout_index_, " at theta = ", angle, " with policy version ",
                     policy_version_));
  }
  stats_.holding = HoldReason::kNone;
  ++stats_.rollouts_started;
  absl::StatusOr<TickResult> r = ControlStep(frame);
  if (r.ok() && r->event == Event::kStep) return TickResult{Event::kRolloutStarted};
  return r;
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::ContinueRollout() {
  const absl::Duration stale = frame_period() * options_.stale_frame_periods;
  const absl::Time expected = last_control_time_ + control_period();
  absl::StatusOr<Frame> f = deps_.camera->WaitForFrame(next_control_seq_ - 1, expected + stale);
  if (!f.ok()) {
    return CameraProblem(
        f.status(),
        absl::StrCat("control frame #", next_control_seq_, " did not arrive (expected ",
                     Ms(control_period()), " after the previous one, waited ",
                     Ms(control_period() + stale), "): ", f.status().message(),
                     "; if this repeats, the camera delivers fewer frames than its nominal ",
                     absl::StrFormat("%.4g", 1.0 / absl::ToDoubleSeconds(frame_period())),
                     " fps (the bridge's --camera_fps)"));
  }
  last_sequence_ = std::max(last_sequence_, f->sequence);
  if (f->sequence > next_control_seq_) {
    ++stats_.overruns;
    return Hold(HoldReason::kMissedDeadline,
                absl::StrCat("control frame #", next_control_seq_,
                             " was missed (the newest frame is #", f->sequence,
                             "): the loop fell behind, the cycle is skipped"));
  }
  const absl::Duration age = deps_.clock->Now() - f->timestamp;
  if (age > stale) {
    return Hold(HoldReason::kStaleFrame, absl::StrCat("control frame #", f->sequence, " is ",
                                                      Ms(age), " old (limit ", Ms(stale), ")"));
  }
  const absl::Duration interval = f->timestamp - last_control_time_;
  stats_.period.Add(interval);
  recent_intervals_.push_back(interval);
  const int window = RateWindow();
  while (static_cast<int>(recent_intervals_.size()) > window) recent_intervals_.pop_front();
  if (static_cast<int>(recent_intervals_.size()) == window) {
    absl::Duration sum;
    for (absl::Duration d : recent_intervals_) sum += d;
    if (std::optional<std::string> p = RateProblem(
            sum / (window * options_.frames_per_step),
            absl::StrCat("over the last ", window, " control steps"))) {
      rate_suspect_ = true;
      discard_rollout_ = true;
      return Hold(HoldReason::kCameraRate, *p);
    }
  }
  return ControlStep(*f);
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::ControlStep(const Frame& frame) {
  absl::StatusOr<JointState> js = deps_.robot->ReadJointState();
  if (!js.ok()) return EmergencyStop(absl::StrCat("reading the joint failed: ", js.status().message()));
  const double theta = js->position, theta_dot = js->velocity;
  if (!std::isfinite(theta) || !std::isfinite(theta_dot)) {
    return EmergencyStop(absl::StrCat("non-finite joint reading theta = ", theta,
                                      ", theta_dot = ", theta_dot));
  }
  if (theta < options_.hard_min_angle || theta > options_.hard_max_angle) {
    return EmergencyStop(absl::StrCat("joint at theta = ", theta, " is past its hard limits [",
                                      options_.hard_min_angle, ", ", options_.hard_max_angle,
                                      "]"));
  }
  Eigen::VectorXd obs;
  if (absl::Status s =
          BuildObservation(options_.observation, frame.image, *js, tau_prev_, &preprocessor_, &obs);
      !s.ok()) {
    return Hold(HoldReason::kBadFrame,
                absl::StrCat("frame #", frame.sequence, " is unusable: ", s.message()));
  }
  // A non-finite number would reach the policy and the torque (the preprocessor's float images
  // overflow near 1e38, e.g. with a huge intensity scale; before, the roll-out ran and the
  // learner refused it afterwards).
  for (Eigen::Index i = 0; i < obs.size(); ++i) {
    if (!std::isfinite(obs(i))) {
      return Hold(HoldReason::kBadFrame,
                  absl::StrCat("frame #", frame.sequence, " is unusable: observation[", i,
                               "] is ", obs(i), "; every value must be finite"));
    }
  }
  observations_.push_back(std::move(obs));
  if (step_ == options_.steps_per_rollout) {
    if (absl::Status s = CommandHold(); !s.ok()) return EmergencyStop(std::string(s.message()));
    EndRollout(/*completed=*/true);
    return TickResult{Event::kRolloutCompleted};
  }
  if (theta < options_.safe_min_angle || theta > options_.safe_max_angle ||
      std::abs(theta_dot) > options_.safe_max_speed) {
    return Hold(HoldReason::kJointOutOfRange,
                absl::StrCat("joint at theta = ", theta, ", theta_dot = ", theta_dot,
                             " is outside the safe range [", options_.safe_min_angle, ", ",
                             options_.safe_max_angle, "], |theta_dot| <= ",
                             options_.safe_max_speed));
  }
  if (std::optional<std::string> p = LearnerProblem()) {
    return Hold(HoldReason::kLearnerUnreachable, *p);
  }
  const ActionSample a = policy_->Sample(observations_.back(), rng_);
  const double u = a.action(0);
  const absl::Duration budget = frame_period() * options_.step_budget_frame_periods;
  const absl::Duration taken = deps_.clock->Now() - frame.timestamp;
  if (taken > budget) {
    ++stats_.overruns;
    return Hold(HoldReason::kMissedDeadline,
                absl::StrCat("step ", step_, " was ready ", Ms(taken),
                             " after its frame arrived (budget ", Ms(budget),
                             "): its action is not applied"));
  }
  const FeedbackTerms fb = feedback_.Apply(tau_prev_, u, theta, theta_dot);
  if (absl::Status s = deps_.robot->CommandTorque(fb.applied, control_period()); !s.ok()) {
    return EmergencyStop(absl::StrCat("commanding ", fb.applied, " N m failed: ", s.message()));
  }
  const absl::Time commanded = deps_.clock->Now();
  stats_.latency.Add(commanded - frame.timestamp);
  const double reward = options_.reward(theta, u);
  actions_.push_back(u);
  raw_actions_.push_back(a.raw(0));
  rewards_.push_back(reward);
  clipped_.push_back(a.clipped ? 1 : 0);
  measured_.push_back({theta, theta_dot, fb.applied});
  if (options_.on_step) {
    StepRecord rec;
    rec.rollout_index = rollout_index_;
    rec.policy_version = policy_version_;
    rec.step = step_;
    rec.frame_sequence = frame.sequence;
    rec.frame_time = frame.timestamp;
    rec.command_time = commanded;
    rec.joint = *js;
    rec.u = u;
    rec.clipped = a.clipped;
    rec.feedback = fb;
    rec.reward = reward;
    options_.on_step(rec);
  }
  tau_prev_ = fb.applied;
  last_control_time_ = frame.timestamp;
  next_control_seq_ = frame.sequence + options_.frames_per_step;
  ++step_;
  ++stats_.control_steps;
  return TickResult{Event::kStep};
}

absl::Status ControlLoop::CommandHold() {
  absl::StatusOr<JointState> js = deps_.robot->ReadJointState();
  if (!js.ok()) return absl::AbortedError(absl::StrCat("reading the joint failed: ", js.status().message()));
  if (!std::isfinite(js->position) || !std::isfinite(js->velocity)) {
    return absl::AbortedError(absl::StrCat("non-finite joint reading theta = ", js->position,
                                           ", theta_dot = ", js->velocity));
  }
  if (js->position < options_.hard_min_angle || js->position > options_.hard_max_angle) {
    return absl::AbortedError(absl::StrCat("joint at theta = ", js->position,
                                           " is past its hard limits"));
  }
  const FeedbackTerms fb = feedback_.Apply(tau_prev_, 0.0, js->position, js->velocity);
  if (absl::Status s = deps_.robot->CommandTorque(fb.applied, control_period()); !s.ok()) {
    return absl::AbortedError(
        absl::StrCat("commanding the hold torque ", fb.applied, " N m failed: ", s.message()));
  }
  tau_prev_ = fb.applied;
  return absl::OkStatus();
}

absl::StatusOr<ControlLoop::TickResult> ControlLoop::Hold(HoldReason reason,
                                                          const std::string& detail) {
  const bool was_running = state_ == State::kRunning;
  // Outside a roll-out, hold ticks run on the steady clock at the control period.
  if (!was_running && next_hold_tick_) deps_.clock->SleepUntil(*next_hold_tick_);
  if (absl::Status s = CommandHold(); !s.ok()) return EmergencyStop(std::string(s.message()));
  if (was_running) EndRollout(/*completed=*/false);
  if (stats_.holding != reason) {
    ++stats_.holds[static_cast<int>(reason)];
    Log(absl::StrCat("safe hold (", HoldReasonName(reason), "): ", detail));
  }
  stats_.holding = reason;
  stats_.last_hold_detail = detail;
  ++stats_.hold_ticks;
  if (!was_running) {
    const absl::Duration period = control_period();
    const absl::Time now = deps_.clock->Now();
    absl::Time next = next_hold_tick_ ? *next_hold_tick_ + period : now + period;
    if (next <= now) {  // this tick overran whole periods: skip them, do not burst
      const int64_t skipped = (now - next) / period + 1;
      next += skipped * period;
      stats_.hold_ticks_skipped += skipped;
    }
    next_hold_tick_ = next;
  }
  return TickResult{Event::kHold, reason};
}

void ControlLoop::EndRollout(bool completed) {
  state_ = State::kIdle;
  const int64_t index = rollout_index_++;
  if (completed) {
    ++stats_.rollouts_completed;
  } else {
    ++stats_.rollouts_cut;
  }
  // An action whose next observation never arrived (in time) is not a transition.
  if (!actions_.empty() && actions_.size() == observations_.size()) {
    actions_.pop_back();
    raw_actions_.pop_back();
    rewards_.pop_back();
    clipped_.pop_back();
    measured_.pop_back();
  }
  const int steps = static_cast<int>(actions_.size());
  stats_.last_rollout_transitions = steps;
  stats_.last_rollout_reward_sum = 0;
  for (double v : rewards_) stats_.last_rollout_reward_sum += v;
  const bool discarded = discard_rollout_;
  discard_rollout_ = false;
  if (discarded && steps >= 1) {
    Log(absl::StrCat("roll-out ", index, " is not recorded: its ", steps,
                     " steps came at the camera's wrong rate"));
    stats_.last_rollout_transitions = 0;
  }
  if (steps >= 1 && !discarded) {
    Rollout r;
    r.id = absl::StrFormat("%s-%06d", options_.rollout_id_prefix, index);
    r.worker_id = options_.worker_id;
    r.policy_version = policy_version_;
    r.feature_map_fingerprint = policy_fingerprint_;
    r.ended_by_reset = completed;
    // Wall time, not the loop's clock (a manual one under --lockstep): when it was recorded,
    // which the disk buffer keeps until the learner has it.
    r.finished_unix_ms = absl::ToUnixMillis(absl::Now());
    const int dim = static_cast<int>(observations_[0].size());
    r.observations.resize(steps + 1, dim);
    for (int i = 0; i <= steps; ++i) r.observations.row(i) = observations_[i].transpose();
    r.actions.resize(steps, 1);
    r.raw_actions.resize(steps, 1);
    r.rewards.resize(steps);
    for (int i = 0; i < steps; ++i) {
      r.actions(i, 0) = actions_[i];
      r.raw_actions(i, 0) = raw_actions_[i];
      r.rewards(i) = rewards_[i];
    }
    r.clipped = clipped_;
    // The joint state the step was taken at and the torque commanded, for the Fig. 8a phase
    // plot from the stored roll-outs (a vision observation does not contain them).
    r.measurement_names = {"theta", "theta_dot", "torque"};
    r.measurements.resize(steps, 3);
    for (int i = 0; i < steps; ++i) {
      for (int k = 0; k < 3; ++k) r.measurements(i, k) = measured_[i][k];
    }
    if (absl::Status s = deps_.buffer->Put(r); s.ok()) {
      ++stats_.rollouts_buffered;
      if (deps_.pump != nullptr) deps_.pump->Notify();
    } else {
      ++stats_.buffer_errors;
      Log(absl::StrCat("could not buffer roll-out ", r.id, ": ", s.message()));
    }
  }
  observations_.clear();
  actions_.clear();
  raw_actions_.clear();
  rewards_.clear();
  clipped_.clear();
  measured_.clear();
  policy_.reset();
}

}  // namespace reps
