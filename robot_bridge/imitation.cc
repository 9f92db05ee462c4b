#include "robot_bridge/imitation.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/status_macros.h"
#include "sim/rollout_loop.h"

namespace reps {

namespace {

// What both collectors need of `env`: the joint state, before any roll-out (a privileged actor
// would read the same missing state). `who` begins the message.
absl::Status CheckJointState(const Environment& env, const char* who) {
  if (const Eigen::Index n = env.state().size(); n < 3) {
    return absl::FailedPreconditionError(absl::StrCat(
        who, ": the environment '", env.name(), "' gives no joint state (Environment::state() has ",
        n, " entries, need >= 3)"));
  }
  return absl::OkStatus();
}

// A trace of one state per step and one after the last, each with the joint state.
absl::Status CheckTrace(const Environment& env, const RolloutTrace& trace, const Rollout& r,
                        const char* who) {
  if (trace.states.cols() < 3 || trace.states.rows() != r.steps() + 1) {
    return absl::InternalError(absl::StrCat(who, ": the environment '", env.name(), "' traced ",
                                            trace.states.rows(), " x ", trace.states.cols(),
                                            " states for a roll-out of ", r.steps(), " steps"));
  }
  return absl::OkStatus();
}

}  // namespace

PrivilegedPolicy::PrivilegedPolicy(const Environment* env, JointController controller,
                                   double noise_std)
    : env_(env),
      controller_(std::move(controller)),
      variance_(noise_std * noise_std),
      state_dim_(env->observation_dim()),
      bounds_(env->action_bounds()) {}

void PrivilegedPolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& /*s*/,
                                Eigen::VectorXd* mean, double* variance) const {
  const Eigen::VectorXd state = env_->state();
  mean->resize(1);
  (*mean)(0) = controller_(state.head(std::min<Eigen::Index>(3, state.size())));
  *variance = variance_;
}

absl::StatusOr<std::vector<Rollout>> LabelledRollouts(Environment& env, const Policy& actor,
                                                      const JointController& teacher, int count,
                                                      Rng& rng) {
  if (env.action_bounds().dim() != 1) {
    return absl::FailedPreconditionError(absl::StrCat(
        "imitation: the environment '", env.name(), "' has ", env.action_bounds().dim(),
        " action dims; the teacher gives one"));
  }
  RETURN_IF_ERROR(CheckJointState(env, "imitation"));
  std::vector<Rollout> out;
  out.reserve(std::max(count, 0));
  for (int i = 0; i < count; ++i) {
    RolloutTrace trace;
    ASSIGN_OR_RETURN(Rollout r, RunRollout(env, actor, rng, {}, &trace));
    RETURN_IF_ERROR(CheckTrace(env, trace, r, "imitation"));
    r.raw_actions.resize(r.steps(), 1);
    for (int t = 0; t < r.steps(); ++t) {
      r.raw_actions(t, 0) = teacher(trace.states.row(t).head(3).transpose());
    }
    out.push_back(std::move(r));
  }
  return out;
}

double RmsLabelError(const Policy& policy, const std::vector<Rollout>& data) {
  double sum = 0.0;
  long steps = 0;
  for (const Rollout& r : data) {
    for (int t = 0; t < r.steps(); ++t) {
      const Eigen::VectorXd a = policy.MeanAction(r.observations.row(t).transpose());
      sum += (a - r.raw_actions.row(t).transpose()).squaredNorm();
      ++steps;
    }
  }
  return steps > 0 ? std::sqrt(sum / static_cast<double>(steps)) : 0.0;
}

absl::StatusOr<ImitationFit> FitToLabels(const std::vector<Rollout>& data,
                                         LearnerOptions options) {
  options.fit_policy_to_draws = true;  // the labels are the draws
  ASSIGN_OR_RETURN(Learner learner, Learner::Create(options));
  ImitationFit fit;
  ASSIGN_OR_RETURN(fit.update,
                   learner.FitPolicy(data, Eigen::VectorXd::Ones(CountTransitions(data))));
  fit.rms_error = RmsLabelError(*fit.update.policy, data);
  return fit;
}

absl::Status SplitLearningOptions::Validate() const {
  if (initial_rollouts < 2 || rollouts_per_iteration < 1 || window_rollouts < 2 ||
      iterations < 0 || !(exploration_std > 0.0) || !std::isfinite(exploration_std)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "split learning: initial_rollouts is ", initial_rollouts, " (need >= 2), "
        "rollouts_per_iteration ", rollouts_per_iteration, " (need >= 1), window_rollouts ",
        window_rollouts, " (need >= 2), iterations ", iterations, " (need >= 0), "
        "exploration_std ", exploration_std, " (need finite > 0)"));
  }
  return absl::OkStatus();
}

absl::Status LearnWithJointDual(Environment& env, Learner& joint_learner,
                                Learner& observation_learner, const SplitLearningOptions& options,
                                Rng& rng,
                                const std::function<absl::Status(const SplitIteration&)>&
                                    on_iteration) {
  RETURN_IF_ERROR(options.Validate());
  RETURN_IF_ERROR(CheckJointState(env, "split learning"));
  ASSIGN_OR_RETURN(GaussianPolicy exploratory,
                   GaussianPolicy::Exploratory(env.observation_dim(), env.action_bounds(),
                                               options.exploration_std));
  std::shared_ptr<const Policy> current = std::make_shared<GaussianPolicy>(std::move(exploratory));
  // The window twice: as observed, and with the joint state as the observation.
  std::deque<Rollout> observed, joints;
  auto collect = [&](int count) -> absl::Status {
    for (int i = 0; i < count; ++i) {
      RolloutTrace trace;
      ASSIGN_OR_RETURN(Rollout r, RunRollout(env, *current, rng, {}, &trace));
      RETURN_IF_ERROR(CheckTrace(env, trace, r, "split learning"));
      Rollout j = r;
      j.observations = trace.states.leftCols(3);
      observed.push_back(std::move(r));
      joints.push_back(std::move(j));
    }
    while (static_cast<int>(observed.size()) > options.window_rollouts) {
      observed.pop_front();
      joints.pop_front();
    }
    return absl::OkStatus();
  };
  RETURN_IF_ERROR(collect(options.initial_rollouts));
  for (int k = 1; k <= options.iterations; ++k) {
    if (k > 1) RETURN_IF_ERROR(collect(options.rollouts_per_iteration));
    const std::vector<Rollout> joint_window(joints.begin(), joints.end());
    const std::vector<Rollout> observed_window(observed.begin(), observed.end());
    ASSIGN_OR_RETURN(UpdateResult dual, joint_learner.Update(joint_window));
    SplitIteration it;
    it.iteration = k;
    it.window_reward = dual.diagnostics.mean_reward;
    it.dual = dual.diagnostics;
    if (dual.policy) {  // the dual had a solution: its weights fit the observation's policy
      ASSIGN_OR_RETURN(UpdateResult fit, observation_learner.FitPolicy(observed_window,
                                                                        dual.weights));
      it.policy = fit.diagnostics;
      it.policy_updated = true;
      current = fit.policy;
    }
    it.current = current;
    RETURN_IF_ERROR(on_iteration(it));
  }
  return absl::OkStatus();
}

}  // namespace reps
