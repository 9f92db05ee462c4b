#include "sim/puddle_world.h"

#include <cmath>
#include <vector>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

std::unique_ptr<PuddleWorld> MakeWorld(PuddleWorldOptions options = {}) {
  auto env = PuddleWorld::Create(options);
  EXPECT_TRUE(env.ok()) << env.status();
  return *std::move(env);
}

// Intensity-weighted mean (column, row) of a row-major square image.
Eigen::Vector2d Centroid(const Eigen::VectorXd& image, int side) {
  double total = 0.0, col = 0.0, row = 0.0;
  for (int r = 0; r < side; ++r) {
    for (int c = 0; c < side; ++c) {
      const double v = image(r * side + c);
      total += v;
      col += v * c;
      row += v * r;
    }
  }
  return Eigen::Vector2d(col / total, row / total);
}

TEST(PuddleWorldTest, PuddlePenaltyAtHandComputedPoints) {
  using P = Eigen::Vector2d;
  // On the horizontal puddle's axis: -400 * 0.1; the vertical one is 0.15 away.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.3, 0.75)), -40.0, 1e-12);
  // 0.05 above the axis: -400 * 0.05.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.3, 0.8)), -20.0, 1e-12);
  // Beyond the left end point (0.1, 0.75), the capsule's round cap: distance 0.05.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.05, 0.75)), -20.0, 1e-12);
  // On the vertical puddle's axis.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.45, 0.6)), -40.0, 1e-12);
  // Below its lower end (0.45, 0.4), diagonally: distance sqrt(0.05^2 + 0.05^2) = 0.070711.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.5, 0.35)), -400.0 * (0.1 - std::sqrt(0.005)), 1e-12);
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.5, 0.35)), -11.7157, 1e-4);
  // Where the two overlap, both count.
  EXPECT_NEAR(PuddleWorld::PuddlePenalty(P(0.45, 0.75)), -80.0, 1e-12);
  // Outside both.
  EXPECT_EQ(PuddleWorld::PuddlePenalty(P(0.8, 0.2)), 0.0);
  EXPECT_EQ(PuddleWorld::PuddlePenalty(P(0.3, 0.86)), 0.0);
}

TEST(PuddleWorldTest, RewardIsMinusTenOutsideTheGoalAndZeroInside) {
  using P = Eigen::Vector2d;
  EXPECT_EQ(PuddleWorld::Reward(P(0.8, 0.2)), -10.0);
  EXPECT_NEAR(PuddleWorld::Reward(P(0.3, 0.8)), -30.0, 1e-12);
  EXPECT_EQ(PuddleWorld::Reward(P(0.95, 0.9)), 0.0);
  EXPECT_EQ(PuddleWorld::Reward(P(1.0, 1.0)), 0.0);
  EXPECT_TRUE(PuddleWorld::InGoal(P(0.9, 0.9)));
  EXPECT_FALSE(PuddleWorld::InGoal(P(0.9, 0.89)));
}

TEST(PuddleWorldTest, StaysInTheGoalWithoutRestarting) {
  PuddleWorldOptions o;
  o.noise_std = 0.0;
  auto env = MakeWorld(o);
  Rng rng(1);
  env->SetPosition(Eigen::Vector2d(0.95, 0.95));
  for (int t = 0; t < 10; ++t) {
    const StepResult r = env->Step(Eigen::Vector2d(0.0, 0.0), rng);
    EXPECT_EQ(r.reward, 0.0);
  }
  EXPECT_EQ(env->position(), Eigen::Vector2d(0.95, 0.95));
}

TEST(PuddleWorldTest, StepMovesByStepSizeTimesTheClippedActionAndClipsToTheSquare) {
  PuddleWorldOptions o;
  o.noise_std = 0.0;
  auto env = MakeWorld(o);
  Rng rng(2);
  env->SetPosition(Eigen::Vector2d(0.7, 0.3));  // clear of both puddles
  const StepResult r = env->Step(Eigen::Vector2d(1.0, -0.5), rng);
  EXPECT_NEAR(env->position().x(), 0.75, 1e-15);
  EXPECT_NEAR(env->position().y(), 0.275, 1e-15);
  EXPECT_EQ(r.reward, -10.0);
  env->Step(Eigen::Vector2d(7.0, 0.0), rng);  // clipped to 1
  EXPECT_NEAR(env->position().x(), 0.80, 1e-15);
  env->SetPosition(Eigen::Vector2d(0.02, 0.99));
  env->Step(Eigen::Vector2d(-1.0, 1.0), rng);
  EXPECT_EQ(env->position(), Eigen::Vector2d(0.0, 1.0));
}

