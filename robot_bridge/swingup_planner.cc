#include "robot_bridge/swingup_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "absl/strings/str_cat.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"

namespace reps {

namespace {

absl::Status CheckOptions(const SwingUpPlannerOptions& o, const RobotEnvironmentOptions& env) {
  if (o.iterations < 1 || o.population < 2 || o.elites < 1 || o.elites > o.population ||
      !(o.initial_std > 0.0) || !(o.min_std >= 0.0) || !(o.radius > 0.0) ||
      o.last_steps < 1 || o.last_steps > env.steps_per_rollout || o.timing_draws < 1 ||
      o.timing_draws > 100) {
    return absl::InvalidArgumentError(absl::StrCat(
        "swing-up planner: iterations ", o.iterations, ", population ", o.population,
        ", elites ", o.elites, ", initial_std ", o.initial_std, ", min_std ", o.min_std,
        ", radius ", o.radius, ", last_steps ", o.last_steps, ", timing_draws ", o.timing_draws,
        ": need iterations >= 1, 1 <= elites <= population (>= 2), stds > 0 (min >= 0), "
        "radius > 0, 1 <= last_steps <= steps_per_rollout, 1 <= timing_draws <= 100"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<RobotEnvironment>> PlanningEnvironment(
    RobotEnvironmentOptions env_options, double start_angle) {
  env_options.observation = ObservationKind::kJoints;
  env_options.start_angles = {start_angle};
  return RobotEnvironment::Create(env_options);
}

// One open-loop roll-out of `u` under the frame timing of Rng(timing_seed).
SwingUpPlan Replay(RobotEnvironment& env, const std::vector<double>& u, uint64_t timing_seed,
                   const SwingUpPlannerOptions& o) {
  const int steps = static_cast<int>(u.size());
  Rng rng(timing_seed);
  env.Reset(rng);
  const int64_t faults = env.fault_count();
  SwingUpPlan p;
  p.increments = u;
  p.closest = std::numeric_limits<double>::infinity();
  double reward = 0.0;
  Eigen::VectorXd a(1);
  for (int t = 0; t < steps; ++t) {
    a(0) = u[t];
    const StepResult r = env.Step(a, rng);
    const double theta = r.observation(0);
    reward += r.reward;
    p.closest = std::min(p.closest, std::abs(theta));
    if (t >= steps - o.last_steps && std::abs(theta) < o.radius) ++p.upright_tail;
  }
  p.faulted = env.fault_count() > faults;
  p.score = reward + 2.0 * p.upright_tail - (p.faulted ? 100.0 : 0.0);
  p.upright_draws = p.ends_upright(o.last_steps) ? 1 : 0;
  return p;
}

}  // namespace

absl::StatusOr<SwingUpPlan> PlanSwingUp(RobotEnvironmentOptions env_options, double start_angle,
                                        uint64_t timing_seed,
                                        const SwingUpPlannerOptions& options) {
  const SwingUpPlannerOptions& o = options;
  RETURN_IF_ERROR(CheckOptions(o, env_options));
  ASSIGN_OR_RETURN(std::unique_ptr<RobotEnvironment> env,
                   PlanningEnvironment(env_options, start_angle));
  const int steps = env_options.steps_per_rollout;
  const double bound = env_options.max_increment;

  // The first draw's roll-out, with the mean score and the faults and upright count of all.
  auto evaluate = [&](const std::vector<double>& u) {
    SwingUpPlan p = Replay(*env, u, timing_seed, o);
    for (int j = 1; j < o.timing_draws; ++j) {
      const SwingUpPlan other = Replay(*env, u, timing_seed + j, o);
      p.score += other.score;
      p.faulted = p.faulted || other.faulted;
      p.upright_draws += other.upright_draws;
    }
    p.score /= o.timing_draws;
    return p;
  };

  SwingUpPlan plan;
  Rng search(o.seed);
  std::vector<double> mean(steps, 0.0), stddev(steps, o.initial_std);
  plan = evaluate(mean);
  std::vector<SwingUpPlan> population(o.population);
  for (int it = 0; it < o.iterations; ++it) {
    for (int i = 0; i < o.population; ++i) {
      std::vector<double> u(steps);
      for (int t = 0; t < steps; ++t) {
        u[t] = std::clamp(mean[t] + stddev[t] * search.Normal(), -bound, bound);
      }
      if (i == 0) u = plan.increments;  // keep the best so far in the race
      population[i] = evaluate(u);
      if (population[i].score > plan.score) plan = population[i];
    }
    std::sort(population.begin(), population.end(),
              [](const SwingUpPlan& a, const SwingUpPlan& b) { return a.score > b.score; });
    for (int t = 0; t < steps; ++t) {
      double m = 0.0, v = 0.0;
      for (int i = 0; i < o.elites; ++i) m += population[i].increments[t];
      m /= o.elites;
      for (int i = 0; i < o.elites; ++i) {
        v += (population[i].increments[t] - m) * (population[i].increments[t] - m);
      }
      mean[t] = m;
      stddev[t] = std::max(o.min_std, std::sqrt(v / o.elites));
    }
  }
  RETURN_IF_ERROR(env->status());
  return plan;
}

absl::StatusOr<int> CountUprightReplays(RobotEnvironmentOptions env_options, double start_angle,
                                        const std::vector<double>& increments,
                                        const std::vector<uint64_t>& timing_seeds,
                                        const SwingUpPlannerOptions& options) {
  RETURN_IF_ERROR(CheckOptions(options, env_options));
  if (static_cast<int>(increments.size()) != env_options.steps_per_rollout) {
    return absl::InvalidArgumentError(absl::StrCat(
        "swing-up replay: increments has ", increments.size(), " steps, the roll-out ",
        env_options.steps_per_rollout));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<RobotEnvironment> env,
                   PlanningEnvironment(env_options, start_angle));
  int upright = 0;
  for (const uint64_t seed : timing_seeds) {
    upright += Replay(*env, increments, seed, options).upright_draws;
  }
  RETURN_IF_ERROR(env->status());
  return upright;
}

}  // namespace reps
