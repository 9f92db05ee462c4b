#include "client/runtime/gaussian_policy.h"

#include <cmath>

#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

ActionBounds Bounds(double lo, double hi, int dims = 1) {
  return {Eigen::VectorXd::Constant(dims, lo), Eigen::VectorXd::Constant(dims, hi)};
}

GaussianPolicy RandomPolicy(int num, int action_dims, uint64_t seed) {
  auto map = FeatureMap::Create({{true, false}, {0.8, 3.0}, num, seed});
  EXPECT_TRUE(map.ok());
  Rng rng(seed + 1);
  Eigen::MatrixXd w(num, action_dims), f = Eigen::MatrixXd::Zero(num, num);
  for (int i = 0; i < num; ++i) {
    for (int a = 0; a < action_dims; ++a) w(i, a) = rng.Normal();
    for (int j = 0; j <= i; ++j) f(i, j) = 0.1 * rng.Normal();
  }
  auto policy = GaussianPolicy::Create(*map, w, f, 0.3, Bounds(-5, 5, action_dims));
  EXPECT_TRUE(policy.ok()) << policy.status();
  return *std::move(policy);
}

TEST(GaussianPolicyTest, MeanAndVarianceMatchDenseFormulas) {
  const GaussianPolicy p = RandomPolicy(40, 2, 3);
  const Eigen::Vector2d s(1.1, -0.4);
  const Eigen::VectorXd phi = p.features().Features(s);
  const Eigen::MatrixXd cov = p.covariance_factor() * p.covariance_factor().transpose();
  const Eigen::VectorXd mean = p.mean_weights().transpose() * phi;
  const double var = phi.dot(cov * phi) + 0.3;
  EXPECT_LT((p.Mean(s) - mean).norm(), 1e-12);
  EXPECT_NEAR(p.Variance(s), var, 1e-12);
}

TEST(GaussianPolicyTest, BatchMatchesSingleState) {
  const GaussianPolicy p = RandomPolicy(30, 1, 4);
  Eigen::MatrixXd states(7, 2);
  Rng rng(0);
  for (int i = 0; i < 7; ++i) states.row(i) << rng.Uniform(-3, 3), rng.Uniform(-5, 5);
  const Eigen::MatrixXd means = p.MeanBatch(states);
  const Eigen::VectorXd vars = p.VarianceBatch(states);
  for (int i = 0; i < 7; ++i) {
    EXPECT_NEAR(means(i, 0), p.Mean(states.row(i).transpose())(0), 1e-11);
    EXPECT_NEAR(vars(i), p.Variance(states.row(i).transpose()), 1e-11);
  }
}

TEST(GaussianPolicyTest, ExploratoryPolicyIsZeroMeanWithConfiguredStd) {
  auto p = GaussianPolicy::Exploratory(2, Bounds(-30, 30), 10.0);
  ASSERT_TRUE(p.ok());
  EXPECT_TRUE(p->is_exploratory());
  EXPECT_EQ(p->Mean(Eigen::Vector2d(1, 2))(0), 0.0);
  EXPECT_EQ(p->Variance(Eigen::Vector2d(1, 2)), 100.0);
  Rng rng(5);
  double sum = 0, sum2 = 0;
  for (int i = 0; i < 20000; ++i) {
    const double a = p->Sample(Eigen::Vector2d(0, 0), rng).action(0);
    sum += a;
    sum2 += a * a;
  }
  EXPECT_NEAR(sum / 20000, 0.0, 0.25);
  EXPECT_NEAR(std::sqrt(sum2 / 20000), 10.0, 0.2);
}

TEST(GaussianPolicyTest, SampleClipsToBoundsAndSaysSo) {
  auto p = GaussianPolicy::Exploratory(1, Bounds(-1, 1), 50.0);
  ASSERT_TRUE(p.ok());
  Rng rng(8);
  int clipped = 0;
  for (int i = 0; i < 1000; ++i) {
    const ActionSample a = p->Sample(Eigen::VectorXd::Zero(1), rng);
    ASSERT_LE(std::abs(a.action(0)), 1.0);
    if (a.clipped) {
      ++clipped;
      EXPECT_GT(std::abs(a.raw(0)), 1.0);
      EXPECT_EQ(std::abs(a.action(0)), 1.0);
    } else {
      EXPECT_EQ(a.raw(0), a.action(0));
    }
  }
  EXPECT_GT(clipped, 900);  // P(|N(0, 50^2)| > 1) is about 0.98
}

