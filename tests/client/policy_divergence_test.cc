#include "client/runtime/policy_divergence.h"

#include <cmath>
#include <memory>

#include "client/runtime/gaussian_policy.h"
#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/client/linear_test_policy.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

// LinearTestPolicy's mean moved by +1 in the first action dim and its variance halved.
class ShiftedTestPolicy : public testing::LinearTestPolicy {
 public:
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override {
    LinearTestPolicy::Evaluate(s, mean, variance);
    (*mean)(0) += 1.0;
    *variance *= 0.5;
  }
};

// The slow reference: E_p[log p(a) - log q(a)] by Monte Carlo over `draws` draws of p, with
// its standard error.
struct Estimate {
  double mean;
  double standard_error;
};
Estimate MonteCarloKl(const Eigen::VectorXd& mp, double vp, const Eigen::VectorXd& mq, double vq,
                      int draws, Rng& rng) {
  const int d = static_cast<int>(mp.size());
  double sum = 0.0, sum_sq = 0.0;
  for (int k = 0; k < draws; ++k) {
    Eigen::VectorXd a(d);
    for (int j = 0; j < d; ++j) a(j) = mp(j) + std::sqrt(vp) * rng.Normal();
    const double log_p = -0.5 * ((a - mp).squaredNorm() / vp + d * std::log(2 * M_PI * vp));
    const double log_q = -0.5 * ((a - mq).squaredNorm() / vq + d * std::log(2 * M_PI * vq));
    sum += log_p - log_q;
    sum_sq += (log_p - log_q) * (log_p - log_q);
  }
  const double m = sum / draws;
  return {m, std::sqrt((sum_sq / draws - m * m) / draws)};
}

// A feature policy on 30 random features of (angle, velocity) with random mean weights and a
// random lower-triangular covariance factor, actions in [-5, 5].
GaussianPolicy RandomFeaturePolicy(int action_dims, uint64_t seed) {
  auto map = FeatureMap::Create({{true, false}, {0.8, 3.0}, 30, 5});
  EXPECT_TRUE(map.ok());
  Rng rng(seed);
  Eigen::MatrixXd w(30, action_dims), f = Eigen::MatrixXd::Zero(30, 30);
  for (int i = 0; i < 30; ++i) {
    for (int a = 0; a < action_dims; ++a) w(i, a) = rng.Normal();
    for (int j = 0; j <= i; ++j) f(i, j) = 0.1 * rng.Normal();
  }
  const ActionBounds bounds{Eigen::VectorXd::Constant(action_dims, -5),
                            Eigen::VectorXd::Constant(action_dims, 5)};
  auto p = GaussianPolicy::Create(*map, w, f, 0.3, bounds);
  EXPECT_TRUE(p.ok()) << p.status();
  return *std::move(p);
}

TEST(PolicyDivergenceTest, GaussianKlMatchesAHandComputedValue) {
  // d = 2, |mean difference|^2 = 1, variance ratio 2: (2 (2 - 1 - log 2) + 1) / 2.
  const double kl = GaussianKl(Eigen::Vector2d(1, 0), 2.0, Eigen::Vector2d(0, 0), 1.0);
  EXPECT_NEAR(kl, (2 * (1 - std::log(2.0)) + 1) / 2, 1e-14);
  EXPECT_NEAR(GaussianKl(Eigen::Vector2d(0.3, -2), 1.7, Eigen::Vector2d(0.3, -2), 1.7), 0.0,
              1e-15);
}

TEST(PolicyDivergenceTest, GaussianKlMatchesMonteCarlo) {
  Rng rng(17);
  for (int trial = 0; trial < 5; ++trial) {
    const int d = 1 + trial % 3;
    Eigen::VectorXd mp(d), mq(d);
    for (int j = 0; j < d; ++j) {
      mp(j) = rng.Normal();
      mq(j) = rng.Normal();
    }
    const double vp = 0.2 + rng.Uniform(), vq = 0.2 + rng.Uniform();
    const Estimate mc = MonteCarloKl(mp, vp, mq, vq, 200000, rng);
    EXPECT_NEAR(GaussianKl(mp, vp, mq, vq), mc.mean, 5 * mc.standard_error + 1e-12)
        << "trial " << trial;
  }
}

TEST(PolicyDivergenceTest, MeanPolicyKlAveragesOverTheStates) {
  const ShiftedTestPolicy next;
  const testing::LinearTestPolicy previous;
  Eigen::MatrixXd states(2, 1);
  states << 0.0, 1.0;
  // Per state: (2 (1/2 - 1 - log(1/2)) + 1 / (4 + s^2)) / 2.
  const auto per_state = [](double s) {
    return (2 * (0.5 - 1 - std::log(0.5)) + 1 / (4 + s * s)) / 2;
  };
  absl::StatusOr<double> kl = MeanPolicyKl(next, previous, states);
  ASSERT_TRUE(kl.ok()) << kl.status();
  EXPECT_NEAR(*kl, (per_state(0.0) + per_state(1.0)) / 2, 1e-14);
  // The direction matters: KL(previous || next) is another number.
  absl::StatusOr<double> back = MeanPolicyKl(previous, next, states);
  ASSERT_TRUE(back.ok());
  EXPECT_GT(std::abs(*back - *kl), 0.01);
}

