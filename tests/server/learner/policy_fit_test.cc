#include "server/learner/policy_fit.h"

#include <cmath>
#include <string>

#include "Eigen/LU"
#include "gtest/gtest.h"
#include "server/learner/kernels.h"
#include "tests/client/linear_test_policy.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

ActionBounds Bounds() { return {Eigen::VectorXd::Constant(1, -100), Eigen::VectorXd::Constant(1, 100)}; }

Eigen::MatrixXd States(int n, Rng& rng) {
  Eigen::MatrixXd s(n, 2);
  for (int i = 0; i < n; ++i) s.row(i) << rng.Uniform(-M_PI, M_PI), rng.Uniform(-3, 3);
  return s;
}

TEST(PolicyFitTest, VarianceAndWeightChecksNameWhatTheyRefuse) {
  EXPECT_TRUE(CheckVariance(0.5, "noise").ok());
  EXPECT_EQ(std::string(CheckVariance(0.0, "noise").message()),
            "noise must be positive and finite, got 0");
  EXPECT_FALSE(CheckVariance(INFINITY, "noise").ok());
  EXPECT_FALSE(CheckVariance(NAN, "noise").ok());
  const Eigen::Vector3d ok(0.0, 1e308, 1e308);  // zeros allowed; the sum of these overflows
  EXPECT_TRUE(CheckPolicyWeights(ok, "weights:").ok());
  EXPECT_EQ(std::string(CheckPolicyWeights(Eigen::Vector3d::Zero(), "weights:").message()),
            "weights: need finite values >= 0 with a positive sum");
  EXPECT_FALSE(CheckPolicyWeights(Eigen::Vector3d(1.0, -1e-9, 1.0), "w").ok());
  EXPECT_FALSE(CheckPolicyWeights(Eigen::Vector3d(1.0, NAN, 1.0), "w").ok());
  EXPECT_FALSE(CheckPolicyWeights(Eigen::VectorXd(0), "w").ok());
}

TEST(PolicyFitTest, Eq15PosteriorEqualsDenseClosedForm) {
  Rng rng(1);
  auto map = FeatureMap::Create({{true, false}, {0.8, 1.5}, 25, 9});
  ASSERT_TRUE(map.ok());
  const Eigen::MatrixXd s = States(60, rng);
  const Eigen::MatrixXd phi = map->FeaturesBatch(s);
  const Eigen::MatrixXd a = testing::RandomMatrix(60, 1, rng);
  Eigen::VectorXd w = testing::RandomMatrix(60, 1, rng).array().exp();
  w /= w.mean();
  const double prior = 2.0, noise = 0.3;
  auto policy = FitFeaturePolicy(*map, phi, a, w, prior, noise, Bounds());
  ASSERT_TRUE(policy.ok()) << policy.status();
  // Closed form with an explicit dense inverse as the slow reference.
  const double beta = 1.0 / noise, alpha = 1.0 / prior;
  const Eigen::MatrixXd precision =
      beta * phi.transpose() * w.asDiagonal() * phi + alpha * Eigen::MatrixXd::Identity(25, 25);
  const Eigen::MatrixXd s_n = precision.fullPivLu().inverse();
  const Eigen::MatrixXd mean_w = beta * s_n * phi.transpose() * w.asDiagonal() * a;
  const Eigen::MatrixXd& f = policy->covariance_factor();
  EXPECT_LT((f * f.transpose() - s_n).cwiseAbs().maxCoeff(), 1e-10);
  EXPECT_LT((policy->mean_weights() - mean_w).cwiseAbs().maxCoeff(), 1e-9);
  const Eigen::VectorXd phi0 = phi.row(3).transpose();
  EXPECT_NEAR(policy->Variance(s.row(3).transpose()), phi0.dot(s_n * phi0) + noise, 1e-10);
}

TEST(PolicyFitTest, UniformWeightsGiveOrdinaryGpRegression) {
  Rng rng(2);
  const Eigen::MatrixXd s = States(40, rng);
  const Eigen::MatrixXd a = testing::RandomMatrix(40, 1, rng);
  const KernelSpec spec{{true, false}, {0.9, 1.2}, 1.5};
  const double noise = 0.2;
  auto policy = KernelPolicy::Fit(spec, s, a, Eigen::VectorXd::Ones(40), noise, Bounds());
  ASSERT_TRUE(policy.ok()) << policy.status();
  // Ordinary GP regression by a direct dense solve.
  const Eigen::MatrixXd k = GaussianGram(spec, s, s) + noise * Eigen::MatrixXd::Identity(40, 40);
  const Eigen::MatrixXd q = States(5, rng);
  const Eigen::MatrixXd kq = GaussianGram(spec, s, q);
  const Eigen::MatrixXd mean = kq.transpose() * k.fullPivLu().solve(a);
  for (int j = 0; j < 5; ++j) {
    Eigen::VectorXd m;
    double v;
    policy->Evaluate(q.row(j).transpose(), &m, &v);
    EXPECT_NEAR(m(0), mean(j, 0), 1e-9);
    const double var = 1.5 + noise - kq.col(j).dot(k.fullPivLu().solve(kq.col(j)));
    EXPECT_NEAR(v, var, 1e-9);
  }
  // The batch path gives the same numbers.
  Eigen::MatrixXd means;
  Eigen::VectorXd variances;
  policy->EvaluateBatch(q, &means, &variances);
  ASSERT_EQ(means.rows(), 5);
  ASSERT_EQ(variances.size(), 5);
  for (int j = 0; j < 5; ++j) {
    Eigen::VectorXd m;
    double v;
    policy->Evaluate(q.row(j).transpose(), &m, &v);
    EXPECT_NEAR(means(j, 0), m(0), 1e-12);
    EXPECT_NEAR(variances(j), v, 1e-12);
  }
}

