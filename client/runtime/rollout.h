// A roll-out: what a worker records while running a policy from an initial state until the
// reset (Sec. 2.3), and what the learner consumes. Plain data shared by the simulators, the
// robot bridge, the client library, the service and the learner (no gRPC here).
// Transition t is (observations.row(t), actions.row(t), rewards(t), observations.row(t + 1));
// observations.row(0) is the roll-out's initial state.
#ifndef REPS_CLIENT_RUNTIME_ROLLOUT_H_
#define REPS_CLIENT_RUNTIME_ROLLOUT_H_

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace reps {

struct Rollout {
  std::string id;                // client-chosen, unique per experiment (service); may be empty
  std::string worker_id;         // who produced it (service); may be empty
  int64_t policy_version = 0;    // version of the policy that produced it (0: exploratory)
  // Fingerprint of that policy's feature map, or 0 (unknown: the service then does not check
  // it). Workers that upload at once pass it to the uploader directly; the robot bridge keeps
  // it here, through its disk buffer, so the service can refuse roll-outs of another layout.
  uint64_t feature_map_fingerprint = 0;
  Eigen::MatrixXd observations;  // (T + 1) x observation dims
  Eigen::MatrixXd actions;       // T x action dims: the applied actions, after clipping
  // T x action dims, or empty: the policy's Gaussian draws before clipping (ActionSample::raw).
  // The learner fits the next policy to these (Sec. 2.4: the weights p/q are over the draws of
  // the Gaussian q, and clipping is part of what the system does with them); empty means the
  // draws are not known and the applied actions stand in for them.
  Eigen::MatrixXd raw_actions;
  Eigen::VectorXd rewards;       // T
  std::vector<uint8_t> clipped;  // T: 1 where any action dim was clipped at that step
  bool ended_by_reset = true;    // false when cut short (length cap, safe hold, shutdown)
  // When the worker finished it (Unix time, ms; 0: unknown). Informational: the service stores
  // it with the roll-out and `reps-cli rollouts list` shows it beside the arrival order, which
  // for roll-outs buffered on a robot's disk can be much later.
  int64_t finished_unix_ms = 0;
  // Optional per-step measurements the learner does not use, for plots and diagnostics (the
  // robot bridge records the joint angle, velocity and applied torque here, which a vision
  // observation does not carry): T x measurement_names.size(), or both empty.
  std::vector<std::string> measurement_names;
  Eigen::MatrixXd measurements;

  static constexpr int kMaxMeasurements = 16;
  // The largest |reward| accepted. The learner is equivariant in the rewards' unit (its dual's
  // eta moves with their range), and its sums of squared Bellman errors stay finite up to
  // about 1e150; a reward beyond 1e100 is a worker's bug, refused with its index.
  static constexpr double kMaxAbsReward = 1e100;

  int steps() const { return static_cast<int>(rewards.size()); }
  // Column of the named measurement, or -1.
  int MeasurementIndex(const std::string& name) const;

  // Checks shapes against the experiment's layout, T >= 1, T <= max_steps (0: no cap), that
  // every number is finite, every |reward| <= kMaxAbsReward, and that the measurements have one
  // row per step and one column per name (names: 1-64 printable characters, distinct, at most
  // kMaxMeasurements); the message names the field, the index and the value.
  absl::Status Validate(int observation_dim, int action_dim, int max_steps = 0) const;
  // The measurement part of Validate alone.
  absl::Status ValidateMeasurements() const;
  // The raw_actions part of Validate alone: empty, or the shape of `actions` and finite.
  absl::Status ValidateRawActions() const;
};

// Total number of transitions in a set of roll-outs.
int CountTransitions(const std::vector<Rollout>& rollouts);

// Mean steps of a roll-out that ends after every step with probability 1 - gamma (Sec. 2.3) and
// is cut at max_steps (<= 0: no cap): (1 - gamma^max_steps) / (1 - gamma); max_steps for gamma 1.
double ExpectedRolloutSteps(double gamma, int max_steps);
// The standard deviation of those steps: sqrt(gamma) / (1 - gamma) without a cap, less with one;
// 0 for gamma 1.
double RolloutStepsStddev(double gamma, int max_steps);

// The transitions in a window of independent roll-outs, before any data: each roll-out's steps
// (mean and sd) and the window's (W times the mean, sqrt(W) times the sd).
struct WindowSize {
  double steps = 0, steps_sd = 0;  // per roll-out
  double mean = 0, sd = 0;         // per window
  double MeanPlus3Sd() const { return mean + 3.0 * sd; }
};
// fixed_steps > 0: every roll-out has exactly that many steps (cut at max_steps > 0); else
// random resets with probability 1 - gamma, cut at max_steps (ExpectedRolloutSteps).
WindowSize ExpectedWindowSize(int window_rollouts, double gamma, int max_steps, int fixed_steps);

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_ROLLOUT_H_
