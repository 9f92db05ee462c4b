// Evaluation of a learned policy's mean (no exploration noise) in a simulator, for reps-sim
// --evaluate and the demo's verdict: fixed-horizon episodes with the environment's own noise
// give the mean reward per step; for the pendulum (Sec. 3.5) it also answers the question the
// demo asks: does the mean policy swing the pendulum up from hanging at rest? (noise-free
// dynamics, as the paper's Fig. 3 draws them, plus the fraction of noisy episodes that do).
// Pure functions; thread-safe given distinct arguments.
#ifndef REPS_SIM_WORKER_EVAL_H_
#define REPS_SIM_WORKER_EVAL_H_

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "client/runtime/policy.h"

namespace reps {

struct EvaluationOptions {
  std::string environment = "pendulum";  // MakeEnvironment name
  // Initial states of the noisy episodes; "" means the environment's default, except the
  // pendulum, which starts hanging ("down") here.
  std::string init;
  int episodes = 20;         // noisy episodes, >= 1
  int steps = 200;           // per episode (pendulum: 200 x 0.05 s = 10 s), >= 1
  uint64_t seed = 12345;     // of the noisy episodes (the same for every policy)
  double upright_radius = 0.3;  // pendulum: |angle from upright| counted as up, rad, > 0

  absl::Status Validate() const;
};

struct EvaluationResult {
  int episodes = 0;
  int steps = 0;
  double mean_reward_per_step = 0.0;  // over the noisy episodes
  // Pendulum only (is_pendulum):
  bool is_pendulum = false;
  double final_angle_from_upright = 0.0;  // noise-free run from hanging at rest, rad
  double first_upright_seconds = -1.0;    // when it first came within the radius (-1: never)
  bool swings_up = false;                 // noise-free final angle within the radius
  int noisy_swing_ups = 0;                // noisy episodes ending within the radius
};

// InvalidArgument for invalid options or a policy that does not fit the environment.
absl::StatusOr<EvaluationResult> EvaluateMeanPolicy(const Policy& policy,
                                                    const EvaluationOptions& options);

// |theta| measured from upright, in [0, pi].
double AngleFromUpright(double theta);

}  // namespace reps

#endif  // REPS_SIM_WORKER_EVAL_H_
