#include "robot_bridge/swingup_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <utility>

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

// One roll-out of `steps` steps in which controller(observation, t) gives the increment, under
// the frame timing of Rng(timing_seed); increments records what it gave.
template <typename Controller>
SwingUpPlan Rollout(RobotEnvironment& env, int steps, const Controller& controller,
                    uint64_t timing_seed, double radius, int last_steps) {
  Rng rng(timing_seed);
  Eigen::VectorXd obs = env.Reset(rng);
  const int64_t faults = env.fault_count();
  SwingUpPlan p;
  p.increments.reserve(steps);
  p.closest = std::numeric_limits<double>::infinity();
  double reward = 0.0;
  Eigen::VectorXd a(1);
  for (int t = 0; t < steps; ++t) {
    a(0) = controller(obs, t);
    p.increments.push_back(a(0));
    const StepResult r = env.Step(a, rng);
    obs = r.observation;
    const double theta = r.observation(0);
    reward += r.reward;
    p.closest = std::min(p.closest, std::abs(theta));
    if (t >= steps - last_steps && std::abs(theta) < radius) ++p.upright_tail;
  }
  p.faulted = env.fault_count() > faults;
  p.score = reward + 2.0 * p.upright_tail - (p.faulted ? 100.0 : 0.0);
  p.upright_draws = p.ends_upright(last_steps) ? 1 : 0;
  return p;
}

// One open-loop roll-out of `u` under the frame timing of Rng(timing_seed).
SwingUpPlan Replay(RobotEnvironment& env, const std::vector<double>& u, uint64_t timing_seed,
                   const SwingUpPlannerOptions& o) {
  return Rollout(
      env, static_cast<int>(u.size()), [&u](const Eigen::VectorXd&, int t) { return u[t]; },
      timing_seed, o.radius, o.last_steps);
}

absl::Status CheckFeedbackOptions(const FeedbackPlannerOptions& o,
                                  const RobotEnvironmentOptions& env) {
  if (o.iterations < 1 || o.population < 2 || o.elites < 1 || o.elites > o.population ||
      !(o.initial_std > 0.0) || !(o.min_std >= 0.0) || !(o.radius > 0.0) ||
      o.last_steps < 1 || o.last_steps > env.steps_per_rollout || o.timing_draws < 1 ||
      o.timing_draws > 1000 || o.num_features < 1 || o.bandwidths.size() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "feedback swing-up planner: iterations ", o.iterations, ", population ", o.population,
        ", elites ", o.elites, ", initial_std ", o.initial_std, ", min_std ", o.min_std,
        ", radius ", o.radius, ", last_steps ", o.last_steps, ", timing_draws ", o.timing_draws,
        ", num_features ", o.num_features, ", ", o.bandwidths.size(), " bandwidths",
        ": need iterations >= 1, 1 <= elites <= population (>= 2), stds > 0 (min >= 0), "
        "radius > 0, 1 <= last_steps <= steps_per_rollout, 1 <= timing_draws <= 1000, "
        "num_features >= 1, 3 bandwidths (theta, theta_dot, previous torque)"));
  }
  return absl::OkStatus();
}

// One joint-observation environment per start angle of `env_options`.
absl::StatusOr<std::vector<std::unique_ptr<RobotEnvironment>>> StartEnvironments(
    const RobotEnvironmentOptions& env_options) {
  std::vector<std::unique_ptr<RobotEnvironment>> envs;
  for (const double start : env_options.start_angles) {
    ASSIGN_OR_RETURN(std::unique_ptr<RobotEnvironment> env,
                     PlanningEnvironment(env_options, start));
    envs.push_back(std::move(env));
  }
  return envs;
}

