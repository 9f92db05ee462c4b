#include "sim/experiment_plots.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/plot/heat_map.h"
#include "client/plot/line_plot.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/status_macros.h"
#include "sim/pendulum.h"
#include "sim/puddle_world.h"

namespace reps {

absl::StatusOr<CurveSummary> SummarizeCurve(const std::vector<IterationRecord>& records,
                                            const std::string& label) {
  if (records.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("curve '", label, "': no records"));
  }
  std::map<int, std::vector<const IterationRecord*>> by_iteration;
  for (const IterationRecord& r : records) by_iteration[r.iteration].push_back(&r);
  CurveSummary c;
  c.label = label;
  for (const auto& [iteration, rows] : by_iteration) {
    const double n = static_cast<double>(rows.size());
    double mean = 0.0, rollouts = 0.0;
    for (const IterationRecord* r : rows) {
      mean += r->eval_mean_reward;
      rollouts += r->rollouts;
    }
    mean /= n;
    double ss = 0.0;
    for (const IterationRecord* r : rows)
      ss += (r->eval_mean_reward - mean) * (r->eval_mean_reward - mean);
    const double se = rows.size() > 1 ? std::sqrt(ss / (n - 1.0)) / std::sqrt(n) : 0.0;
    c.iterations.push_back(iteration);
    c.rollouts.push_back(rollouts / n);
    c.mean.push_back(mean);
    c.two_se.push_back(2.0 * se);
    c.trials.push_back(static_cast<int>(rows.size()));
  }
  return c;
}

absl::Status WriteLearningCurvePlot(const std::vector<CurveSummary>& curves,
                                    const CurvePlotOptions& options, const std::string& path) {
  if (curves.empty()) return absl::InvalidArgumentError("learning-curve plot: no curves");
  plot::LinePlotOptions o;
  o.width = options.width;
  o.height = options.height;
  o.title = options.title;
  o.x.label = options.x == CurveAxis::kRollouts ? "roll-outs" : "iteration";
  o.x.integer_ticks = true;
  o.y.label = "mean reward per step (+- 2 s.e.)";
  o.y.min = options.y_min;
  o.y.max = options.y_max;
  plot::LinePlot plot(o);
  for (const CurveSummary& c : curves) {
    plot::Series s;
    s.label = c.label;
    for (size_t i = 0; i < c.mean.size(); ++i) {
      s.x.push_back(options.x == CurveAxis::kRollouts ? c.rollouts[i] : c.iterations[i]);
    }
    s.y = c.mean;
    s.band = c.two_se;
    RETURN_IF_ERROR(plot.AddSeries(std::move(s)));
  }
  return plot.WritePng(path);
}

