#include "sim/experiment_plots.h"

#include <cmath>
#include <string>
#include <vector>

#include "client/runtime/gaussian_policy.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "sim/pendulum.h"
#include "sim/puddle_world.h"
#include "sim/reaching.h"
#include "tests/sim/test_policies.h"

namespace reps {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing_sim::ConstantPolicy;

IterationRecord Row(int trial, int iteration, int rollouts, double reward) {
  IterationRecord r;
  r.trial = trial;
  r.iteration = iteration;
  r.rollouts = rollouts;
  r.eval_mean_reward = reward;
  return r;
}

ActionBounds PendulumBounds() {
  return {Eigen::VectorXd::Constant(1, -30.0), Eigen::VectorXd::Constant(1, 30.0)};
}

TEST(SummarizeCurveTest, MeanAndTwiceTheStandardErrorPerIteration) {
  const std::vector<IterationRecord> rows = {Row(0, 0, 0, -90),  Row(1, 0, 0, -90),
                                             Row(2, 0, 0, -90),  Row(0, 1, 30, -10),
                                             Row(1, 1, 30, -20), Row(2, 1, 30, -30)};
  absl::StatusOr<CurveSummary> c = SummarizeCurve(rows, "eps 0.5");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->label, "eps 0.5");
  EXPECT_THAT(c->iterations, ElementsAre(0, 1));
  EXPECT_THAT(c->rollouts, ElementsAre(0.0, 30.0));
  EXPECT_THAT(c->trials, ElementsAre(3, 3));
  EXPECT_DOUBLE_EQ(c->mean[1], -20.0);
  EXPECT_DOUBLE_EQ(c->two_se[0], 0.0);
  EXPECT_NEAR(c->two_se[1], 2.0 * 10.0 / std::sqrt(3.0), 1e-12);  // sample std 10
}

TEST(SummarizeCurveTest, OneTrialHasNoBandAndNoRecordsIsAnError) {
  absl::StatusOr<CurveSummary> c = SummarizeCurve({Row(0, 0, 0, -5), Row(0, 1, 30, -4)}, "one");
  ASSERT_TRUE(c.ok());
  EXPECT_THAT(c->two_se, ElementsAre(0.0, 0.0));
  EXPECT_THAT(SummarizeCurve({}, "none").status().message(), HasSubstr("no records"));
}

TEST(LearningCurvePlotTest, WritesAPngWithOneCurvePerSummary) {
  absl::StatusOr<CurveSummary> a = SummarizeCurve(
      {Row(0, 0, 0, -90), Row(1, 0, 0, -88), Row(0, 1, 30, -60), Row(1, 1, 30, -50)}, "eps 0.5");
  absl::StatusOr<CurveSummary> b =
      SummarizeCurve({Row(0, 0, 0, -90), Row(0, 1, 30, -80)}, "eps 0.05");
  ASSERT_TRUE(a.ok() && b.ok());
  const std::string path = ::testing::TempDir() + "/experiment_curves.png";
  CurvePlotOptions o;
  o.title = "test";
  ASSERT_TRUE(WriteLearningCurvePlot({*a, *b}, o, path).ok());
  const cv::Mat image = cv::imread(path);
  EXPECT_EQ(image.cols, 900);
  EXPECT_EQ(image.rows, 600);
  EXPECT_THAT(WriteLearningCurvePlot({}, o, path).message(), HasSubstr("no curves"));
}

TEST(PendulumPolicyPlotTest, ZeroTorqueLeavesOnlyTheUprightStartUpright) {
  const auto zero = ConstantPolicy(2, PendulumBounds(), 0.0);
  PendulumPolicyPlotOptions o;
  o.theta_cells = 40;
  o.velocity_cells = 30;
  const std::string path = ::testing::TempDir() + "/experiment_policy.png";
  absl::StatusOr<PendulumPolicyPlotSummary> s = WritePendulumPolicyPlot(zero, o, path);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->trajectories, 15);
  ASSERT_EQ(s->paths.size(), 15u);
  EXPECT_EQ(s->paths[0].rows(), 101);
  // Without noise or torque the start at theta = 0 stays balanced; every other one falls.
  EXPECT_EQ(s->reached_upright, 1);
  EXPECT_DOUBLE_EQ(s->paths[0](100, 0), 0.0);
  // Starts at rest, evenly spread over the circle (theta = 2 pi k / 15, wrapped).
  EXPECT_NEAR(s->paths[5](0, 0), WrapPendulumAngle(2 * M_PI * 5 / 15), 1e-12);
  EXPECT_EQ(s->paths[5](0, 1), 0.0);
  const cv::Mat image = cv::imread(path);
  EXPECT_EQ(image.cols, o.width);
  EXPECT_EQ(image.rows, o.height);
}

