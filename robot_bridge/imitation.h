// Imitation as a diagnostic of the learner's policy class (issue 5, robot_bridge/README.md): can
// the policy the learner fits (its Sec. 2.6 policy search and Eq. 15, the random-Fourier-feature
// GaussianPolicy workers run), given a known controller's increments as its targets, do what
// that controller does from a given observation? The controller (the "teacher") reads the
// simulated robot's true joint state; the fitted policy sees only the environment's observation
// (the 601 vision numbers of Fig. 7, or the joints). That separates the representation from the
// reinforcement learning: if a vision policy fitted to a controller that balances cannot
// balance, REPS iterations on the same policy class cannot be expected to find that balance.
//
// The fit is Learner::FitPolicy with uniform weights on the labelled roll-outs, with the
// experiment's learner options: the learner's own policy search (Sec. 2.6) and Eq. 15, i.e.
// regression of the teacher's increments on the observations. No dual runs.
#ifndef REPS_ROBOT_BRIDGE_IMITATION_H_
#define REPS_ROBOT_BRIDGE_IMITATION_H_

#include <functional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "client/runtime/rng.h"
#include "client/runtime/rollout.h"
#include "server/learner/learner.h"
#include "sim/environment.h"

namespace reps {

// A controller of the joint state [theta, theta_dot, tau_prev] (the first three entries of
// RobotEnvironment::state()) returning the torque increment, already inside the action bounds.
using JointController = std::function<double(const Eigen::VectorXd& joint_state)>;

// A policy that ignores its observation and acts on its environment's true state instead (a
// privileged teacher): mean controller(env.state().head(3)), variance noise_std^2, inside the
// environment's action bounds. Valid only while `env` is the environment the roll-out loop is
// stepping (RunRollout asks for each step's action when the environment is at that step's
// state), and while `env` lives. One action dim. Not for EvaluateBatch on other states.
class PrivilegedPolicy : public Policy {
 public:
  PrivilegedPolicy(const Environment* env, JointController controller, double noise_std);
  int state_dim() const override { return state_dim_; }
  int action_dim() const override { return 1; }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;

 private:
  const Environment* env_;
  JointController controller_;
  double variance_;
  int state_dim_;
  ActionBounds bounds_;
};

// `count` roll-outs of `actor` in `env` (RunRollout, seeds from `rng`), each with its draws
// (raw_actions) replaced by the teacher's increment at the state the step was taken in: the
// labels the fit regresses on. The applied actions stay the actor's. FailedPrecondition, before
// any roll-out, when `env` has no joint state (Environment::state() shorter than 3) or more than
// one action dim.
absl::StatusOr<std::vector<Rollout>> LabelledRollouts(Environment& env, const Policy& actor,
                                                      const JointController& teacher, int count,
                                                      Rng& rng);

struct ImitationFit {
  UpdateResult update;      // the learner's fit: the policy and the searched values
  double rms_error = 0.0;   // the fitted mean action against the labels, over the fitted data
};

// The learner's policy fitted to the labels of `data` (LabelledRollouts): Learner::FitPolicy
// with uniform weights under `options` (fit_policy_to_draws forced on: the labels are the draws).
// The learner's errors (InvalidArgument for data that does not fit the options).
absl::StatusOr<ImitationFit> FitToLabels(const std::vector<Rollout>& data,
                                         LearnerOptions options);

// The root-mean-square difference between `policy`'s clipped mean and the labels (raw_actions)
// of `data`, over every step: how well a policy reproduces a teacher on the teacher's states.
double RmsLabelError(const Policy& policy, const std::vector<Rollout>& data);

// Learning with the dual on the joint state and the policy on the observation (a diagnostic,
// the other half of the question above): Sec. 3.1's protocol (initial exploratory roll-outs,
// then per iteration roll-outs of the current policy, a window of the newest), where each
// iteration's weights come from Learner::Update of `joint_learner`, whose window is the same
// roll-outs with the observations replaced by the joint state [theta, theta_dot, tau_prev]
// (the environment's state(); rewards and actions the same), and the policy is
// `observation_learner`.FitPolicy on the observations with those weights. If this learns where
// REPS on the observation alone does not, what it lacks is in its dual (V, the embedding), not
// in its policy.
struct SplitLearningOptions {
  int initial_rollouts = 30;
  int rollouts_per_iteration = 10;
  int window_rollouts = 30;
  int iterations = 15;
  double exploration_std = 1.0;  // the exploratory policy's white noise (N m)
  absl::Status Validate() const;
};

struct SplitIteration {
  int iteration = 0;
  double window_reward = 0.0;       // per step over the window
  UpdateDiagnostics dual;    // the joint-state learner's update: its dual and V's values
  // The observation learner's FitPolicy (the policy search), when the dual had a solution
  // (policy_updated); else empty, and `current` is the previous policy.
  UpdateDiagnostics policy;
  bool policy_updated = false;
  std::shared_ptr<const Policy> current;  // the policy after this iteration (observation)
};

// Runs the protocol in `env` (observations as the environment gives them; state() must hold
// the joint state) with roll-out seeds from `rng`, calling `on_iteration` after each update
// (an error from it stops the run). A dual without a solution keeps the previous policy, as
// the experiment runner does. InvalidArgument for bad options, FailedPrecondition for an
// environment without a joint state; the learners' errors.
absl::Status LearnWithJointDual(Environment& env, Learner& joint_learner,
                                Learner& observation_learner, const SplitLearningOptions& options,
                                Rng& rng,
                                const std::function<absl::Status(const SplitIteration&)>&
                                    on_iteration);

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_IMITATION_H_