TEST(MeanPolicyTest, SamplesTheClippedMeanWithoutNoise) {
  const auto inner = std::make_shared<GaussianPolicy>(RandomPolicy(30, 2, 4));
  const MeanPolicy mean(inner);
  EXPECT_EQ(mean.state_dim(), 2);
  EXPECT_EQ(mean.action_dim(), 2);
  EXPECT_EQ(mean.bounds().high, inner->bounds().high);
  Rng rng(3);
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector2d s(rng.Normal(), 3.0 * rng.Normal());
    Eigen::VectorXd m;
    double var = -1.0;
    mean.Evaluate(s, &m, &var);
    EXPECT_EQ(var, 0.0);
    EXPECT_EQ(m, inner->Mean(s));
    const ActionSample a = mean.Sample(s, rng);
    EXPECT_EQ(a.stddev, 0.0);
    EXPECT_EQ(a.action, inner->MeanAction(s));  // clipped to the bounds like any draw
  }
}

TEST(GaussianPolicyTest, RejectsInconsistentParameters) {
  auto map = FeatureMap::Create({{false}, {1.0}, 3, 1});
  ASSERT_TRUE(map.ok());
  auto bad_w = GaussianPolicy::Create(*map, Eigen::MatrixXd::Zero(2, 1),
                                      Eigen::MatrixXd::Zero(3, 3), 1.0, Bounds(-1, 1));
  EXPECT_THAT(bad_w.status().message(), HasSubstr("mean_weights: expected 3 x 1"));
  Eigen::MatrixXd upper = Eigen::MatrixXd::Zero(3, 3);
  upper(0, 2) = 1.0;
  auto bad_f = GaussianPolicy::Create(*map, Eigen::MatrixXd::Zero(3, 1), upper, 1.0,
                                      Bounds(-1, 1));
  EXPECT_THAT(bad_f.status().message(), HasSubstr("lower triangular"));
  auto bad_noise = GaussianPolicy::Create(*map, Eigen::MatrixXd::Zero(3, 1),
                                          Eigen::MatrixXd::Zero(3, 3), 0.0, Bounds(-1, 1));
  EXPECT_THAT(bad_noise.status().message(), HasSubstr("noise_variance"));
  Eigen::MatrixXd nan_w = Eigen::MatrixXd::Zero(3, 1);
  nan_w(1, 0) = std::nan("");
  EXPECT_FALSE(GaussianPolicy::Create(*map, nan_w, Eigen::MatrixXd::Zero(3, 3), 1.0,
                                      Bounds(-1, 1)).ok());
  auto bad_bounds = GaussianPolicy::Create(*map, Eigen::MatrixXd::Zero(3, 1),
                                           Eigen::MatrixXd::Zero(3, 3), 1.0, Bounds(1, -1));
  EXPECT_THAT(bad_bounds.status().message(), HasSubstr("low < high"));
}

// The one check for a std that becomes a variance: every std from 1e-150 to 1e150 passes and is a
// usable variance for Exploratory; outside, the message names the field, the value and why.
TEST(CheckNoiseStdTest, AcceptsExactlyTheStdsWhoseSquareIsANormalDouble) {
  for (double sd : {1e-150, 1e-3, 1.0, 30.0, 1e150}) {
    EXPECT_TRUE(CheckNoiseStd("x", sd).ok()) << sd;
    EXPECT_TRUE(std::isnormal(sd * sd)) << sd;  // the slow reference: the square itself
    EXPECT_TRUE(GaussianPolicy::Exploratory(1, Bounds(-1, 1), sd).ok()) << sd;
  }
  const struct {
    double sd;
    const char* message;
  } cases[] = {
      {0.0, "exploration_std is 0; expected a finite value > 0"},
      {-1.0, "exploration_std is -1; expected a finite value > 0"},
      {std::nan(""), "exploration_std is nan; expected a finite value > 0"},
      {1e-300, "exploration_std is 1e-300; its square, a policy's noise variance, is 0; "
               "expected 1e-150 to 1e150"},
      {1e-160, "exploration_std is 1e-160; its square, a policy's noise variance, is below the "
               "smallest normal double"},
      {1e300, "exploration_std is 1e+300; its square, a policy's noise variance, is not a finite "
              "double"},
  };
  for (const auto& c : cases) {
    const absl::Status s = CheckNoiseStd("exploration_std", c.sd);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.sd;
    EXPECT_THAT(s.message(), HasSubstr(c.message));
  }
  // Exploratory names its own argument (before: the variance's "noise_variance" message).
  EXPECT_THAT(GaussianPolicy::Exploratory(1, Bounds(-1, 1), 1e300).status().message(),
              HasSubstr("Exploratory policy: stddev is 1e+300; its square"));
}

}  // namespace
}  // namespace reps