absl::StatusOr<PendulumPolicyPlotSummary> WritePendulumPolicyPlot(
    const Policy& policy, const PendulumPolicyPlotOptions& options, const std::string& path) {
  if (policy.state_dim() != 2 || policy.action_dim() != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("pendulum policy plot needs a policy with state_dim 2 and action_dim 1, got ",
                     policy.state_dim(), " and ", policy.action_dim()));
  }
  if (options.theta_cells < 2 || options.velocity_cells < 2 || options.trajectories < 0 ||
      options.steps < 1 || !(options.max_velocity > 0) || options.upright_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "pendulum policy plot options: theta_cells ", options.theta_cells, ", velocity_cells ",
        options.velocity_cells, ", trajectories ", options.trajectories, ", steps ", options.steps,
        ", max_velocity ", options.max_velocity, ", upright_steps ", options.upright_steps,
        " (need >= 2, >= 2, >= 0, >= 1, > 0, >= 1)"));
  }
  const double lo = -M_PI / 2, hi = 3 * M_PI / 2, v = options.max_velocity;
  const ActionBounds& bounds = policy.bounds();
  Eigen::MatrixXd states(options.theta_cells * options.velocity_cells, 2);
  for (int i = 0; i < options.velocity_cells; ++i) {
    for (int j = 0; j < options.theta_cells; ++j) {
      states.row(i * options.theta_cells + j) << lo + (j + 0.5) * (hi - lo) / options.theta_cells,
          -v + (i + 0.5) * 2 * v / options.velocity_cells;
    }
  }
  Eigen::VectorXd means(states.rows());
  if (const auto* g = dynamic_cast<const GaussianPolicy*>(&policy)) {
    means = g->MeanBatch(states).col(0);  // the batch path: one matrix product
  } else {
    for (Eigen::Index r = 0; r < states.rows(); ++r)
      means(r) = policy.MeanAction(states.row(r).transpose())(0);
  }
  Eigen::MatrixXd grid(options.velocity_cells, options.theta_cells);
  for (int i = 0; i < options.velocity_cells; ++i) {
    for (int j = 0; j < options.theta_cells; ++j) {
      grid(i, j) = std::clamp(means(i * options.theta_cells + j), bounds.low(0), bounds.high(0));
    }
  }

  PendulumOptions po;
  po.control_noise_variance = 0.0;
  ASSIGN_OR_RETURN(std::unique_ptr<Pendulum> pendulum, Pendulum::Create(po));
  Rng unused(0);
  PendulumPolicyPlotSummary summary;
  summary.trajectories = options.trajectories;
  for (int k = 0; k < options.trajectories; ++k) {
    pendulum->SetState(WrapPendulumAngle(2 * M_PI * k / options.trajectories), 0.0);
    Eigen::MatrixXd trajectory(options.steps + 1, 2);
    trajectory.row(0) << pendulum->theta(), pendulum->theta_dot();
    for (int t = 1; t <= options.steps; ++t) {
      const Eigen::VectorXd s = pendulum->state();
      pendulum->Step(policy.MeanAction(s), unused);
      trajectory.row(t) << pendulum->theta(), pendulum->theta_dot();
    }
    const int last = std::min(options.upright_steps, options.steps + 1);
    if ((trajectory.col(0).tail(last).array().abs() < options.upright_tolerance).all()) {
      ++summary.reached_upright;
    }
    summary.paths.push_back(std::move(trajectory));
  }

  plot::HeatMapOptions ho;
  ho.width = options.width;
  ho.height = options.height;
  ho.title = absl::StrCat(options.title, ": ", summary.reached_upright, " of ",
                          summary.trajectories, " trajectories end upright");
  ho.x.label = "theta (rad, 0 = upright)";
  ho.x.ticks = {-M_PI / 2, 0, M_PI / 2, M_PI, 3 * M_PI / 2};
  ho.x.tick_labels = {"-pi/2", "0", "pi/2", "pi", "3pi/2"};
  ho.y.label = "dtheta/dt (rad/s)";
  ho.colorbar_label = "mean torque (Nm)";
  ho.colormap = plot::ColorMap::kDiverging;
  ho.value_min = bounds.low(0);
  ho.value_max = bounds.high(0);
  plot::HeatMap map(ho);
  RETURN_IF_ERROR(map.SetValues(grid, lo, hi, -v, v));
  for (const Eigen::MatrixXd& p : summary.paths) {
    plot::Path overlay;
    overlay.x.assign(p.col(0).data(), p.col(0).data() + p.rows());
    overlay.y.assign(p.col(1).data(), p.col(1).data() + p.rows());
    overlay.break_jump = M_PI;  // theta wrapping from 3pi/2 to -pi/2 is not a segment
    overlay.color = cv::Scalar(0, 0, 0);
    overlay.thickness = 1;
    RETURN_IF_ERROR(map.AddPath(std::move(overlay)));
  }
  RETURN_IF_ERROR(map.WritePng(path));
  return summary;
}

