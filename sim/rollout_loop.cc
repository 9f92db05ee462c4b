#include "sim/rollout_loop.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace reps {
namespace {

absl::Status CheckCompatible(const Environment& env, const Policy& policy) {
  if (policy.state_dim() != env.observation_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("policy state_dim is ", policy.state_dim(), " but environment '", env.name(),
                     "' has observation_dim ", env.observation_dim()));
  }
  const ActionBounds env_bounds = env.action_bounds();
  if (policy.action_dim() != env_bounds.dim() || policy.bounds().dim() != env_bounds.dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "policy action_dim is ", policy.action_dim(), " (bounds ", policy.bounds().dim(),
        ") but environment '", env.name(), "' has ", env_bounds.dim(), " action dims"));
  }
  for (int d = 0; d < env_bounds.dim(); ++d) {
    if (policy.bounds().low(d) < env_bounds.low(d) ||
        policy.bounds().high(d) > env_bounds.high(d)) {
      return absl::InvalidArgumentError(
          absl::StrCat("policy bounds[", d, "] = [", policy.bounds().low(d), ", ",
                       policy.bounds().high(d), "] are not inside environment '", env.name(),
                       "' bounds [", env_bounds.low(d), ", ", env_bounds.high(d), "]"));
    }
  }
  const Termination term = env.termination();
  if (term.kind == Termination::Kind::kFixedLength && term.length < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "environment '", env.name(), "' termination length must be >= 1, got ", term.length));
  }
  if (term.kind == Termination::Kind::kRandomReset && !(env.gamma() > 0.0 && env.gamma() < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("environment '", env.name(),
                     "' gamma must be in (0, 1) for random resets, got ", env.gamma()));
  }
  return absl::OkStatus();
}

// Release builds have no Eigen size asserts: a wrong-sized row would corrupt memory silently.
absl::Status CheckObservation(const Environment& env, const Eigen::VectorXd& obs, int step) {
  if (obs.size() != env.observation_dim()) {
    return absl::InternalError(absl::StrCat("environment '", env.name(), "' returned an ",
                                            obs.size(), "-dim observation at step ", step,
                                            "; its observation_dim is ", env.observation_dim()));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status RolloutOptions::Validate() const {
  if (max_steps < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("rollout max_steps must be >= 1, got ", max_steps));
  }
  if (gamma.has_value() && !(*gamma >= 0.0 && *gamma < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "rollout gamma must be in [0, 1) (a reset probability 1 - gamma > 0), got ", *gamma));
  }
  if (fixed_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("rollout fixed_steps must be >= 0 (0: none), got ", fixed_steps));
  }
  return absl::OkStatus();
}

