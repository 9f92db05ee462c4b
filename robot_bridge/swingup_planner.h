// A feasibility check, not a controller for the robot: does any open-loop sequence of torque
// increments swing the simulated robot up and hold it, without a drive fault, under a given
// App. C feedback preset? A cross-entropy search (CEM) over the roll-out's increments in the
// offline robot environment (joint observations; the feedback, motor and 10 Hz ramp exactly as
// the bridge applies them), from one start angle with one fixed frame timing or several
// (timing_draws). Finding a plan proves the task feasible for that start and those timings;
// not finding one proves nothing; CountUprightReplays says how far a plan carries to others.
// Used by reps-swingup-probe and the tests. PlanFeedbackSwingUp asks the same of state
// feedback: is there a policy of the learner's form, u = clip(z(s)^T w) on random Fourier
// features of the joint state, that swings up from every start angle under fresh frame timings?
#ifndef REPS_ROBOT_BRIDGE_SWINGUP_PLANNER_H_
#define REPS_ROBOT_BRIDGE_SWINGUP_PLANNER_H_

#include <cstdint>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/feature_map.h"
#include "robot_bridge/robot_environment.h"

namespace reps {

struct SwingUpPlannerOptions {
  int iterations = 30;       // CEM rounds
  int population = 150;      // plans drawn per round
  int elites = 15;           // best plans the next round's Gaussian is fitted to
  double initial_std = 0.8;  // N m per step, of each increment
  double min_std = 0.05;
  double radius = 0.3;       // |theta| < radius counts as upright (rad)
  int last_steps = 10;       // the plan "ends upright" if its last this many steps are
  uint64_t seed = 1;         // the search's own randomness
  // Frame timings each plan is scored on (the mean objective), Rng(timing_seed + j) for
  // j < timing_draws, in [1, 100]. 1: one fixed timing, as the plan is then exact for it only.
  int timing_draws = 1;
};

struct SwingUpPlan {
  std::vector<double> increments;  // u per step (N m), one per step of the roll-out
  int upright_tail = 0;            // of the last `last_steps` steps, how many were upright
  bool faulted = false;            // a drive fault during the best plan
  double closest = 0.0;            // min |theta| over the plan (rad)
  double score = 0.0;              // the search objective of the best plan (mean over draws)
  int upright_draws = 0;           // of the search's timing draws, in how many it ends upright
  // upright_tail, closest: of the first draw (timing_seed); faulted: in any draw.
  bool ends_upright(int last_steps) const { return upright_tail == last_steps && !faulted; }
};

// Searches plans for `env_options` (observation forced to joints) from `start_angle`, with the
// frame timings of Rng(timing_seed), ... (options.timing_draws). Objective: the roll-out's
// reward + 2 per upright step among the last `last_steps`, - 100 for a fault, averaged over the
// draws. InvalidArgument for bad options.
absl::StatusOr<SwingUpPlan> PlanSwingUp(RobotEnvironmentOptions env_options, double start_angle,
                                        uint64_t timing_seed, const SwingUpPlannerOptions& options);

// Replays `increments` open-loop from `start_angle` once per frame timing Rng(seed) of
// `timing_seeds` (the same step-by-step replay the planner scores) and returns in how many the
// roll-out is fault-free and ends upright (options.radius, options.last_steps): how far a plan
// found for some timings carries to others, i.e. to the transition noise of fresh roll-outs.
absl::StatusOr<int> CountUprightReplays(RobotEnvironmentOptions env_options, double start_angle,
                                        const std::vector<double>& increments,
                                        const std::vector<uint64_t>& timing_seeds,
                                        const SwingUpPlannerOptions& options);

struct FeedbackPlannerOptions {
  int iterations = 30;       // CEM rounds
  int population = 100;      // weight vectors drawn per round
  int elites = 10;
  double initial_std = 1.0;  // of each weight
  double min_std = 0.02;
  int num_features = 100;    // L of the feature map on (theta, theta_dot, previous torque)
  std::vector<double> bandwidths = {0.5, 1.5, 1.0};  // per joint-state dim
  int timing_draws = 3;      // frame timings per start angle each candidate is scored on
  double radius = 0.3;
  int last_steps = 10;
  uint64_t seed = 1;         // the search's randomness and the feature map's draws
};

struct FeedbackPlan {
  FeatureMap features;
  Eigen::VectorXd weights;  // L
  double score = 0.0;       // the search objective (mean over its roll-outs)
  int rollouts = 0;         // of the search's roll-outs for the best weights:
  int upright = 0;          //   how many end upright, fault-free
  int faulted = 0;          //   how many faulted the drive
};

// The increment the plan's feedback commands in joint state s (clipped to +-bound).
double FeedbackIncrement(const FeedbackPlan& plan, const Eigen::VectorXd& s, double bound);

// Cross-entropy search over w for `env_options` (observation forced to joints): every candidate
// runs one roll-out from each of env_options.start_angles under each of the timings
// Rng(timing_seed + 1000 k + j), j < timing_draws, for start k; the objective is the mean over
// them of the planner's (reward + 2 per upright step among the last ones - 100 per fault).
// InvalidArgument for bad options.
absl::StatusOr<FeedbackPlan> PlanFeedbackSwingUp(RobotEnvironmentOptions env_options,
                                                 uint64_t timing_seed,
                                                 const FeedbackPlannerOptions& options);

// Runs the plan's feedback from every start angle under each of `timing_seeds`; returns how many
// of those roll-outs are fault-free and end upright.
absl::StatusOr<int> CountUprightFeedback(RobotEnvironmentOptions env_options,
                                         const FeedbackPlan& plan,
                                         const std::vector<uint64_t>& timing_seeds,
                                         const FeedbackPlannerOptions& options);

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_SWINGUP_PLANNER_H_
