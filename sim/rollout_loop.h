// The roll-out loop shared by the offline experiments and the roll-out workers: runs a policy in
// an environment from Reset() until the reset (Sec. 2.3: after every step with probability
// 1 - gamma, or after the environment's fixed length), capped at max_steps, and records the
// Rollout the learner consumes. Stateless; thread-safe given one Environment and Rng per thread.
//
// Randomness: each roll-out takes three fresh seeds from the caller's Rng, for three
// independent streams: the environment (initial state and transition noise), the policy's
// action noise, and the reset decisions. Every environment here draws a fixed number of values
// per step, so with the same seed different policies see the same initial states, the same
// noise and the same roll-out lengths (common random numbers): evaluations with a fixed seed
// (Sec. 3.1) then compare policies, not luck.
#ifndef REPS_SIM_ROLLOUT_LOOP_H_
#define REPS_SIM_ROLLOUT_LOOP_H_

#include <functional>
#include <optional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "client/runtime/rng.h"
#include "client/runtime/rollout.h"
#include "sim/environment.h"

namespace reps {

// What the per-step hook sees, after step `step` (0-based) has been applied. The pointers are
// valid only during the call.
struct StepInfo {
  int step = 0;
  const Eigen::VectorXd* observation = nullptr;  // the state the action was chosen in
  const ActionSample* sample = nullptr;          // mean, stddev, raw and applied action
  const StepResult* result = nullptr;            // next observation and reward
};

struct RolloutOptions {
  // Hard cap on the steps of one roll-out; a roll-out cut here has ended_by_reset = false.
  // Default 2000: with gamma = 0.98 a random reset comes later only with probability 2e-18.
  int max_steps = 2000;
  // The experiment's own reset: when set, each step ends the roll-out with probability
  // 1 - gamma (in (0, 1]) instead of the environment's; with fixed_steps > 0, the roll-out is
  // exactly that many steps (ended_by_reset) instead. A worker takes both from the experiment's
  // config (before, reps-sim used the environment's constants whatever the experiment said).
  std::optional<double> gamma;
  int fixed_steps = 0;
  // Optional hook called after every step, e.g. to pace a worker at its control rate (10 Hz)
  // or to stop on shutdown. Returning false ends the roll-out after that step, with
  // ended_by_reset = false unless the reset came at that very step. Runs on the calling thread.
  std::function<bool(const StepInfo&)> on_step;

  absl::Status Validate() const;
};

// Optional extra output: the environment's true state (Environment::state()) before the first
// step and after every step, (T + 1) rows; 0 columns when the environment does not provide it.
struct RolloutTrace {
  Eigen::MatrixXd states;
};

// Runs one roll-out. InvalidArgument (naming the field) when the options are invalid, when the
// policy's state or action dims do not match the environment's, when the policy's bounds are
// not inside the environment's (the recorded action must be the applied one), or when the
// environment's termination or gamma cannot end a roll-out. Internal if the environment returns an
// observation of the wrong size. policy_version, id and worker_id of the result are left for the
// caller.
absl::StatusOr<Rollout> RunRollout(Environment& env, const Policy& policy, Rng& rng,
                                   const RolloutOptions& options = {},
                                   RolloutTrace* trace = nullptr);

// `count` roll-outs in sequence (each takes its seeds from `rng` in turn).
absl::StatusOr<std::vector<Rollout>> RunRollouts(Environment& env, const Policy& policy, Rng& rng,
                                                 int count, const RolloutOptions& options = {});

// Mean reward per step over all transitions of all roll-outs (sum of rewards / number of
// steps): the average reward under the reset-induced stationary distribution that REPS
// optimises, and the `eval_mean_reward` of the experiment protocol. InvalidArgument when there
// are no steps.
absl::StatusOr<double> MeanRewardPerStep(const std::vector<Rollout>& rollouts);

}  // namespace reps

#endif  // REPS_SIM_ROLLOUT_LOOP_H_