TEST(PendulumPolicyPlotTest, ABalancingControllerKeepsNearUprightStartsUp) {
  // A PD controller holds the pendulum from small angles (30 Nm beats g l m sin(theta) = 49
  // sin(theta) up to about 0.66 rad).
  testing_sim::FunctionPolicy pd(2, PendulumBounds(), [](const Eigen::VectorXd& s) {
    const double theta = WrapPendulumAngle(s(0));
    const double t = theta > M_PI ? theta - 2 * M_PI : theta;
    return Eigen::VectorXd::Constant(1, -150.0 * t - 20.0 * s(1));
  });
  PendulumPolicyPlotOptions o;
  o.theta_cells = 20;
  o.velocity_cells = 20;
  absl::StatusOr<PendulumPolicyPlotSummary> s =
      WritePendulumPolicyPlot(pd, o, ::testing::TempDir() + "/experiment_policy_pd.png");
  ASSERT_TRUE(s.ok());
  EXPECT_GE(s->reached_upright, 3);  // theta = 0 and +-2pi/15 (0.42 rad)
}

TEST(PendulumPolicyPlotTest, DrawsTheExploratoryPolicyWhenNoUpdateSucceeded) {
  absl::StatusOr<GaussianPolicy> exploratory = GaussianPolicy::Exploratory(2, PendulumBounds(), 30);
  ASSERT_TRUE(exploratory.ok());
  PendulumPolicyPlotOptions o;
  o.theta_cells = 20;
  o.velocity_cells = 20;
  absl::StatusOr<PendulumPolicyPlotSummary> s = WritePendulumPolicyPlot(
      *exploratory, o, ::testing::TempDir() + "/experiment_policy_exploratory.png");
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->reached_upright, 1);  // zero mean: only the start at theta = 0 stays up
}

TEST(PendulumPolicyPlotTest, RejectsPoliciesOfOtherShapes) {
  const auto wide = ConstantPolicy(4, PendulumBounds(), 0.0);
  EXPECT_THAT(WritePendulumPolicyPlot(wide, {}, ::testing::TempDir() + "/x.png").status().message(),
              HasSubstr("state_dim 2 and action_dim 1, got 4 and 1"));
}

ActionBounds PuddleBounds() {
  return {Eigen::VectorXd::Constant(2, -1.0), Eigen::VectorXd::Constant(2, 1.0)};
}

TEST(PuddlePolicyPlotTest, TheDiagonalReferenceReachesTheGoalFromEveryStart) {
  const PuddleWorldOptions world;
  PuddleReferencePolicy diagonal(world.image_size * world.image_size);
  PuddlePolicyPlotOptions o;
  o.reward_cells = 40;
  const std::string path = ::testing::TempDir() + "/puddle_policy.png";
  absl::StatusOr<PuddlePolicyPlotSummary> s = WritePuddlePolicyPlot(diagonal, world, o, path);
  ASSERT_TRUE(s.ok()) << s.status();
  // A 4 x 4 grid of starts, none in the goal (the highest, (0.875, 0.875), sums to 1.75); the
  // farthest needs (1.8 - 0.25) / 0.1 = 16 full diagonal moves of the 60.
  EXPECT_EQ(s->trajectories, 16);
  EXPECT_EQ(s->reached_goal, 16);
  ASSERT_EQ(s->paths.size(), 16u);
  EXPECT_EQ(s->paths[0].rows(), 61);
  EXPECT_DOUBLE_EQ(s->paths[0](0, 0), 0.125);
  EXPECT_DOUBLE_EQ(s->paths[0](0, 1), 0.125);
  EXPECT_NEAR(s->paths[0](1, 0), 0.175, 1e-12);  // noise-free: exactly one step of 0.05
  ASSERT_EQ(s->arrow_means.rows(), 144);
  EXPECT_TRUE((s->arrow_means.array() == 1.0).all());
  const cv::Mat image = cv::imread(path);
  EXPECT_EQ(image.cols, o.width);
  EXPECT_EQ(image.rows, o.height);
}

TEST(PuddlePolicyPlotTest, ThePolicyReadsTheRenderedImage) {
  // Moves right while the image's brightness centroid is left of x = 0.7 (columns grow with
  // x), else stays: every start left of 0.7 stops near 0.7, none reaches the goal.
  const PuddleWorldOptions world;
  const int n = world.image_size;
  testing_sim::FunctionPolicy to_column(n * n, PuddleBounds(), [n](const Eigen::VectorXd& img) {
    double mass = 0.0, cx = 0.0;
    for (int r = 0; r < n; ++r) {
      for (int c = 0; c < n; ++c) {
        mass += img(r * n + c);
        cx += img(r * n + c) * (c + 0.5) / n;
      }
    }
    Eigen::VectorXd a = Eigen::VectorXd::Zero(2);
    if (cx / mass < 0.7) a(0) = 1.0;
    return a;
  });
  PuddlePolicyPlotOptions o;
  o.reward_cells = 20;
  o.arrow_cells = 4;
  absl::StatusOr<PuddlePolicyPlotSummary> s =
      WritePuddlePolicyPlot(to_column, world, o, ::testing::TempDir() + "/puddle_column.png");
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->reached_goal, 0);
  for (const Eigen::MatrixXd& p : s->paths) {
    EXPECT_DOUBLE_EQ(p(p.rows() - 1, 1), p(0, 1));  // never moves in y
    if (p(0, 0) < 0.6) {
      EXPECT_NEAR(p(p.rows() - 1, 0), 0.7, 0.1) << "start x " << p(0, 0);
    }
  }
  // The arrows at x = 0.125 and 0.375 point right, those at 0.875 are zero.
  EXPECT_EQ(s->arrow_means(0, 0), 1.0);
  EXPECT_EQ(s->arrow_means(3, 0), 0.0);
}