// Displacements of N(0.05 a, 0.01^2) per coordinate; 4000 steps from the centre.
TEST(PuddleWorldTest, MoveNoiseHasTheDocumentedStandardDeviation) {
  auto env = MakeWorld();
  Rng rng(3);
  const int n = 4000;
  Eigen::Vector2d sum = Eigen::Vector2d::Zero(), sum_sq = Eigen::Vector2d::Zero();
  for (int i = 0; i < n; ++i) {
    env->SetPosition(Eigen::Vector2d(0.7, 0.3));
    env->Step(Eigen::Vector2d(0.4, -0.2), rng);
    const Eigen::Vector2d d = env->position() - Eigen::Vector2d(0.7 + 0.02, 0.3 - 0.01);
    sum += d;
    sum_sq += d.cwiseProduct(d);
  }
  for (int k = 0; k < 2; ++k) {
    const double mean = sum(k) / n;
    EXPECT_NEAR(mean, 0.0, 4.0 * 0.01 / std::sqrt(n * 1.0));
    EXPECT_NEAR(std::sqrt(sum_sq(k) / n - mean * mean), 0.01, 0.01 * 4.0 / std::sqrt(2.0 * n));
  }
}

// Area outside the goal: 1 - 0.02; the goal triangle's x-centroid is (0.8 + 1 + 1) / 3, so the
// mean start x (and y) is (0.5 - 0.02 * 0.9333) / 0.98 = 0.49116.
TEST(PuddleWorldTest, ResetIsUniformOutsideTheGoal) {
  auto env = MakeWorld();
  Rng rng(4);
  const int n = 4000;
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::VectorXd obs = env->Reset(rng);
    ASSERT_EQ(obs.size(), 400);
    const Eigen::Vector2d p = env->position();
    ASSERT_FALSE(PuddleWorld::InGoal(p));
    ASSERT_TRUE(p.x() >= 0.0 && p.x() <= 1.0 && p.y() >= 0.0 && p.y() <= 1.0);
    sum += p;
  }
  const double expected = (0.5 - 0.02 * (2.8 / 3.0)) / 0.98;
  const double se = 0.2887 / std::sqrt(n * 1.0);
  EXPECT_NEAR(sum.x() / n, expected, 4.0 * se);
  EXPECT_NEAR(sum.y() / n, expected, 4.0 * se);
}

TEST(PuddleWorldTest, ObservationIs400FiniteNonNegativeIntensities) {
  auto env = MakeWorld();
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(0.5, 0.5), Eigen::Vector2d(0.0, 0.0),
                                   Eigen::Vector2d(1.0, 0.3), Eigen::Vector2d(0.123, 0.987)}) {
    const Eigen::VectorXd image = env->Render(p);
    ASSERT_EQ(image.size(), 400);
    for (int i = 0; i < image.size(); ++i) {
      ASSERT_TRUE(std::isfinite(image(i)));
      ASSERT_GE(image(i), 0.0);
      // 1 is the centred agent's peak; an edge folds the blur back (up to 2), a corner twice.
      ASSERT_LE(image(i), 4.0);
    }
  }
  EXPECT_NEAR(env->Render(Eigen::Vector2d(0.5, 0.5)).maxCoeff(), 1.0, 1e-12);
  // In a corner the disc and its three mirror images coincide: four times the centred peak,
  // less what the 20 x 20 area average spreads.
  const double corner = env->Render(Eigen::Vector2d(0.0, 0.0)).maxCoeff();
  EXPECT_GT(corner, 3.0);
  EXPECT_LE(corner, 4.0);
}

TEST(PuddleWorldTest, EveryImageHoldsTheWholeDiscsBrightness) {
  // The edges are mirrors, so no position loses brightness off the image: the pixel sums
  // agree to the anti-aliasing's precision (2 % short in a corner, where four anti-aliased
  // quarter discs meet; a black border lost three quarters there).
  auto env = MakeWorld();
  const double centre = env->Render(Eigen::Vector2d(0.5, 0.5)).sum();
  for (const Eigen::Vector2d& p :
       {Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(1.0, 1.0), Eigen::Vector2d(0.0, 0.6),
        Eigen::Vector2d(0.97, 0.2), Eigen::Vector2d(0.3, 1.0), Eigen::Vector2d(0.02, 0.03)}) {
    EXPECT_NEAR(env->Render(p).sum(), centre, 0.03 * centre) << p.transpose();
  }
}