TEST(PolicyDivergenceTest, APolicyIsAtZeroFromItselfAndAwayFromTheExploratoryOne) {
  const GaussianPolicy p = RandomFeaturePolicy(1, 6);
  const ActionBounds bounds{Eigen::VectorXd::Constant(1, -5), Eigen::VectorXd::Constant(1, 5)};
  absl::StatusOr<GaussianPolicy> explore = GaussianPolicy::Exploratory(2, bounds, 2.0);
  ASSERT_TRUE(explore.ok());
  Rng rng(7);
  Eigen::MatrixXd states(50, 2);
  for (int i = 0; i < 50; ++i) states.row(i) << rng.Normal(), 2 * rng.Normal();
  absl::StatusOr<double> self = MeanPolicyKl(p, p, states);
  ASSERT_TRUE(self.ok());
  EXPECT_NEAR(*self, 0.0, 1e-12);
  // The slow reference: the per-state formula written out for one action dim.
  double expected = 0.0;
  for (int i = 0; i < 50; ++i) {
    const double m = p.Mean(states.row(i).transpose())(0);
    const double v = p.Variance(states.row(i).transpose());
    expected += 0.5 * (v / 4.0 - 1 - std::log(v / 4.0) + m * m / 4.0);
  }
  absl::StatusOr<double> kl = MeanPolicyKl(p, *explore, states);
  ASSERT_TRUE(kl.ok());
  EXPECT_NEAR(*kl, expected / 50, 1e-12);
}

// Policy::EvaluateBatch: the default row loop and GaussianPolicy's matrix products agree with
// Evaluate.
TEST(PolicyDivergenceTest, EvaluateBatchAgreesWithEvaluate) {
  const testing::LinearTestPolicy linear;
  Eigen::MatrixXd states(3, 1);
  states << -1, 0, 2;
  Eigen::MatrixXd means;
  Eigen::VectorXd variances;
  linear.EvaluateBatch(states, &means, &variances);
  ASSERT_EQ(means.rows(), 3);
  ASSERT_EQ(means.cols(), 2);
  EXPECT_EQ(means(2, 1), -2.0);
  EXPECT_EQ(variances(2), 8.0);
  const GaussianPolicy p = RandomFeaturePolicy(2, 8);
  Rng rng(9);
  Eigen::MatrixXd s2(20, 2);
  for (int i = 0; i < 20; ++i) s2.row(i) << rng.Normal(), 2 * rng.Normal();
  p.EvaluateBatch(s2, &means, &variances);
  for (int i = 0; i < 20; ++i) {
    Eigen::VectorXd m;
    double v;
    p.Evaluate(s2.row(i).transpose(), &m, &v);
    EXPECT_LT((means.row(i).transpose() - m).norm(), 1e-12);
    EXPECT_NEAR(variances(i), v, 1e-12);
  }
}

TEST(PolicyDivergenceTest, RefusesWhatHasNoFiniteKl) {
  const testing::LinearTestPolicy p;
  Eigen::MatrixXd states(3, 1);
  states << -1, 0, 2;
  absl::StatusOr<double> none = MeanPolicyKl(p, p, Eigen::MatrixXd(0, 1));
  EXPECT_EQ(none.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(none.status().message(), HasSubstr("no states"));

  absl::StatusOr<double> wrong_states = MeanPolicyKl(p, p, Eigen::MatrixXd::Zero(3, 2));
  EXPECT_THAT(wrong_states.status().message(), HasSubstr("states 2"));

  const auto shared = std::make_shared<testing::LinearTestPolicy>();
  const MeanPolicy deterministic(shared);
  absl::StatusOr<double> zero_prev = MeanPolicyKl(p, deterministic, states);
  EXPECT_EQ(zero_prev.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(zero_prev.status().message(), HasSubstr("previous policy's variance at state row 0 is 0"));
  absl::StatusOr<double> zero_next = MeanPolicyKl(deterministic, p, states);
  EXPECT_THAT(zero_next.status().message(), HasSubstr("next policy's variance"));

  auto explore = GaussianPolicy::Exploratory(
      1, {Eigen::VectorXd::Constant(1, -1), Eigen::VectorXd::Constant(1, 1)}, 1.0);
  ASSERT_TRUE(explore.ok());
  absl::StatusOr<double> actions = MeanPolicyKl(p, *explore, states);
  EXPECT_THAT(actions.status().message(), HasSubstr("action dims differ: next policy 2"));
}

TEST(PolicyDivergenceTest, WindowActionStatesTakesEveryStepButTheLastObservation) {
  Rollout a, b, empty;
  a.observations = Eigen::MatrixXd(3, 2);
  a.observations << 1, 2, 3, 4, 5, 6;
  a.rewards = Eigen::VectorXd::Zero(2);
  b.observations = Eigen::MatrixXd(2, 2);
  b.observations << 7, 8, 9, 10;
  b.rewards = Eigen::VectorXd::Zero(1);
  empty.observations = Eigen::MatrixXd(1, 2);
  empty.rewards = Eigen::VectorXd(0);
  const Eigen::MatrixXd s = WindowActionStates({a, empty, b});
  Eigen::MatrixXd expected(3, 2);
  expected << 1, 2, 3, 4, 7, 8;
  EXPECT_EQ(s, expected);
  EXPECT_EQ(WindowActionStates({}).rows(), 0);
}

}  // namespace
}  // namespace reps
