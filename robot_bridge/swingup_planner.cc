#include "robot_bridge/swingup_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/runtime/rng.h"
#include "client/runtime/status_macros.h"

namespace reps {

namespace {

// The checks both searches share (the cross-entropy settings, the upright criterion and the
// timing draws, at most max_draws), plus `extra_ok` with its fields and needs; InvalidArgument
// prefixed by `what` naming every value otherwise.
template <typename Options>
absl::Status CheckSearchOptions(const Options& o, const RobotEnvironmentOptions& env,
                                const char* what, int max_draws, bool extra_ok,
                                const std::string& extra_fields,
                                const std::string& extra_needs) {
  if (o.iterations < 1 || o.population < 2 || o.elites < 1 || o.elites > o.population ||
      !(o.initial_std > 0.0) || !(o.min_std >= 0.0) || !(o.radius > 0.0) ||
      o.last_steps < 1 || o.last_steps > env.steps_per_rollout || o.timing_draws < 1 ||
      o.timing_draws > max_draws || !extra_ok) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": iterations ", o.iterations, ", population ", o.population,
        ", elites ", o.elites, ", initial_std ", o.initial_std, ", min_std ", o.min_std,
        ", radius ", o.radius, ", last_steps ", o.last_steps, ", timing_draws ", o.timing_draws,
        extra_fields,
        ": need iterations >= 1, 1 <= elites <= population (>= 2), stds > 0 (min >= 0), "
        "radius > 0, 1 <= last_steps <= steps_per_rollout, 1 <= timing_draws <= ", max_draws,
        extra_needs));
  }
  return absl::OkStatus();
}

absl::Status CheckOptions(const SwingUpPlannerOptions& o, const RobotEnvironmentOptions& env) {
  return CheckSearchOptions(o, env, "swing-up planner", 100, true, "", "");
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
  return CheckSearchOptions(
      o, env, "feedback swing-up planner", 1000,
      o.num_features >= 1 && o.bandwidths.size() == 3,
      absl::StrCat(", num_features ", o.num_features, ", ", o.bandwidths.size(), " bandwidths"),
      ", num_features >= 1, 3 bandwidths (theta, theta_dot, previous torque)");
}

// The cross-entropy method both searches use: a diagonal Gaussian over `dim` parameters (mean
// 0 and sd initial_std at first) and `population` draws per round, each parameter clamped to
// +-clamp. The `elites` best of a round refit the mean and the sd (at least min_std). Slot 0 of
// every round holds the best so far, not evaluated again (every evaluation is deterministic).
// evaluate(params) returns a Candidate with a `score`; the best params and candidate come back.
struct CemSettings {
  int iterations = 1;
  int population = 2;
  int elites = 1;
  double initial_std = 1.0;
  double min_std = 0.0;
  double clamp = std::numeric_limits<double>::infinity();
};

template <typename Candidate>
struct CemEntry {
  std::vector<double> params;
  Candidate candidate;
};

template <typename Candidate, typename Evaluate>
CemEntry<Candidate> CrossEntropySearch(int dim, const CemSettings& s, Rng& search,
                                       const Evaluate& evaluate) {
  CemEntry<Candidate> best{std::vector<double>(dim, 0.0), {}};
  best.candidate = evaluate(best.params);
  std::vector<double> mean(dim, 0.0), stddev(dim, s.initial_std);
  std::vector<CemEntry<Candidate>> population(s.population);
  for (int it = 0; it < s.iterations; ++it) {
    for (int i = 0; i < s.population; ++i) {
      CemEntry<Candidate>& e = population[i];
      if (i == 0) {
        e = best;  // the best so far stays in the race
      } else {
        e.params.resize(dim);
        for (int d = 0; d < dim; ++d) {
          e.params[d] = std::clamp(mean[d] + stddev[d] * search.Normal(), -s.clamp, s.clamp);
        }
        e.candidate = evaluate(e.params);
      }
      if (e.candidate.score > best.candidate.score) best = e;
    }
    std::sort(population.begin(), population.end(),
              [](const CemEntry<Candidate>& a, const CemEntry<Candidate>& b) {
                return a.candidate.score > b.candidate.score;
              });
    for (int d = 0; d < dim; ++d) {
      double m = 0.0, v = 0.0;
      for (int i = 0; i < s.elites; ++i) m += population[i].params[d];
      m /= s.elites;
      for (int i = 0; i < s.elites; ++i) {
        v += (population[i].params[d] - m) * (population[i].params[d] - m);
      }
      mean[d] = m;
      stddev[d] = std::max(s.min_std, std::sqrt(v / s.elites));
    }
  }
  return best;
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

// How a feedback did over its roll-outs (the search's objective and counts).
struct FeedbackScore {
  double score = 0.0;  // mean over the roll-outs
  int rollouts = 0;
  int upright = 0;
  int faulted = 0;
};

double Increment(const FeatureMap& features, const Eigen::VectorXd& weights,
                 const Eigen::VectorXd& s, double bound) {
  return std::clamp(features.Features(s).dot(weights), -bound, bound);
}

// The feedback (features, weights) from every start under the timings seeds(k) of start k.
template <typename Seeds>
FeedbackScore RunFeedback(std::vector<std::unique_ptr<RobotEnvironment>>& envs, int steps,
                          double bound, const FeedbackPlannerOptions& o, const Seeds& seeds,
                          const FeatureMap& features, const Eigen::VectorXd& weights) {
  double total = 0.0;
  FeedbackScore out;
  auto controller = [&](const Eigen::VectorXd& s, int) {
    return Increment(features, weights, s, bound);
  };
  for (std::size_t k = 0; k < envs.size(); ++k) {
    for (const uint64_t seed : seeds(k)) {
      const SwingUpPlan r = Rollout(*envs[k], steps, controller, seed, o.radius, o.last_steps);
      total += r.score;
      ++out.rollouts;
      out.upright += r.upright_draws;
      out.faulted += r.faulted;
    }
  }
  out.score = total / std::max(out.rollouts, 1);
  return out;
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

  CemSettings cem{o.iterations, o.population, o.elites, o.initial_std, o.min_std, bound};
  Rng search(o.seed);
  const SwingUpPlan plan = CrossEntropySearch<SwingUpPlan>(steps, cem, search, evaluate).candidate;
  RETURN_IF_ERROR(env->status());
  return plan;
}

double FeedbackIncrement(const FeedbackPlan& plan, const Eigen::VectorXd& s, double bound) {
  return Increment(plan.features, plan.weights, s, bound);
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
  auto evaluate = [&](const std::vector<double>& params) {
    const Eigen::VectorXd weights = Eigen::Map<const Eigen::VectorXd>(
        params.data(), static_cast<Eigen::Index>(params.size()));
    return RunFeedback(envs, steps, bound, o, seeds, plan.features, weights);
  };
  CemSettings cem{o.iterations, o.population, o.elites, o.initial_std, o.min_std};
  Rng search(o.seed + 1);
  const CemEntry<FeedbackScore> best =
      CrossEntropySearch<FeedbackScore>(o.num_features, cem, search, evaluate);
  plan.weights = Eigen::Map<const Eigen::VectorXd>(
      best.params.data(), static_cast<Eigen::Index>(best.params.size()));
  plan.score = best.candidate.score;
  plan.rollouts = best.candidate.rollouts;
  plan.upright = best.candidate.upright;
  plan.faulted = best.candidate.faulted;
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
  const FeedbackScore run =
      RunFeedback(envs, env_options.steps_per_rollout, env_options.max_increment, options,
                  [&](std::size_t) { return timing_seeds; }, plan.features, plan.weights);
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
