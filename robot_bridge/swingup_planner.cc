#include "robot_bridge/swingup_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"

namespace reps {

absl::StatusOr<SwingUpPlan> PlanSwingUp(RobotEnvironmentOptions env_options, double start_angle,
                                        uint64_t timing_seed,
                                        const SwingUpPlannerOptions& options) {
  const SwingUpPlannerOptions& o = options;
  if (o.iterations < 1 || o.population < 2 || o.elites < 1 || o.elites > o.population ||
      !(o.initial_std > 0.0) || !(o.min_std >= 0.0) || !(o.radius > 0.0) ||
      o.last_steps < 1 || o.last_steps > env_options.steps_per_rollout) {
    return absl::InvalidArgumentError(absl::StrCat(
        "swing-up planner: iterations ", o.iterations, ", population ", o.population,
        ", elites ", o.elites, ", initial_std ", o.initial_std, ", min_std ", o.min_std,
        ", radius ", o.radius, ", last_steps ", o.last_steps,
        ": need iterations >= 1, 1 <= elites <= population (>= 2), stds > 0 (min >= 0), "
        "radius > 0, 1 <= last_steps <= steps_per_rollout"));
  }
  env_options.observation = ObservationKind::kJoints;
  env_options.start_angles = {start_angle};
  ASSIGN_OR_RETURN(std::unique_ptr<RobotEnvironment> env, RobotEnvironment::Create(env_options));
  const int steps = env_options.steps_per_rollout;
  const double bound = env_options.max_increment;

  SwingUpPlan plan;
  auto evaluate = [&](const std::vector<double>& u) {
    Rng rng(timing_seed);  // the same start and frame timing for every plan
    env->Reset(rng);
    const int64_t faults = env->fault_count();
    SwingUpPlan p;
    p.increments = u;
    p.closest = std::numeric_limits<double>::infinity();
    double reward = 0.0;
    Eigen::VectorXd a(1);
    for (int t = 0; t < steps; ++t) {
      a(0) = u[t];
      const StepResult r = env->Step(a, rng);
      const double theta = r.observation(0);
      reward += r.reward;
      p.closest = std::min(p.closest, std::abs(theta));
      if (t >= steps - o.last_steps && std::abs(theta) < o.radius) ++p.upright_tail;
    }
    p.faulted = env->fault_count() > faults;
    p.score = reward + 2.0 * p.upright_tail - (p.faulted ? 100.0 : 0.0);
    return p;
  };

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

}  // namespace reps
