// The figures of reps-experiment, drawn with client/plot: learning curves (mean over trials
// with twice the standard error of the mean, as the paper's Figs. 2, 4, 5), and for the
// pendulum the learned policy's mean over (theta, theta') with trajectories superimposed
// (Fig. 3); for the puddle world the policy's mean move over the square with mean-policy
// trajectories on the reward map. Stateless; thread-safe.
#ifndef REPS_SIM_EXPERIMENT_PLOTS_H_
#define REPS_SIM_EXPERIMENT_PLOTS_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "sim/experiment.h"
#include "sim/puddle_world.h"
#include "sim/reaching.h"

namespace reps {

// A learning curve summarised over trials, one entry per iteration present in the records.
struct CurveSummary {
  std::string label;
  std::vector<int> iterations;
  std::vector<double> rollouts;  // mean over the trials of the roll-outs performed
  std::vector<double> mean;      // mean eval_mean_reward over the trials
  std::vector<double> two_se;    // 2 x sample std (n - 1) / sqrt(n); 0 for a single trial
  std::vector<int> trials;       // how many trials have this iteration
};

// Groups `records` by iteration. InvalidArgument when there are none.
absl::StatusOr<CurveSummary> SummarizeCurve(const std::vector<IterationRecord>& records,
                                            const std::string& label);

enum class CurveAxis { kRollouts, kIterations };

struct CurvePlotOptions {
  std::string title;
  CurveAxis x = CurveAxis::kRollouts;
  int width = 900;
  int height = 600;
  std::optional<double> y_min;  // fixed y limits; unset: from the data
  std::optional<double> y_max;
};

// One line per curve with a shaded +-2 s.e. band, legend from the labels.
absl::Status WriteLearningCurvePlot(const std::vector<CurveSummary>& curves,
                                    const CurvePlotOptions& options, const std::string& path);

struct PendulumPolicyPlotOptions {
  std::string title = "Mean of the learned policy (torque, Nm)";
  int theta_cells = 240;     // over theta in [-pi/2, 3pi/2)
  int velocity_cells = 160;  // over theta' in [-max_velocity, max_velocity]
  // 16 rad/s: a swing-up passes the bottom at about 15.3 rad/s (energy 2 g l m = 98 J into
  // the inertia m l^2 / 3), so the whole of a swing-up fits.
  double max_velocity = 16.0;
  int trajectories = 15;  // starts at theta' = 0, theta = 2 pi k / trajectories
  int steps = 100;        // 5 s at 20 Hz (the average roll-out is 2.5 s)
  // A trajectory "reaches upright" when |theta| < upright_tolerance over its last
  // upright_steps steps.
  double upright_tolerance = 0.3;
  int upright_steps = 20;
  int width = 950;
  int height = 650;
};

struct PendulumPolicyPlotSummary {
  int trajectories = 0;
  int reached_upright = 0;
  std::vector<Eigen::MatrixXd> paths;  // per trajectory: (steps + 1) x 2 [theta, theta']
};

// Simulates the trajectories with the policy's mean action (clipped to +-30 Nm) on a pendulum
// without control noise, so the figure shows what the mean policy itself does, and draws the
// policy's clipped mean action as a heat map under them. The policy must take the pendulum's
// 2-D state and give a 1-D action.
absl::StatusOr<PendulumPolicyPlotSummary> WritePendulumPolicyPlot(
    const Policy& policy, const PendulumPolicyPlotOptions& options, const std::string& path);

struct PuddlePolicyPlotOptions {
  std::string title = "Mean of the learned policy";
  int reward_cells = 200;  // the per-step reward map, reward_cells^2 over [0, 1]^2
  int arrow_cells = 12;    // the mean move drawn at arrow_cells^2 cell centres
  int starts_per_side = 4;  // trajectories from a grid of starts (those outside the goal)
  int steps = 60;          // per trajectory; 25 is the mean roll-out length at gamma 0.96
  int width = 800;
  int height = 700;
};

struct PuddlePolicyPlotSummary {
  int trajectories = 0;
  int reached_goal = 0;  // trajectories whose last position is in the goal region
  std::vector<Eigen::MatrixXd> paths;   // per trajectory: (steps + 1) x 2 [x, y]
  Eigen::MatrixXd arrow_positions;      // arrow_cells^2 x 2
  Eigen::MatrixXd arrow_means;          // arrow_cells^2 x 2, the clipped mean action there
};

// Reads the policy at the image `world` renders for each position: its clipped mean action at
// a grid of positions (arrows, scaled to the move they make) and noise-free trajectories of
// the mean policy (the world's move noise off) from a grid of starts, drawn on the per-step
// reward (-10 outside the goal, 0 inside, plus the puddles' penalties). The policy must take
// the world's image and give a 2-D action.
absl::StatusOr<PuddlePolicyPlotSummary> WritePuddlePolicyPlot(
    const Policy& policy, const PuddleWorldOptions& world, const PuddlePolicyPlotOptions& options,
    const std::string& path);

struct ReachingPolicyPlotOptions {
  std::string title = "Learned reaching policy";
  int steps = 60;     // per roll-out from the stretched-out start, no resets (25 at gamma 0.96)
  int rollouts = 20;  // of each stochastic controller
  uint64_t seed = 1;  // of their noise
  int width = 900;
  int height = 600;
};

struct ReachingPolicyPlotSummary {
  // End-effector distance to x_des per step (steps + 1 entries; the stochastic ones averaged
  // over the roll-outs), and its mean over the last half of the steps.
  std::vector<double> mean_policy, stochastic, reference, noisy_reference;
  double mean_policy_last_half = 0, stochastic_last_half = 0, reference_last_half = 0,
         noisy_reference_last_half = 0;
  double noise_std = 0;  // the policy's mean sd along its mean trajectory (the noisy reference's)
};

// The end-effector's distance to x_des over time from the stretched-out start, without resets:
// the policy's mean, the policy itself (its noise; mean +- 2 s.e. over the roll-outs), the
// hand-written reference controller, and the reference with the policy's noise sd. Separates
// what the learned mean does from what its noise costs. The policy must take the reaching
// task's 4-D state and give a 2-D action.
absl::StatusOr<ReachingPolicyPlotSummary> WriteReachingPolicyPlot(
    const Policy& policy, const ReachingOptions& task, const ReachingPolicyPlotOptions& options,
    const std::string& path);

}  // namespace reps

#endif  // REPS_SIM_EXPERIMENT_PLOTS_H_