// The plan's feedback from every start under the timings seeds(k) of start k: sums of the
// roll-outs' scores, upright endings and faults in `out` (score is the mean).
template <typename Seeds>
void RunFeedback(std::vector<std::unique_ptr<RobotEnvironment>>& envs, int steps,
                 double bound, const FeedbackPlannerOptions& o, const Seeds& seeds,
                 FeedbackPlan* out) {
  double total = 0.0;
  out->rollouts = out->upright = out->faulted = 0;
  auto controller = [&](const Eigen::VectorXd& s, int) {
    return FeedbackIncrement(*out, s, bound);
  };
  for (std::size_t k = 0; k < envs.size(); ++k) {
    for (const uint64_t seed : seeds(k)) {
      const SwingUpPlan r = Rollout(*envs[k], steps, controller, seed, o.radius, o.last_steps);
      total += r.score;
      ++out->rollouts;
      out->upright += r.upright_draws;
      out->faulted += r.faulted;
    }
  }
  out->score = total / std::max(out->rollouts, 1);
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

double FeedbackIncrement(const FeedbackPlan& plan, const Eigen::VectorXd& s, double bound) {
  return std::clamp(plan.features.Features(s).dot(plan.weights), -bound, bound);
}

absl::StatusOr<FeedbackPlan> PlanFeedbackSwingUp(RobotEnvironmentOptions env_options,
                                                 uint64_t timing_seed,
                                                 const FeedbackPlannerOptions& options) {
  const FeedbackPlannerOptions& o = options;
  RETURN_IF_ERROR(CheckFeedbackOptions(o, env_options));
  ASSIGN_OR_RETURN(std::vector<std::unique_ptr<RobotEnvironment>> envs,
                   StartEnvironments(env_options));
  FeedbackPlan plan;
  ASSIGN_OR_RETURN(plan.features,
                   FeatureMap::Create({envs.front()->periodic(), o.bandwidths, o.num_features,
                                       o.seed}));
  const int steps = env_options.steps_per_rollout;
  const double bound = env_options.max_increment;
  auto seeds = [&](std::size_t k) {
    std::vector<uint64_t> out;
    for (int j = 0; j < o.timing_draws; ++j) out.push_back(timing_seed + 1000 * k + j);
    return out;
  };
  const int dim = o.num_features;
  Rng search(o.seed + 1);
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(dim);
  Eigen::VectorXd stddev = Eigen::VectorXd::Constant(dim, o.initial_std);
  plan.weights = mean;
  RunFeedback(envs, steps, bound, o, seeds, &plan);
  std::vector<FeedbackPlan> population(o.population, plan);
  for (int it = 0; it < o.iterations; ++it) {
    for (int i = 0; i < o.population; ++i) {
      FeedbackPlan& c = population[i];
      if (i == 0) {
        c = plan;  // the best so far stays in the race
      } else {
        for (int d = 0; d < dim; ++d) c.weights(d) = mean(d) + stddev(d) * search.Normal();
        RunFeedback(envs, steps, bound, o, seeds, &c);
      }
      if (c.score > plan.score) plan = c;
    }
    std::sort(population.begin(), population.end(),
              [](const FeedbackPlan& a, const FeedbackPlan& b) { return a.score > b.score; });
    for (int d = 0; d < dim; ++d) {
      double m = 0.0, v = 0.0;
      for (int i = 0; i < o.elites; ++i) m += population[i].weights(d);
      m /= o.elites;
      for (int i = 0; i < o.elites; ++i) {
        v += (population[i].weights(d) - m) * (population[i].weights(d) - m);
      }
      mean(d) = m;
      stddev(d) = std::max(o.min_std, std::sqrt(v / o.elites));
    }
  }
  for (const auto& env : envs) RETURN_IF_ERROR(env->status());
  return plan;
}

absl::StatusOr<int> CountUprightFeedback(RobotEnvironmentOptions env_options,
                                         const FeedbackPlan& plan,
                                         const std::vector<uint64_t>& timing_seeds,
                                         const FeedbackPlannerOptions& options) {
  RETURN_IF_ERROR(CheckFeedbackOptions(options, env_options));
  if (plan.weights.size() != plan.features.num_features() || plan.features.input_dim() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "feedback replay: ", plan.weights.size(), " weights for a map of ",
        plan.features.num_features(), " features on ", plan.features.input_dim(),
        " inputs (need 3: the joint state)"));
  }
  ASSIGN_OR_RETURN(std::vector<std::unique_ptr<RobotEnvironment>> envs,
                   StartEnvironments(env_options));
  FeedbackPlan run = plan;
  RunFeedback(envs, env_options.steps_per_rollout, env_options.max_increment, options,
              [&](std::size_t) { return timing_seeds; }, &run);
  for (const auto& env : envs) RETURN_IF_ERROR(env->status());
  return run.upright;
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