absl::StatusOr<PuddlePolicyPlotSummary> WritePuddlePolicyPlot(
    const Policy& policy, const PuddleWorldOptions& world, const PuddlePolicyPlotOptions& options,
    const std::string& path) {
  if (options.reward_cells < 2 || options.arrow_cells < 1 || options.starts_per_side < 1 ||
      options.steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "puddle policy plot options: reward_cells ", options.reward_cells, ", arrow_cells ",
        options.arrow_cells, ", starts_per_side ", options.starts_per_side, ", steps ",
        options.steps, " (need >= 2, >= 1, >= 1, >= 1)"));
  }
  PuddleWorldOptions quiet = world;
  quiet.noise_std = 0.0;  // the figure shows what the mean policy itself does
  ASSIGN_OR_RETURN(std::unique_ptr<PuddleWorld> env, PuddleWorld::Create(quiet));
  if (policy.state_dim() != env->observation_dim() || policy.action_dim() != 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "puddle policy plot needs a policy with state_dim ", env->observation_dim(),
        " (the world's image) and action_dim 2, got ", policy.state_dim(), " and ",
        policy.action_dim()));
  }
  const ActionBounds& bounds = policy.bounds();
  auto clipped_mean = [&](const Eigen::Vector2d& position) {
    Eigen::VectorXd a = policy.MeanAction(env->Render(position));
    for (int d = 0; d < 2; ++d) a(d) = std::clamp(a(d), bounds.low(d), bounds.high(d));
    return Eigen::Vector2d(a(0), a(1));
  };

  PuddlePolicyPlotSummary summary;
  const int na = options.arrow_cells;
  summary.arrow_positions.resize(na * na, 2);
  summary.arrow_means.resize(na * na, 2);
  for (int i = 0; i < na; ++i) {
    for (int j = 0; j < na; ++j) {
      const Eigen::Vector2d p((j + 0.5) / na, (i + 0.5) / na);
      summary.arrow_positions.row(i * na + j) = p.transpose();
      summary.arrow_means.row(i * na + j) = clipped_mean(p).transpose();
    }
  }
  Rng unused(0);
  const int ns = options.starts_per_side;
  for (int i = 0; i < ns; ++i) {
    for (int j = 0; j < ns; ++j) {
      const Eigen::Vector2d start((j + 0.5) / ns, (i + 0.5) / ns);
      if (PuddleWorld::InGoal(start)) continue;
      env->SetPosition(start);
      Eigen::MatrixXd trajectory(options.steps + 1, 2);
      trajectory.row(0) = env->position().transpose();
      for (int t = 1; t <= options.steps; ++t) {
        const Eigen::Vector2d a = clipped_mean(env->position());
        env->Step(Eigen::VectorXd(a), unused);
        trajectory.row(t) = env->position().transpose();
      }
      ++summary.trajectories;
      if (PuddleWorld::InGoal(env->position())) ++summary.reached_goal;
      summary.paths.push_back(std::move(trajectory));
    }
  }

  const int nr = options.reward_cells;
  Eigen::MatrixXd reward(nr, nr);
  for (int i = 0; i < nr; ++i) {
    for (int j = 0; j < nr; ++j) {
      reward(i, j) = PuddleWorld::Reward(Eigen::Vector2d((j + 0.5) / nr, (i + 0.5) / nr));
    }
  }
  plot::HeatMapOptions ho;
  ho.width = options.width;
  ho.height = options.height;
  ho.title = absl::StrCat(options.title, ": ", summary.reached_goal, " of ", summary.trajectories,
                          " trajectories end in the goal");
  ho.x.label = "x";
  ho.y.label = "y";
  ho.colorbar_label = "reward per step";
  ho.colormap = plot::ColorMap::kViridis;
  ho.value_min = -50.0;  // -10 and a puddle core's -40; where the two overlap it is clamped
  ho.value_max = 0.0;
  plot::HeatMap map(ho);
  RETURN_IF_ERROR(map.SetValues(reward, 0.0, 1.0, 0.0, 1.0));
  // Arrows: half a cell long for a full move in one axis, with a head.
  const double scale = 0.45 / na;
  for (int r = 0; r < summary.arrow_positions.rows(); ++r) {
    const Eigen::Vector2d tail = summary.arrow_positions.row(r).transpose();
    const Eigen::Vector2d move = scale * summary.arrow_means.row(r).transpose();
    const Eigen::Vector2d tip = tail + move;
    plot::Path arrow;
    arrow.x = {tail(0), tip(0)};
    arrow.y = {tail(1), tip(1)};
    if (move.norm() > 1e-3 / na) {
      const Eigen::Vector2d back = -0.35 * move, side(-0.2 * move(1), 0.2 * move(0));
      const Eigen::Vector2d left = tip + back + side, right = tip + back - side;
      arrow.x.insert(arrow.x.end(), {left(0), tip(0), right(0)});
      arrow.y.insert(arrow.y.end(), {left(1), tip(1), right(1)});
    }
    arrow.color = cv::Scalar(0, 0, 0);
    arrow.thickness = 1;
    arrow.mark_start = false;
    RETURN_IF_ERROR(map.AddPath(std::move(arrow)));
  }
  for (const Eigen::MatrixXd& p : summary.paths) {
    plot::Path overlay;
    overlay.x.assign(p.col(0).data(), p.col(0).data() + p.rows());
    overlay.y.assign(p.col(1).data(), p.col(1).data() + p.rows());
    overlay.color = cv::Scalar(255, 255, 255);
    overlay.thickness = 2;
    RETURN_IF_ERROR(map.AddPath(std::move(overlay)));
  }
  RETURN_IF_ERROR(map.WritePng(path));
  return summary;
}