TEST(PolicyFitTest, ConcentratedWeightsMakeTheMeanFitThatSubset) {
  // Two interleaved data sets over the same states demand opposite actions (+2 and -2);
  // weights on the first make the policy mean follow +2 (both paths).
  Rng rng(3);
  const Eigen::MatrixXd s1 = States(40, rng);
  Eigen::MatrixXd s(80, 2);
  s << s1, s1;
  Eigen::MatrixXd a(80, 1);
  a << Eigen::VectorXd::Constant(40, 2.0), Eigen::VectorXd::Constant(40, -2.0);
  Eigen::VectorXd w(80);
  w << Eigen::VectorXd::Constant(40, 1.0), Eigen::VectorXd::Constant(40, 1e-6);
  const KernelSpec spec{{true, false}, {0.8, 1.5}, 4.0};
  auto gp = KernelPolicy::Fit(spec, s, a, w, 0.05, Bounds());
  ASSERT_TRUE(gp.ok());
  auto map = FeatureMap::Create({{true, false}, {0.8, 1.5}, 300, 4});
  auto blr = FitFeaturePolicy(*map, map->FeaturesBatch(s), a, w, 4.0, 0.05, Bounds());
  ASSERT_TRUE(blr.ok());
  for (int i = 0; i < 40; i += 7) {
    Eigen::VectorXd m;
    double v;
    gp->Evaluate(s1.row(i).transpose(), &m, &v);
    EXPECT_NEAR(m(0), 2.0, 0.15) << i;
    EXPECT_NEAR(blr->Mean(s1.row(i).transpose())(0), 2.0, 0.3) << i;
  }
  // With uniform weights the two sets cancel.
  auto flat = KernelPolicy::Fit(spec, s, a, Eigen::VectorXd::Ones(80), 0.05, Bounds());
  Eigen::VectorXd m;
  double v;
  flat->Evaluate(s1.row(0).transpose(), &m, &v);
  EXPECT_NEAR(m(0), 0.0, 0.1);
}

TEST(PolicyFitTest, FeaturePolicyApproachesKernelPolicyWithManyFeatures) {
  Rng rng(4);
  const Eigen::MatrixXd s = States(50, rng);
  const Eigen::MatrixXd a = (s.col(0).array().sin() * 3.0).matrix();
  const KernelSpec spec{{true, false}, {1.0, 2.0}, 2.0};
  auto gp = KernelPolicy::Fit(spec, s, a, Eigen::VectorXd::Ones(50), 0.1, Bounds());
  auto map = FeatureMap::Create({{true, false}, {1.0, 2.0}, 2000, 5});
  auto blr = FitFeaturePolicy(*map, map->FeaturesBatch(s), a, Eigen::VectorXd::Ones(50), 2.0,
                              0.1, Bounds());
  ASSERT_TRUE(gp.ok() && blr.ok());
  const Eigen::MatrixXd q = States(10, rng);
  for (int j = 0; j < 10; ++j) {
    Eigen::VectorXd m;
    double v;
    gp->Evaluate(q.row(j).transpose(), &m, &v);
    EXPECT_NEAR(blr->Mean(q.row(j).transpose())(0), m(0), 0.15);
    EXPECT_NEAR(blr->Variance(q.row(j).transpose()), v, 0.15);
  }
}

TEST(PolicyFitTest, WeightedResidualVarianceIsTheWeightedMeanSquareAboutTheMeanPerDim) {
  const testing::LinearTestPolicy policy;  // mean (s0, -s0); its variance plays no part
  Eigen::MatrixXd states(3, 1), actions(3, 2);
  states << 0, 1, -1;
  actions << 1, 0,   // residuals (1, 0): 1
      1, 1,          // (0, 2): 4
      1, 0;          // (2, -1): 5
  const Eigen::Vector3d weights(1, 2, 0.5);
  // By hand: (1 x 1 + 2 x 4 + 0.5 x 5) / (2 dims x 3.5) = 11.5 / 7.
  EXPECT_NEAR(WeightedResidualVariance(policy, states, actions, weights), 11.5 / 7, 1e-14);
  // Only the weights' ratios matter.
  EXPECT_NEAR(WeightedResidualVariance(policy, states, actions, 4 * weights), 11.5 / 7, 1e-14);
}

TEST(PolicyFitTest, RejectsBadVariancesAndShapes) {
  auto map = FeatureMap::Create({{false}, {1.0}, 4, 1});
  const Eigen::MatrixXd phi = Eigen::MatrixXd::Ones(3, 4);
  EXPECT_FALSE(FitFeaturePolicy(*map, phi, Eigen::MatrixXd::Ones(3, 1), Eigen::VectorXd::Ones(3),
                                0.0, 1.0, Bounds()).ok());
  EXPECT_FALSE(FitFeaturePolicy(*map, phi, Eigen::MatrixXd::Ones(2, 1), Eigen::VectorXd::Ones(3),
                                1.0, 1.0, Bounds()).ok());
  EXPECT_FALSE(KernelPolicy::Fit({{false}, {1.0}, 1.0}, Eigen::MatrixXd::Ones(3, 1),
                                 Eigen::MatrixXd::Ones(3, 1), Eigen::VectorXd::Ones(3), -1.0,
                                 Bounds()).ok());
}

}  // namespace
}  // namespace reps
