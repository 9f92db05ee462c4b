#include "robot_bridge/robot_environment.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "sim/environments.h"

namespace reps {

absl::Status RobotEnvironmentOptions::Validate() const {
  if (absl::Status s = preprocessor.Validate(); !s.ok()) return s;
  if (absl::Status s = feedback.Validate(); !s.ok()) return s;
  if (absl::Status s = robot.Validate(); !s.ok()) return s;
  if (absl::Status s = camera.Validate(); !s.ok()) return s;
  if (frames_per_step < 1) {
    return absl::InvalidArgumentError(absl::StrCat("RobotEnvironmentOptions.frames_per_step is ",
                                                   frames_per_step, "; need >= 1"));
  }
  if (steps_per_rollout < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RobotEnvironmentOptions.steps_per_rollout is ", steps_per_rollout, "; need >= 1"));
  }
  if (start_angles.empty()) {
    return absl::InvalidArgumentError("RobotEnvironmentOptions.start_angles is empty");
  }
  for (size_t i = 0; i < start_angles.size(); ++i) {
    const double a = start_angles[i];
    if (!std::isfinite(a) || !(a > feedback.lower_threshold && a < feedback.upper_threshold)) {
      return absl::InvalidArgumentError(
          absl::StrCat("RobotEnvironmentOptions.start_angles[", i, "] is ", a,
                       "; it must lie between the feedback regions (", feedback.lower_threshold,
                       ", ", feedback.upper_threshold, ")"));
    }
  }
  if (!std::isfinite(max_increment) || !(max_increment > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("RobotEnvironmentOptions.max_increment is ",
                                                   max_increment, "; it must be finite and > 0"));
  }
  if (!(gamma > 0.0 && gamma <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("RobotEnvironmentOptions.gamma is ", gamma, "; it must be in (0, 1]"));
  }
  return absl::OkStatus();
}

absl::StatusOr<ObservationKind> ParseObservationKind(const std::string& name) {
  if (name == "vision") return ObservationKind::kVision;
  if (name == "joints") return ObservationKind::kJoints;
  return absl::InvalidArgumentError(
      absl::StrCat("robot observation mode '", name, "' is unknown; valid: vision, joints"));
}

absl::StatusOr<std::unique_ptr<RobotEnvironment>> RobotEnvironment::Create(
    const RobotEnvironmentOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  SimulatedCameraOptions camera = options.camera;
  camera.render = options.observation == ObservationKind::kVision;
  absl::StatusOr<SimulatedRig> rig = MakeSimulatedRig(options.robot, camera, /*lockstep=*/true);
  if (!rig.ok()) return rig.status();
  absl::StatusOr<Preprocessor> pre = Preprocessor::Create(options.preprocessor);
  if (!pre.ok()) return pre.status();
  absl::StatusOr<SafetyFeedback> fb = SafetyFeedback::Create(options.feedback);
  if (!fb.ok()) return fb.status();
  if (absl::Status s = HandFeedbackToDriver(*rig->robot, options.feedback); !s.ok()) return s;
  return std::unique_ptr<RobotEnvironment>(
      new RobotEnvironment(options, *std::move(rig), *std::move(pre), *std::move(fb)));
}

RobotEnvironment::RobotEnvironment(const RobotEnvironmentOptions& options, SimulatedRig rig,
                                   Preprocessor preprocessor, SafetyFeedback feedback)
    : options_(options),
      rig_(std::move(rig)),
      preprocessor_(std::move(preprocessor)),
      feedback_(std::move(feedback)),
      control_period_(rig_.camera->frame_period() * options.frames_per_step) {}

int RobotEnvironment::observation_dim() const {
  return options_.observation == ObservationKind::kVision ? options_.preprocessor.feature_dim()
                                                          : 3;
}

std::vector<bool> RobotEnvironment::periodic() const {
  return std::vector<bool>(observation_dim(), false);
}

std::vector<int> RobotEnvironment::bandwidth_groups() const {
  if (options_.observation == ObservationKind::kJoints) return {0, 1, 2};
  const PreprocessorOptions& p = options_.preprocessor;
  const int pixels = p.rows * p.cols;
  std::vector<int> groups(pixels, 0);
  if (p.include_difference) groups.insert(groups.end(), pixels, 1);
  if (p.include_torque) groups.push_back(p.include_difference ? 2 : 1);
  return groups;
}

ActionBounds RobotEnvironment::action_bounds() const {
  return ActionBounds{Eigen::VectorXd::Constant(1, -options_.max_increment),
                      Eigen::VectorXd::Constant(1, options_.max_increment)};
}

Termination RobotEnvironment::termination() const {
  Termination t;
  t.kind = Termination::Kind::kFixedLength;
  t.length = options_.steps_per_rollout;
  return t;
}

void RobotEnvironment::Record(const absl::Status& s) {
  if (!s.ok() && status_.ok()) status_ = s;
}

Eigen::VectorXd RobotEnvironment::Observe(int frames) {
  Eigen::VectorXd obs = Eigen::VectorXd::Zero(observation_dim());
  // On the lockstep clock the wait is a jump, but it is bounded all the same: the frame is due
  // `frames` periods from now (plus jitter).
  const absl::Time deadline =
      rig_.clock->Now() + rig_.camera->frame_period() * (frames + 1);
  absl::StatusOr<Frame> f = rig_.camera->WaitForFrame(sequence_ + frames - 1, deadline);
  if (!f.ok()) {
    Record(f.status());
    return obs;
  }
  sequence_ = f->sequence;
  absl::StatusOr<JointState> js = rig_.robot->ReadJointState();
  if (!js.ok()) {
    Record(js.status());
    return obs;
  }
  joint_ = *js;
  Record(BuildObservation(options_.observation, f->image, joint_, tau_prev_, &preprocessor_,
                          &obs));
  return obs;
}

Eigen::VectorXd RobotEnvironment::Reset(Rng& rng) {
  const uint64_t index = rng.UniformInt(options_.start_angles.size());
  const uint64_t camera_seed = rng.NextU64();
  // Drawn only with a disturbance, so that runs without one draw as before.
  const bool disturbed = options_.robot.disturbance_std > 0;
  const uint64_t disturbance_seed = disturbed ? rng.NextU64() : 0;
  started_ = true;
  rig_.robot->ClearFaults();  // the operator re-arms a robot that faulted in the last roll-out
  absl::StatusOr<double> holding = rig_.robot->MoveToStart(
      options_.start_angles[index],
      rig_.clock->Now() + options_.robot.reset_duration + absl::Seconds(1));
  Record(holding.status());
  // After the move, so that the roll-out's first draw is its own (not spent on a lag of the
  // last roll-out's clock).
  if (disturbed) rig_.robot->ReseedDisturbance(disturbance_seed);
  tau_prev_ = holding.ok() ? *holding : 0.0;
  rig_.camera->Restart(camera_seed);
  feedback_.Reset();
  preprocessor_.Reset();
  last_feedback_ = FeedbackTerms{};
  return Observe(1);
}

StepResult RobotEnvironment::Step(const Eigen::VectorXd& action, Rng& rng) {
  if (!started_) Reset(rng);
  const double u =
      std::clamp(action.size() > 0 ? action(0) : 0.0, -options_.max_increment,
                 options_.max_increment);
  last_feedback_ = feedback_.Apply(tau_prev_, u, joint_.position, joint_.velocity);
  absl::Status s = rig_.robot->CommandTorque(last_feedback_.applied, control_period_);
  // A latched drive fault refuses commands: the braked joint is the outcome, shown by state().
  if (!s.ok() && rig_.robot->Peek().fault == RobotPendulum::Fault::kNone) Record(s);
  StepResult r;
  r.reward = RobotReward(joint_.position, u);
  tau_prev_ = last_feedback_.applied;
  r.observation = Observe(options_.frames_per_step);
  return r;
}

Eigen::VectorXd RobotEnvironment::state() const {
  const SimulatedJoint j = rig_.robot->Peek();
  Eigen::VectorXd s(4);
  s << joint_.position, joint_.velocity, tau_prev_, static_cast<double>(static_cast<int>(j.fault));
  return s;
}

std::unique_ptr<Environment> RobotEnvironment::Clone() const {
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = Create(options_);
  // The options were valid when this environment was created, so Create cannot fail.
  return env.ok() ? std::unique_ptr<Environment>(*std::move(env)) : nullptr;
}

absl::StatusOr<std::unique_ptr<Environment>> MakeRobotEnvironment(
    const std::string& observation, const RobotEnvironmentOptions& base) {
  absl::StatusOr<ObservationKind> kind = ParseObservationKind(observation);
  if (!kind.ok()) return kind.status();
  RobotEnvironmentOptions o = base;
  o.observation = *kind;
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  if (!env.ok()) return env.status();
  return std::unique_ptr<Environment>(*std::move(env));
}

absl::Status RegisterRobotEnvironment() {
  static const absl::Status* const registered = new absl::Status(RegisterEnvironment(
      "robot", [](const EnvironmentOptions& options)
                   -> absl::StatusOr<std::unique_ptr<Environment>> {
        const std::string init = options.init.empty() ? "vision" : options.init;
        std::vector<std::string> parts = absl::StrSplit(init, ':');
        if (parts[0].empty()) parts[0] = "vision";  // empty parts keep their defaults
        const std::string feedback =
            parts.size() > 1 && !parts[1].empty() ? parts[1] : "servo";
        const std::string starts = parts.size() > 2 && !parts[2].empty() ? parts[2] : "hanging";
        // STARTS: hanging | spread | angles in radians separated by '/', e.g. -0.3/0/0.3.
        const absl::StatusOr<std::vector<double>> angles =
            starts == "hanging"  ? DefaultStartAngles()
            : starts == "spread" ? SpreadStartAngles()
                                 : ParseStartAngles(starts, '/');
        absl::StatusOr<SafetyFeedbackOptions> preset = FeedbackPreset(feedback);
        absl::StatusOr<ObservationKind> kind = ParseObservationKind(parts[0]);
        // Part i as a finite number into *v, which keeps its default when the part is absent
        // or empty; false if it is not a finite number.
        auto number_part = [&parts](size_t i, double* v) {
          return parts.size() <= i || parts[i].empty() ||
                 (absl::SimpleAtod(parts[i], v) && std::isfinite(*v));
        };
        RobotEnvironmentOptions o;
        // JITTER: the camera's frame jitter bound in ms (the transition noise), default 3.
        double jitter_ms = absl::ToDoubleMilliseconds(o.camera.jitter);
        const bool jitter_ok = number_part(3, &jitter_ms) && jitter_ms >= 0;
        // SCALE: the preprocessor's feature units per 8-bit intensity level (vision only),
        // reps-robot-bridge --intensity_scale; default 1/255.
        double scale = o.preprocessor.intensity_scale;
        const bool scale_ok = number_part(4, &scale) && scale > 0;
        // DISTURBANCE: the sd of the simulated robot's external torque (N m, redrawn every
        // 100 ms; SimulatedRobotOptions::disturbance_std), default 0.
        double disturbance = o.robot.disturbance_std;
        const bool disturbance_ok = number_part(5, &disturbance) && disturbance >= 0;
        if (!preset.ok() || !kind.ok() || parts.size() > 6 || !angles.ok() || !jitter_ok ||
            !scale_ok || !disturbance_ok) {
          return absl::InvalidArgumentError(absl::StrCat(
              "init '", init, "' is not valid for environment 'robot'; valid: "
              "OBSERVATION[:FEEDBACK[:STARTS[:JITTER[:SCALE[:DISTURBANCE]]]]] with OBSERVATION "
              "vision | "
              "joints, "
              "FEEDBACK paper | sim-tuned | sim-envelope | servo (default servo), STARTS hanging "
              "(the ten start angles -pi + {-0.45, ..., 0.45}, the default) | spread (ten from "
              "-3.7 to 0.5 rad) | angles in radians separated by '/' (e.g. -0.3/0/0.3), and "
              "JITTER the camera's frame jitter bound in ms (default 3), SCALE the vision "
              "features' units per 8-bit intensity level (> 0, default 1/255; "
              "reps-robot-bridge --intensity_scale), DISTURBANCE the simulated robot's external "
              "torque sd in N m, redrawn every 100 ms (>= 0, default 0; reps-robot-bridge "
              "--sim_disturbance_std)"));
        }
        o.feedback = *preset;
        o.start_angles = *angles;  // range-checked by Create's Validate
        o.camera.jitter = absl::Milliseconds(jitter_ms);  // range-checked likewise
        o.preprocessor.intensity_scale = scale;
        o.robot.disturbance_std = disturbance;
        return MakeRobotEnvironment(parts[0], o);
      }));
  return *registered;
}

}  // namespace reps
