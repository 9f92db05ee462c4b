#include "sim/worker_eval.h"

#include <cmath>
#include <memory>

#include "absl/strings/str_cat.h"
#include "sim/environments.h"
#include "sim/pendulum.h"

namespace reps {
namespace {

absl::Status CheckFits(const Environment& env, const Policy& policy) {
  if (policy.state_dim() != env.observation_dim() ||
      policy.action_dim() != env.action_bounds().dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "the policy maps ", policy.state_dim(), " observation dims to ", policy.action_dim(),
        " actions, but environment '", env.name(), "' observes ", env.observation_dim(),
        " and takes ", env.action_bounds().dim()));
  }
  return absl::OkStatus();
}

}  // namespace

double AngleFromUpright(double theta) { return std::fabs(std::atan2(std::sin(theta), std::cos(theta))); }

absl::Status EvaluationOptions::Validate() const {
  if (episodes < 1) {
    return absl::InvalidArgumentError(absl::StrCat("episodes = ", episodes, ": must be >= 1"));
  }
  if (steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat("steps = ", steps, ": must be >= 1"));
  }
  if (!(upright_radius > 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("upright_radius = ", upright_radius, ": must be > 0"));
  }
  return absl::OkStatus();
}

absl::StatusOr<EvaluationResult> EvaluateMeanPolicy(const Policy& policy,
                                                    const EvaluationOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  const bool pendulum = options.environment == "pendulum";
  EnvironmentOptions env_options;
  env_options.init = options.init.empty() && pendulum ? "down" : options.init;
  absl::StatusOr<std::unique_ptr<Environment>> env =
      MakeEnvironment(options.environment, env_options);
  if (!env.ok()) return env.status();
  if (absl::Status s = CheckFits(**env, policy); !s.ok()) return s;

  EvaluationResult result;
  result.episodes = options.episodes;
  result.steps = options.steps;
  result.is_pendulum = pendulum;
  Rng rng(options.seed);
  double reward = 0.0;
  for (int e = 0; e < options.episodes; ++e) {
    Rng episode = rng.Fork(static_cast<uint64_t>(e));
    Eigen::VectorXd obs = (*env)->Reset(episode);
    for (int t = 0; t < options.steps; ++t) {
      StepResult step = (*env)->Step(policy.MeanAction(obs), episode);
      reward += step.reward;
      obs = std::move(step.observation);
    }
    if (pendulum && AngleFromUpright(obs(0)) <= options.upright_radius) ++result.noisy_swing_ups;
  }
  result.mean_reward_per_step = reward / (static_cast<double>(options.episodes) * options.steps);

  if (pendulum) {
    PendulumOptions po;
    po.init = PendulumOptions::Init::kDown;
    po.control_noise_variance = 0.0;
    absl::StatusOr<std::unique_ptr<Pendulum>> p = Pendulum::Create(po);
    if (!p.ok()) return p.status();
    Rng unused(options.seed);
    Eigen::VectorXd obs = (*p)->Reset(unused);
    for (int t = 0; t < options.steps; ++t) {
      obs = (*p)->Step(policy.MeanAction(obs), unused).observation;
      if (result.first_upright_seconds < 0 &&
          AngleFromUpright(obs(0)) <= options.upright_radius) {
        result.first_upright_seconds = (t + 1) * Pendulum::kDt;
      }
    }
    result.final_angle_from_upright = AngleFromUpright(obs(0));
    result.swings_up = result.final_angle_from_upright <= options.upright_radius;
  }
  return result;
}

}  // namespace reps