TEST(PuddlePolicyPlotTest, RejectsPoliciesOfOtherShapesAndBadOptions) {
  const auto small = ConstantPolicy(4, PuddleBounds(), 0.0);
  EXPECT_THAT(
      WritePuddlePolicyPlot(small, {}, {}, ::testing::TempDir() + "/x.png").status().message(),
      HasSubstr("state_dim 400 (the world's image) and action_dim 2, got 4 and 2"));
  const auto ok = ConstantPolicy(400, PuddleBounds(), 0.0);
  PuddlePolicyPlotOptions o;
  o.steps = 0;
  EXPECT_THAT(
      WritePuddlePolicyPlot(ok, {}, o, ::testing::TempDir() + "/x.png").status().message(),
      HasSubstr("steps 0"));
}

// The reference controller as "the learned policy": its mean run is the reference's own
// (deterministic: it settles on x_des), and with noise sd 10 the policy's noisy roll-outs are
// the noisy reference's, roll-out for roll-out (same seed), worse than the mean.
TEST(ReachingPolicyPlotTest, TheNoisyReferenceAsThePolicyMatchesTheNoisyReferenceLine) {
  const ReachingOptions task;
  const ReachingReferencePolicy noisy(task.dt, 10.0);
  const std::string path = ::testing::TempDir() + "/reaching_policy.png";
  ReachingPolicyPlotOptions o;
  o.steps = 40;
  absl::StatusOr<ReachingPolicyPlotSummary> s = WriteReachingPolicyPlot(noisy, task, o, path);
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->mean_policy.size(), 41u);
  EXPECT_NEAR(s->mean_policy.front(), 2.0616, 1e-3);  // |[0, 2] - [0.5, 0]|
  EXPECT_EQ(s->mean_policy, s->reference);
  EXPECT_LT(s->reference_last_half, 1e-3);
  EXPECT_DOUBLE_EQ(s->noise_std, 10.0);
  EXPECT_EQ(s->stochastic, s->noisy_reference);
  EXPECT_GT(s->stochastic_last_half, s->reference_last_half + 0.02);
  const cv::Mat image = cv::imread(path);
  EXPECT_EQ(image.cols, o.width);
  EXPECT_EQ(image.rows, o.height);
}

// A policy that is not the reference: zero mean acceleration (the arm stays stretched out) with
// noise sd 10. Its mean run never moves; its noisy runs drift; the reference lines are the
// controller's own, with the policy's noise sd.
TEST(ReachingPolicyPlotTest, ADoNothingPolicyStaysAtTheStartAndTheReferenceStillReaches) {
  const ReachingOptions task;
  const ActionBounds bounds{Eigen::VectorXd::Constant(2, -50.0),
                            Eigen::VectorXd::Constant(2, 50.0)};
  const auto still = ConstantPolicy(4, bounds, 0.0, 10.0);
  ReachingPolicyPlotOptions o;
  o.steps = 30;
  absl::StatusOr<ReachingPolicyPlotSummary> s =
      WriteReachingPolicyPlot(still, task, o, ::testing::TempDir() + "/reaching_still.png");
  ASSERT_TRUE(s.ok()) << s.status();
  for (double d : s->mean_policy) EXPECT_NEAR(d, 2.0616, 1e-3);
  EXPECT_DOUBLE_EQ(s->noise_std, 10.0);
  EXPECT_NE(s->stochastic, s->mean_policy);
  EXPECT_NE(s->stochastic, s->noisy_reference);
  EXPECT_LT(s->reference_last_half, 1e-3);
  EXPECT_LT(s->noisy_reference_last_half, 0.3);
  EXPECT_GT(s->stochastic_last_half, 1.0);
}

TEST(ReachingPolicyPlotTest, RejectsPoliciesOfOtherShapesAndBadOptions) {
  const auto wrong = ConstantPolicy(2, PendulumBounds(), 0.0);
  EXPECT_THAT(WriteReachingPolicyPlot(wrong, {}, {}, ::testing::TempDir() + "/x.png")
                  .status()
                  .message(),
              HasSubstr("state_dim 4 and action_dim 2, got 2 and 1"));
  ReachingPolicyPlotOptions o;
  o.rollouts = 1;
  const ReachingReferencePolicy reference(0.1);
  EXPECT_THAT(
      WriteReachingPolicyPlot(reference, {}, o, ::testing::TempDir() + "/x.png").status().message(),
      HasSubstr("rollouts 1"));
  o = ReachingPolicyPlotOptions();
  o.steps = 1;
  EXPECT_THAT(
      WriteReachingPolicyPlot(reference, {}, o, ::testing::TempDir() + "/x.png").status().message(),
      HasSubstr("steps 1"));
}

}  // namespace
}  // namespace reps