TEST(PuddleWorldTest, ImagesOfFarApartPositionsAreFarApart) {
  // The bug this guards against: with a black canvas beyond the edges an agent in a corner
  // kept a quarter of its brightness, so the corners' images were all nearly black and nearly
  // equal (squared distance 2.0 between (0, 0) and the goal's corner (1, 1), against 1.55
  // for one full step of 0.05 anywhere), and a learned V could not tell the bottom-left
  // corner from the goal. Along the diagonal the image distance from (0, 0) must grow with
  // the distance, and every two corners must be further apart than the centre is from a
  // point 0.2 away from it.
  auto env = MakeWorld();
  const Eigen::VectorXd origin = env->Render(Eigen::Vector2d(0.0, 0.0));
  double previous = 0.0;
  for (int i = 1; i <= 10; ++i) {
    const double t = 0.1 * i;
    const double d = (env->Render(Eigen::Vector2d(t, t)) - origin).norm();
    EXPECT_GT(d, previous) << "t = " << t;
    previous = d;
  }
  const double near = (env->Render(Eigen::Vector2d(0.5, 0.5)) -
                       env->Render(Eigen::Vector2d(0.7, 0.5))).norm();
  const std::vector<Eigen::Vector2d> corners = {{0.0, 0.0}, {1.0, 0.0}, {0.0, 1.0}, {1.0, 1.0}};
  for (std::size_t i = 0; i < corners.size(); ++i) {
    for (std::size_t j = i + 1; j < corners.size(); ++j) {
      EXPECT_GT((env->Render(corners[i]) - env->Render(corners[j])).norm(), near)
          << corners[i].transpose() << " vs " << corners[j].transpose();
    }
  }
}

TEST(PuddleWorldTest, ImageCentroidMovesWithTheAgentInXAndY) {
  auto env = MakeWorld();
  // Along x (columns grow) at several heights, and along y (rows shrink: row 0 is the top).
  for (double fixed : {0.1, 0.5, 0.9}) {
    double prev_col = -1.0, prev_row = 1e9;
    for (int i = 0; i <= 50; ++i) {
      const double v = 0.02 * i;
      const Eigen::Vector2d cx = Centroid(env->Render(Eigen::Vector2d(v, fixed)), 20);
      const Eigen::Vector2d cy = Centroid(env->Render(Eigen::Vector2d(fixed, v)), 20);
      EXPECT_GT(cx(0), prev_col) << "x = " << v << ", y = " << fixed;
      EXPECT_LT(cy(1), prev_row) << "y = " << v << ", x = " << fixed;
      prev_col = cx(0);
      prev_row = cy(1);
    }
  }
  // Away from the edges the centroid sits where the agent is: column (x * 20 - 0.5).
  const Eigen::Vector2d c = Centroid(env->Render(Eigen::Vector2d(0.5, 0.5)), 20);
  EXPECT_NEAR(c(0), 9.5, 0.05);
  EXPECT_NEAR(c(1), 9.5, 0.05);
}

TEST(PuddleWorldTest, NearbyPositionsGiveNearbyImages) {
  auto env = MakeWorld();
  const Eigen::VectorXd a = env->Render(Eigen::Vector2d(0.40, 0.30));
  const Eigen::VectorXd b = env->Render(Eigen::Vector2d(0.41, 0.30));
  const Eigen::VectorXd far = env->Render(Eigen::Vector2d(0.80, 0.70));
  EXPECT_GT((a - b).norm(), 0.0);
  EXPECT_LT((a - b).norm(), 0.1 * (a - far).norm());
}

TEST(PuddleWorldTest, AllPixelsShareOneBandwidthGroupAndNoneIsPeriodic) {
  auto env = MakeWorld();
  EXPECT_EQ(env->name(), "puddle");
  EXPECT_EQ(env->observation_dim(), 400);
  EXPECT_EQ(env->bandwidth_groups(), std::vector<int>(400, 0));
  EXPECT_EQ(env->periodic(), std::vector<bool>(400, false));
  EXPECT_EQ(env->action_bounds().dim(), 2);
  EXPECT_EQ(env->gamma(), 0.96);
  EXPECT_EQ(env->state().size(), 2);
}

TEST(PuddleWorldTest, SameSeedGivesBitIdenticalImages) {
  auto a = MakeWorld();
  auto b = MakeWorld();
  Rng ra(5), rb(5);
  EXPECT_EQ(a->Reset(ra), b->Reset(rb));
  for (int t = 0; t < 20; ++t) {
    ASSERT_EQ(a->Step(Eigen::Vector2d(0.3, 0.9), ra).observation,
              b->Step(Eigen::Vector2d(0.3, 0.9), rb).observation);
  }
}

TEST(PuddleWorldTest, RejectsInvalidOptionsNamingTheField) {
  PuddleWorldOptions o;
  o.step_size = 0.0;
  EXPECT_THAT(PuddleWorld::Create(o).status().message(), HasSubstr("step_size"));
  o = {};
  o.render_size = 10;
  EXPECT_THAT(PuddleWorld::Create(o).status().message(), HasSubstr("render_size"));
  o = {};
  o.blur_sigma_fraction = -0.2;
  EXPECT_THAT(PuddleWorld::Create(o).status().message(), HasSubstr("blur_sigma_fraction"));
}

}  // namespace
}  // namespace reps