absl::StatusOr<ReachingPolicyPlotSummary> WriteReachingPolicyPlot(
    const Policy& policy, const ReachingOptions& task, const ReachingPolicyPlotOptions& options,
    const std::string& path) {
  if (options.steps < 2 || options.rollouts < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("reaching policy plot options: steps ", options.steps, ", rollouts ",
                     options.rollouts, " (need >= 2 each)"));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<Reaching> env, Reaching::Create(task));
  if (policy.state_dim() != 4 || policy.action_dim() != 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "reaching policy plot needs a policy with state_dim 4 and action_dim 2, got ",
        policy.state_dim(), " and ", policy.action_dim()));
  }
  auto distance = [&] {
    const Eigen::VectorXd s = env->state();
    return (Reaching::EndEffector(s(0), s(1)) - Reaching::Target()).norm();
  };
  // One roll-out of `steps` steps, with the policy's draws (`sample`) or its clipped mean:
  // distances, and the policy's sd at each visited state.
  auto run = [&](const Policy& p, bool sample, Rng& rng, std::vector<double>* sds) {
    env->Reset(rng);
    std::vector<double> d{distance()};
    for (int t = 0; t < options.steps; ++t) {
      const ActionSample a = p.Sample(env->state(), rng);
      if (sds != nullptr) sds->push_back(a.stddev);
      env->Step(sample ? a.action : p.MeanAction(env->state()), rng);
      d.push_back(distance());
    }
    return d;
  };
  auto last_half = [&](const std::vector<double>& d) {
    double sum = 0;
    int n = 0;
    for (std::size_t t = d.size() / 2; t < d.size(); ++t, ++n) sum += d[t];
    return sum / n;
  };
  // Mean and 2 s.e. per step over `rollouts` noisy roll-outs.
  auto noisy = [&](const Policy& p, std::vector<double>* band) {
    Rng rng(options.seed);
    std::vector<std::vector<double>> all;
    for (int r = 0; r < options.rollouts; ++r) all.push_back(run(p, true, rng, nullptr));
    std::vector<double> mean(options.steps + 1, 0.0);
    band->assign(options.steps + 1, 0.0);
    for (int t = 0; t <= options.steps; ++t) {
      for (const auto& d : all) mean[t] += d[t] / options.rollouts;
      double ss = 0;
      for (const auto& d : all) ss += (d[t] - mean[t]) * (d[t] - mean[t]);
      (*band)[t] = 2.0 * std::sqrt(ss / (options.rollouts - 1) / options.rollouts);
    }
    return mean;
  };

  ReachingPolicyPlotSummary out;
  Rng unused(0);
  std::vector<double> sds;
  out.mean_policy = run(policy, false, unused, &sds);
  for (double sd : sds) out.noise_std += sd / sds.size();
  const ReachingReferencePolicy reference(task.dt);
  const ReachingReferencePolicy noisy_reference(task.dt, out.noise_std);
  out.reference = run(reference, false, unused, nullptr);
  std::vector<double> stochastic_band, noisy_reference_band;
  out.stochastic = noisy(policy, &stochastic_band);
  out.noisy_reference = noisy(noisy_reference, &noisy_reference_band);
  out.mean_policy_last_half = last_half(out.mean_policy);
  out.stochastic_last_half = last_half(out.stochastic);
  out.reference_last_half = last_half(out.reference);
  out.noisy_reference_last_half = last_half(out.noisy_reference);

  plot::LinePlotOptions lo;
  lo.width = options.width;
  lo.height = options.height;
  lo.title = options.title;
  lo.x.label = absl::StrCat("step (", task.dt, " s), from the stretched-out start, no resets");
  lo.y.label = "end-effector distance to x_des";
  plot::LinePlot lp(lo);
  std::vector<double> steps(options.steps + 1);
  for (int t = 0; t <= options.steps; ++t) steps[t] = t;
  auto add = [&](const std::string& label, const std::vector<double>& y,
                 const std::vector<double>& band) {
    plot::Series s;
    s.label = label;
    s.x = steps;
    s.y = y;
    s.band = band;
    return lp.AddSeries(std::move(s));
  };
  const std::string sd = absl::StrFormat("%.3g", out.noise_std);
  RETURN_IF_ERROR(add(absl::StrFormat("learned policy, mean action (last half %.3f)",
                                      out.mean_policy_last_half),
                      out.mean_policy, {}));
  RETURN_IF_ERROR(add(absl::StrFormat("learned policy, with its noise (sd %s; %.3f)", sd,
                                      out.stochastic_last_half),
                      out.stochastic, stochastic_band));
  RETURN_IF_ERROR(add(absl::StrFormat("reference controller (%.3f)", out.reference_last_half),
                      out.reference, {}));
  RETURN_IF_ERROR(add(absl::StrFormat("reference + noise sd %s (%.3f)", sd,
                                      out.noisy_reference_last_half),
                      out.noisy_reference, noisy_reference_band));
  RETURN_IF_ERROR(lp.WritePng(path));
  return out;
}

}  // namespace reps
