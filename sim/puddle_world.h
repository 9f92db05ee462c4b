// The image-based puddle world of Sec. 3.6: Sutton's (1996) puddle world on [0, 1]^2 with
// continuous 2-D moves, goal x + y >= 1.8, reward -10 per step outside the goal, no restart at
// the goal, gamma = 0.96, observed only through a rendered, blurred 20 x 20 image (400 numbers
// in one bandwidth group). Not thread-safe (one instance per thread; Clone()).
//
// Puddles (Sutton 1996): capsules of radius 0.1 around the segments (0.10, 0.75)-(0.45, 0.75)
// and (0.45, 0.40)-(0.45, 0.80); inside one, the penalty is -400 * (0.1 - distance to its
// segment). Where the capsules overlap (around (0.45, 0.75)) both penalties are added.
// Rendering: the agent is a filled disc of diameter 8% of the image side drawn anti-aliased at
// sub-pixel precision on a black render_size x render_size canvas (x to the right, y up: row 0
// is y = 1), blurred by a Gaussian with sigma = 20% of the image side (the "bandwidth", as Sec.
// 3.8 uses the word), area-averaged down to 20 x 20, and scaled so that an agent at the centre
// gives a peak of 1. The square's edges are mirrors: the disc's mirror images across the edges
// are drawn too and the blur reflects at the edges, so every image holds the disc's whole
// brightness (near an edge the folded blur peaks at up to 2, in a corner up to 4). Without
// that, the corners' images were nearly black and nearly equal, and the learner took the
// bottom-left corner for the goal's. Observation = the 20 x 20 image, row-major.
#ifndef REPS_SIM_PUDDLE_WORLD_H_
#define REPS_SIM_PUDDLE_WORLD_H_

#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/environment.h"

namespace reps {

struct PuddleWorldOptions {
  // Move per step for a full action (Sutton 1996: 0.05): position += step_size * a + noise.
  double step_size = 0.05;
  // Standard deviation of the Gaussian move noise per coordinate (Sutton 1996: 0.01).
  double noise_std = 0.01;
  // Side of the canvas the disc is drawn and blurred on before down-scaling. 100 px makes the
  // disc 8 px wide (smooth after anti-aliasing) while the 121-tap blur stays cheap.
  int render_size = 100;
  // Side of the observed image: 20 (400 numbers).
  int image_size = 20;
  double disc_diameter_fraction = 0.08;
  double blur_sigma_fraction = 0.20;

  absl::Status Validate() const;
};

class PuddleWorld : public Environment {
 public:
  static constexpr double kGamma = 0.96;
  static constexpr double kGoalSum = 1.8;  // goal: x + y >= 1.8
  static constexpr double kStepReward = -10.0;

  static absl::StatusOr<std::unique_ptr<PuddleWorld>> Create(const PuddleWorldOptions& options);

  std::string name() const override { return "puddle"; }
  int observation_dim() const override { return options_.image_size * options_.image_size; }
  std::vector<bool> periodic() const override;
  std::vector<int> bandwidth_groups() const override;  // every pixel in group 0
  ActionBounds action_bounds() const override;         // [-1, 1]^2
  double gamma() const override { return kGamma; }

  // Position uniform on [0, 1]^2 outside the goal (rejection sampling, as Sutton's random
  // non-goal starts), returns its image.
  Eigen::VectorXd Reset(Rng& rng) override;
  // Moves by step_size * clip(a) + N(0, noise_std^2) per coordinate (two normals per step, x
  // then y), clips the position to the square. The reward is that of the position the action
  // was taken from: -10 outside the goal (0 inside) plus the puddle penalty.
  StepResult Step(const Eigen::VectorXd& action, Rng& rng) override;
  // The true position [x, y].
  Eigen::VectorXd state() const override { return position_; }
  std::unique_ptr<Environment> Clone() const override;

  void SetPosition(const Eigen::Vector2d& position);  // clipped to the square
  Eigen::Vector2d position() const { return position_; }
  const PuddleWorldOptions& options() const { return options_; }

  // The observation an agent at `position` gets (image_size^2 values, row-major, row 0 top).
  Eigen::VectorXd Render(const Eigen::Vector2d& position) const;

  static bool InGoal(const Eigen::Vector2d& position);
  // Sum of the two puddles' penalties (<= 0).
  static double PuddlePenalty(const Eigen::Vector2d& position);
  static double Reward(const Eigen::Vector2d& position);

 private:
  explicit PuddleWorld(const PuddleWorldOptions& options) : options_(options) {}
  Eigen::VectorXd RenderUnscaled(const Eigen::Vector2d& position) const;

  PuddleWorldOptions options_;
  double intensity_scale_ = 1.0;  // 1 / peak of the image of an agent at the centre
  Eigen::Vector2d position_ = Eigen::Vector2d(0.5, 0.5);
};

// A reference controller, not learned: the full move towards the goal corner, a = (1, 1), from
// every state (it ignores the image and wades through any puddle in its way). Each step adds
// 0.1 to x + y, so from an average start (x + y = 1) it reaches the goal in about 8 steps.
// It tells what the evaluation protocol allows: roll-outs end with probability 0.04 per step,
// so no policy reaches the goal from every start. Immutable; thread-safe.
class PuddleReferencePolicy : public Policy {
 public:
  explicit PuddleReferencePolicy(int observation_dim);
  int state_dim() const override { return observation_dim_; }
  int action_dim() const override { return 2; }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;

 private:
  int observation_dim_;
  ActionBounds bounds_;
};

}  // namespace reps

#endif  // REPS_SIM_PUDDLE_WORLD_H_