absl::StatusOr<Rollout> RunRollout(Environment& env, const Policy& policy, Rng& rng,
                                   const RolloutOptions& options, RolloutTrace* trace) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (absl::Status s = CheckCompatible(env, policy); !s.ok()) return s;

  Rng env_rng(rng.NextU64());
  Rng policy_rng(rng.NextU64());
  Rng reset_rng(rng.NextU64());

  Termination term = env.termination();
  if (options.fixed_steps > 0) {
    term.kind = Termination::Kind::kFixedLength;
    term.length = options.fixed_steps;
  } else if (options.gamma.has_value()) {
    term.kind = Termination::Kind::kRandomReset;
  }
  const double reset_probability = 1.0 - options.gamma.value_or(env.gamma());
  const int obs_dim = env.observation_dim();
  const int act_dim = policy.action_dim();

  // Rows grow by doubling; the expected length is 1 / (1 - gamma), so start there.
  int capacity = term.kind == Termination::Kind::kFixedLength
                     ? term.length
                     : static_cast<int>(std::ceil(1.0 / std::max(reset_probability, 1e-3)));
  capacity = std::max(1, std::min(capacity, options.max_steps));
  Eigen::MatrixXd obs(capacity + 1, obs_dim);
  Eigen::MatrixXd actions(capacity, act_dim);
  Eigen::MatrixXd raw_actions(capacity, act_dim);
  Eigen::VectorXd rewards(capacity);
  std::vector<uint8_t> clipped;
  clipped.reserve(capacity);
  std::vector<Eigen::VectorXd> states;

  Eigen::VectorXd current = env.Reset(env_rng);
  if (absl::Status s = CheckObservation(env, current, 0); !s.ok()) return s;
  obs.row(0) = current.transpose();
  if (trace != nullptr) states.push_back(env.state());

  int t = 0;
  bool ended_by_reset = false;
  while (true) {
    if (t == capacity) {
      capacity = std::min(2 * capacity, options.max_steps);
      obs.conservativeResize(capacity + 1, Eigen::NoChange);
      actions.conservativeResize(capacity, Eigen::NoChange);
      raw_actions.conservativeResize(capacity, Eigen::NoChange);
      rewards.conservativeResize(capacity);
    }
    const ActionSample sample = policy.Sample(current, policy_rng);
    StepResult result = env.Step(sample.action, env_rng);
    if (absl::Status s = CheckObservation(env, result.observation, t + 1); !s.ok()) return s;
    actions.row(t) = sample.action.transpose();
    raw_actions.row(t) = sample.raw.transpose();
    rewards(t) = result.reward;
    clipped.push_back(sample.clipped ? 1 : 0);
    obs.row(t + 1) = result.observation.transpose();
    if (trace != nullptr) states.push_back(env.state());

    bool stop = false;
    if (options.on_step) {
      StepInfo info;
      info.step = t;
      info.observation = &current;
      info.sample = &sample;
      info.result = &result;
      stop = !options.on_step(info);
    }
    ++t;
    // The reset draw is taken after every step, whatever ends the roll-out, so the reset
    // stream stays aligned with the step count.
    const bool reset = term.kind == Termination::Kind::kFixedLength
                           ? t >= term.length
                           : reset_rng.Uniform() < reset_probability;
    if (reset) {  // a complete roll-out, even if the hook also asked to stop here
      ended_by_reset = true;
      break;
    }
    if (stop) break;
    if (t >= options.max_steps) break;
    current = std::move(result.observation);
  }

  Rollout rollout;
  rollout.observations = obs.topRows(t + 1);
  rollout.actions = actions.topRows(t);
  rollout.raw_actions = raw_actions.topRows(t);
  rollout.rewards = rewards.head(t);
  rollout.clipped = std::move(clipped);
  rollout.ended_by_reset = ended_by_reset;
  if (trace != nullptr) {
    const int state_dim = states.empty() ? 0 : static_cast<int>(states.front().size());
    trace->states.resize(static_cast<Eigen::Index>(states.size()), state_dim);
    for (size_t i = 0; i < states.size(); ++i) {
      trace->states.row(static_cast<Eigen::Index>(i)) = states[i].transpose();
    }
  }
  return rollout;
}

absl::StatusOr<std::vector<Rollout>> RunRollouts(Environment& env, const Policy& policy, Rng& rng,
                                                 int count, const RolloutOptions& options) {
  if (count < 0) {
    return absl::InvalidArgumentError(absl::StrCat("rollout count must be >= 0, got ", count));
  }
  std::vector<Rollout> rollouts;
  rollouts.reserve(count);
  for (int i = 0; i < count; ++i) {
    absl::StatusOr<Rollout> r = RunRollout(env, policy, rng, options);
    if (!r.ok()) return r.status();
    rollouts.push_back(*std::move(r));
  }
  return rollouts;
}

absl::StatusOr<double> MeanRewardPerStep(const std::vector<Rollout>& rollouts) {
  double total = 0.0;
  long steps = 0;
  for (const Rollout& r : rollouts) {
    total += r.rewards.sum();
    steps += r.steps();
  }
  if (steps == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("mean reward per step needs at least one step; got ", rollouts.size(),
                     " roll-outs with 0 steps"));
  }
  return total / static_cast<double>(steps);
}

}  // namespace reps
