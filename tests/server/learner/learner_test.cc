#include "server/learner/learner.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "client/runtime/status_macros.h"
#include "server/learner/kernels.h"
#include "server/learner/policy_fit.h"
#include "server/learner/sparse_policy.h"
#include "server/learner/window.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

LearnerOptions PendulumLikeOptions(int features, bool search) {
  LearnerOptions o;
  o.state_dim = 2;
  o.periodic = {true, false};
  o.action_bounds = {Eigen::VectorXd::Constant(1, -5), Eigen::VectorXd::Constant(1, 5)};
  o.gamma = 0.95;
  o.num_features_value = o.num_features_embedding = o.num_features_policy = features;
  o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = search;
  o.search_sweeps = 1;
  return o;
}

std::string Message(const absl::Status& s) { return std::string(s.message()); }

// A warm-started policy search: every searched bandwidth within `limit` of its start, while an
// unheld search on the same data (the contrast that makes the check able to fail) moves at least
// one of them further than 1.5 times the limit.
void ExpectHeldWithinStepLimit(const std::vector<double>& start,
                               const std::vector<double>& searched,
                               const std::vector<double>& unheld, double limit) {
  ASSERT_EQ(searched.size(), start.size());
  ASSERT_EQ(unheld.size(), start.size());
  bool unheld_moves_further = false;
  for (std::size_t g = 0; g < start.size(); ++g) {
    EXPECT_LE(searched[g], start[g] * limit * (1 + 1e-12)) << g;
    EXPECT_GE(searched[g], start[g] / limit * (1 - 1e-12)) << g;
    unheld_moves_further |= std::abs(std::log(unheld[g] / start[g])) > std::log(limit) * 1.5;
  }
  EXPECT_TRUE(unheld_moves_further);
}

// A one-step problem where only the action matters: draws N(0, draw_std^2) applied clipped to
// +-5, r = -(a - target)^2 for the applied a, s' = s + small noise. With record_draws the
// roll-outs carry the draws (raw_actions).
std::vector<Rollout> BanditRollouts(int count, uint64_t seed, double draw_std = 2.0,
                                    double target = 2.0, bool record_draws = false) {
  Rng rng(seed);
  std::vector<Rollout> out;
  for (int k = 0; k < count; ++k) {
    const int steps = 10;
    Rollout r;
    r.observations.resize(steps + 1, 1);
    r.actions.resize(steps, 1);
    if (record_draws) r.raw_actions.resize(steps, 1);
    r.rewards.resize(steps);
    double s = rng.Uniform(-1, 1);
    r.observations(0, 0) = s;
    for (int t = 0; t < steps; ++t) {
      const double draw = rng.Normal(0.0, draw_std);
      const double a = std::clamp(draw, -5.0, 5.0);
      r.actions(t, 0) = a;
      if (record_draws) r.raw_actions(t, 0) = draw;
      r.rewards(t) = -(a - target) * (a - target);
      s = std::clamp(s + 0.1 * rng.Normal(), -1.0, 1.0);
      r.observations(t + 1, 0) = s;
    }
    out.push_back(std::move(r));
  }
  return out;
}

// The learner layout of BanditRollouts: one state dim, one action in [-5, 5], 50 features.
LearnerOptions BanditOptions() {
  LearnerOptions o;
  o.state_dim = 1;
  o.periodic = {false};
  o.action_bounds = {Eigen::VectorXd::Constant(1, -5), Eigen::VectorXd::Constant(1, 5)};
  o.gamma = 0.9;
  o.num_features_value = o.num_features_embedding = o.num_features_policy = 50;
  return o;
}

// A diverged worker's observation (any finite float) is one far-away state, not a poisoned
// update: before DetCos reduced large arguments, a phase above about 1e17 gave features of
// 1e35 and an observation of 1e20 failed the embedding's Cholesky (the service's iteration then
// published nothing for as long as the roll-out stayed in the window).
TEST(LearnerTest, AHugeFiniteObservationInTheWindowStillGivesAPolicy) {
  for (bool search : {false, true}) {
    for (double huge : {1e20, -3e38}) {
      LearnerOptions o = BanditOptions();
      o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = search;
      std::vector<Rollout> window = BanditRollouts(20, 1);
      window[3].observations(4, 0) = huge;
      auto learner = Learner::Create(o);
      ASSERT_TRUE(learner.ok()) << learner.status();
      auto result = learner->Update(window);
      ASSERT_TRUE(result.ok()) << "search " << search << ", observation " << huge << ": "
                               << result.status();
      ASSERT_TRUE(result->feature_policy.has_value());
      EXPECT_TRUE(result->feature_policy->mean_weights().allFinite());
      EXPECT_TRUE(result->feature_policy->covariance_factor().allFinite());
      EXPECT_LE(result->diagnostics.dual.kl, o.epsilon * 1.01);
      EXPECT_TRUE(result->weights.allFinite());
    }
  }
}

// REPS does not depend on the rewards' unit: rewards times c give eta times c and the same
// weights, so the same policy. Before the dual's eta bounds moved with the rewards' range,
// rewards in units of 1e-9 pinned eta at 1e-8 with the KL at 0.21 instead of 0.5 (an update
// that hardly moved, reported as feasible), and rewards in units of 1e10 found no feasible
// solution at all.
TEST(LearnerTest, TheUpdateDoesNotDependOnTheRewardsUnit) {
  for (bool search : {false, true}) {
    LearnerOptions o = BanditOptions();
    o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = search;
    const std::vector<Rollout> window = BanditRollouts(20, 1);
    auto reference_learner = Learner::Create(o);
    ASSERT_TRUE(reference_learner.ok()) << reference_learner.status();
    auto reference = reference_learner->Update(window);
    ASSERT_TRUE(reference.ok()) << reference.status();
    ASSERT_TRUE(reference->feature_policy.has_value());
    const Eigen::MatrixXd& ref_mean = reference->feature_policy->mean_weights();
    for (double unit : {1e-9, 1e-5, 1e5, 1e10, 1e60}) {
      std::vector<Rollout> scaled = window;
      for (Rollout& r : scaled) r.rewards *= unit;
      auto learner = Learner::Create(o);
      ASSERT_TRUE(learner.ok()) << learner.status();
      auto result = learner->Update(scaled);
      ASSERT_TRUE(result.ok()) << result.status();
      const DualSolution& dual = result->diagnostics.dual;
      ASSERT_TRUE(dual.feasible) << "search " << search << ", unit " << unit << ": "
                                 << dual.message;
      EXPECT_NEAR(dual.kl, reference->diagnostics.dual.kl, 1e-6) << unit;
      EXPECT_NEAR(dual.eta / unit, reference->diagnostics.dual.eta,
                  1e-8 * reference->diagnostics.dual.eta)
          << unit;
      ASSERT_TRUE(result->feature_policy.has_value());
      EXPECT_LE((result->feature_policy->mean_weights() - ref_mean).norm(), 1e-9 * ref_mean.norm())
          << "search " << search << ", unit " << unit;
    }
  }
}

TEST(LearnerTest, ThePolicyNoiseFloorFollowsANarrowActionRange) {
  LearnerOptions o = BanditOptions();  // +-5
  EXPECT_EQ(o.PolicyNoiseFloor(), 1e-4);
  o.action_bounds = {Eigen::VectorXd::Constant(1, -1), Eigen::VectorXd::Constant(1, 1)};
  EXPECT_EQ(o.PolicyNoiseFloor(), 1e-4);  // sd 0.01 for every range of +-1 or wider
  o.action_bounds = {Eigen::Vector2d(-5e-6, -1e-6), Eigen::Vector2d(5e-6, 1e-6)};
  EXPECT_NEAR(o.PolicyNoiseFloor(), 1e-4 * 25e-12, 1e-30);  // the largest half range, 5e-6
  o.min_policy_noise_variance = 25.0;  // given: used as it is
  EXPECT_EQ(o.PolicyNoiseFloor(), 25.0);
}

// Nor does the policy search depend on the actions' unit, among ranges narrower than +-1 where
// the noise floor is the same share of the range (for wider ones it stays at sd 0.01, so a
// search that reaches the floor may differ). With the floor at 1e-4 whatever the range,
// actions in units of 1e-6 (bounds +-5e-6) had a floor 4e6 times their range squared and the
// policy's mean came out 2e-5 of the reference's.
TEST(LearnerTest, ThePolicyDoesNotDependOnTheActionsUnit) {
  auto update_in_unit = [](double unit) -> absl::StatusOr<UpdateResult> {
    LearnerOptions o = BanditOptions();
    o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = true;
    o.action_bounds = {o.action_bounds.low * unit, o.action_bounds.high * unit};
    std::vector<Rollout> window = BanditRollouts(20, 1);
    for (Rollout& r : window) r.actions *= unit;
    ASSIGN_OR_RETURN(Learner learner, Learner::Create(o));
    return learner.Update(window);
  };
  const double reference_unit = 0.1;  // bounds +-0.5
  auto reference = update_in_unit(reference_unit);
  ASSERT_TRUE(reference.ok()) << reference.status();
  ASSERT_TRUE(reference->feature_policy.has_value());
  for (double unit : {1e-6, 1e-3}) {
    auto result = update_in_unit(unit);
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_TRUE(result->feature_policy.has_value());
    EXPECT_NEAR(result->diagnostics.dual.eta, reference->diagnostics.dual.eta,
                1e-9 * reference->diagnostics.dual.eta);  // the dual does not see the actions
    const double ratio = unit / reference_unit;
    EXPECT_NEAR(result->diagnostics.hyper.policy_noise_variance / (ratio * ratio),
                reference->diagnostics.hyper.policy_noise_variance,
                1e-6 * reference->diagnostics.hyper.policy_noise_variance)
        << unit;
    for (double s : {-0.8, -0.3, 0.3, 0.8}) {
      const Eigen::VectorXd state = Eigen::VectorXd::Constant(1, s);
      const double expected = reference->feature_policy->Mean(state)(0) / reference_unit;
      EXPECT_NEAR(result->feature_policy->Mean(state)(0) / unit, expected,
                  1e-6 * std::abs(expected))
          << "unit " << unit << ", state " << s;
    }
  }
}

TEST(LearnerTest, MovesThePolicyTowardsTheRewardedActionWithinTheKlBound) {
  LearnerOptions o = BanditOptions();
  for (bool search : {false, true}) {
    o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = search;
    auto learner = Learner::Create(o);
    ASSERT_TRUE(learner.ok()) << learner.status();
    auto result = learner->Update(BanditRollouts(20, 1));
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_NE(result->policy, nullptr) << result->diagnostics.dual.message;
    ASSERT_TRUE(result->feature_policy.has_value());
    EXPECT_NEAR(result->diagnostics.dual.kl, 0.5, 0.05);
    // The data's actions have mean 0; reweighting by exp(delta / eta) favours a near 2.
    for (double s : {-0.5, 0.0, 0.5}) {
      const double mean = result->feature_policy->Mean(Eigen::VectorXd::Constant(1, s))(0);
      EXPECT_GT(mean, 0.5) << "state " << s << " search " << search;
      EXPECT_LT(mean, 3.0) << "state " << s << " search " << search;
    }
    // Heavier weights where the action was close to 2.
    const auto& w = result->weights;
    EXPECT_NEAR(w.mean(), 1.0, 1e-9);
    EXPECT_LT(result->diagnostics.dual.ess, 200.0);
  }
}

TEST(LearnerTest, HaltonDrawsChangeTheLearnersOwnMapsOnly) {
  LearnerOptions o = BanditOptions();
  o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = false;
  const std::vector<Rollout> data = BanditRollouts(20, 1);
  auto iid = Learner::Create(o);
  ASSERT_TRUE(iid.ok());
  auto r_iid = iid->Update(data);
  ASSERT_TRUE(r_iid.ok()) << r_iid.status();
  for (int which = 0; which < 2; ++which) {
    LearnerOptions h = o;
    (which == 0 ? h.value_feature_draw : h.embedding_feature_draw) = FeatureDraw::kHaltonPaired;
    auto halton = Learner::Create(h);
    ASSERT_TRUE(halton.ok()) << halton.status();
    auto r = halton->Update(data);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_TRUE(r->feature_policy && r_iid->feature_policy);
    // Another V (or another embedding of it) weighs the samples differently ...
    EXPECT_GT((r->weights - r_iid->weights).cwiseAbs().maxCoeff(), 1e-6) << which;
    // ... while the policy's map, which workers rebuild from its spec, is the same iid map.
    EXPECT_EQ(r->feature_policy->features().fingerprint(),
              r_iid->feature_policy->features().fingerprint());
    EXPECT_EQ(r->feature_policy->features().spec().draw, FeatureDraw::kIid);
    EXPECT_NEAR(r->diagnostics.dual.kl, 0.5, 0.05);
    EXPECT_GT(r->feature_policy->Mean(Eigen::VectorXd::Zero(1))(0), 0.5);
  }
}

TEST(LearnerTest, RefusesHaltonDrawsBeyondTheirDims) {
  LearnerOptions o = BanditOptions();
  o.state_dim = 4;
  o.periodic = {true, true, false, false};  // 6 transformed dims: V fits, with 7 actions not
  o.action_bounds = {Eigen::VectorXd::Constant(7, -5), Eigen::VectorXd::Constant(7, 5)};
  o.value_feature_draw = FeatureDraw::kHaltonPaired;
  EXPECT_TRUE(o.Validate().ok()) << o.Validate();
  o.embedding_feature_draw = FeatureDraw::kHaltonPaired;
  EXPECT_THAT(Message(o.Validate()),
              HasSubstr("embedding_feature_draw = halton: kHaltonPaired needs at most 12 "
                        "transformed input dims (one per non-periodic dim, two per periodic "
                        "dim), got 13"));
  o.embedding_feature_draw = FeatureDraw::kIid;
  o.value_feature_draw = static_cast<FeatureDraw>(7);
  EXPECT_THAT(Message(o.Validate()), HasSubstr("value_feature_draw is 7; unknown"));
}

TEST(LearnerTest, FitsThePolicyToTheGaussianDrawsNotTheClippedActions) {
  LearnerOptions o = BanditOptions();
  o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = false;
  // The same prior and noise for every fit (by default they start from the policy targets'
  // mean square, which differs between draws and clipped actions).
  o.hyper.policy_prior_variance = 25.0;
  o.hyper.policy_noise_variance = 1.0;
  // Draws of N(0, 4^2) rewarded by how close the applied action is to the bound 5: the
  // draws beyond 5 all earn the best reward.
  const std::vector<Rollout> with_draws =
      BanditRollouts(20, 2, /*draw_std=*/4.0, /*target=*/5.0, /*record_draws=*/true);
  std::vector<Rollout> without = with_draws;
  for (Rollout& r : without) r.raw_actions.resize(0, 0);
  LearnerOptions applied = o;
  applied.fit_policy_to_draws = false;
  auto a = Learner::Create(o), b = Learner::Create(applied), c = Learner::Create(o);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  auto ra = a->Update(with_draws), rb = b->Update(with_draws), rc = c->Update(without);
  ASSERT_TRUE(ra.ok() && rb.ok() && rc.ok());
  ASSERT_TRUE(ra->feature_policy && rb->feature_policy && rc->feature_policy);
  // The dual sees the applied actions only: the same weights all three times.
  EXPECT_EQ(ra->weights, rb->weights);
  EXPECT_EQ(ra->weights, rc->weights);
  // fit_policy_to_draws = false is exactly the fit of a window that carries no draws.
  EXPECT_EQ(rb->feature_policy->mean_weights(), rc->feature_policy->mean_weights());
  EXPECT_EQ(rb->feature_policy->noise_variance(), rc->feature_policy->noise_variance());
  // Fitted to the draws, the mean follows the rewarded draws beyond the bound instead of
  // counting them as the bound: over the data, weighted as the fit weighs them, the mean policy
  // is higher by about the difference of the weighted targets' means (draws - clipped).
  double sw = 0, draws = 0, clipped = 0, mean_a = 0, mean_b = 0;
  int i = 0;
  for (const Rollout& r : with_draws) {
    for (int t = 0; t < r.steps(); ++t, ++i) {
      const double w = ra->weights(i);
      const Eigen::VectorXd x = r.observations.row(t).transpose();
      sw += w;
      draws += w * r.raw_actions(t, 0);
      clipped += w * r.actions(t, 0);
      mean_a += w * ra->feature_policy->Mean(x)(0);
      mean_b += w * rb->feature_policy->Mean(x)(0);
    }
  }
  const double target_gap = (draws - clipped) / sw;
  ASSERT_GT(target_gap, 0.2);  // the data do make the point
  EXPECT_NEAR((mean_a - mean_b) / sw, target_gap, 0.5 * target_gap);
}

TEST(LearnerTest, SameSeedAndDataGiveBitIdenticalPolicies) {
  const auto w1 = testing::PendulumRollouts(12, 3, 0.95, 60);
  const auto w2 = testing::PendulumRollouts(12, 4, 0.95, 60);
  for (LearnerMethod method : {LearnerMethod::kFeatures, LearnerMethod::kExact}) {
    SCOPED_TRACE(method == LearnerMethod::kExact ? "exact" : "features");
    LearnerOptions o = PendulumLikeOptions(60, true);
    o.method = method;
    auto a = Learner::Create(o), b = Learner::Create(o);
    ASSERT_TRUE(a.ok() && b.ok());
    for (const auto* window : {&w1, &w2}) {
      auto ra = a->Update(*window), rb = b->Update(*window);
      ASSERT_TRUE(ra.ok() && rb.ok());
      ASSERT_NE(ra->policy, nullptr) << ra->diagnostics.dual.message;
      EXPECT_EQ(ra->diagnostics.dual.eta, rb->diagnostics.dual.eta);
      EXPECT_EQ(ra->weights, rb->weights);
      for (double th : {-2.0, 0.3, 2.5}) {
        Eigen::VectorXd ma, mb;
        double va, vb;
        ra->policy->Evaluate(Eigen::Vector2d(th, 0.7), &ma, &va);
        rb->policy->Evaluate(Eigen::Vector2d(th, 0.7), &mb, &vb);
        EXPECT_EQ(std::memcmp(ma.data(), mb.data(), sizeof(double)), 0);
        EXPECT_EQ(std::memcmp(&va, &vb, sizeof(double)), 0);
      }
      if (method == LearnerMethod::kFeatures) {
        EXPECT_EQ(ra->feature_policy->mean_weights(), rb->feature_policy->mean_weights());
        EXPECT_EQ(ra->feature_policy->covariance_factor(),
                  rb->feature_policy->covariance_factor());
      }
    }
  }
}

TEST(LearnerTest, ExactPathGivesAKernelPolicyAndNoFeaturePolicy) {
  LearnerOptions o = PendulumLikeOptions(40, false);
  o.method = LearnerMethod::kExact;
  auto learner = Learner::Create(o);
  ASSERT_TRUE(learner.ok());
  auto result = learner->Update(testing::PendulumRollouts(12, 5, 0.95, 60));
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_NE(result->policy, nullptr) << result->diagnostics.dual.message;
  EXPECT_FALSE(result->feature_policy.has_value());
  EXPECT_NEAR(result->diagnostics.dual.kl, 0.5, 0.05);
}

TEST(LearnerTest, FeaturesExactDualSolvesTheExactDualAndShipsAFeaturePolicy) {
  // kFeaturesExactDual: the update's dual is the exact method's (bit for bit, with the same
  // hyper-parameters), the searches are the features' (the same choices as kFeatures), and
  // the policy is a feature policy fitted to the exact dual's weights.
  const auto window = testing::PendulumRollouts(12, 5, 0.95, 60);
  for (const bool search : {false, true}) {
    SCOPED_TRACE(search ? "searched" : "fixed hyper-parameters");
    LearnerOptions o = PendulumLikeOptions(40, search);
    o.optimize_policy = false;  // the policy search depends on the weights, which differ
    o.method = LearnerMethod::kFeatures;
    auto features = Learner::Create(o);
    o.method = LearnerMethod::kExact;
    auto exact = Learner::Create(o);
    o.method = LearnerMethod::kFeaturesExactDual;
    auto mixed = Learner::Create(o);
    ASSERT_TRUE(features.ok() && exact.ok() && mixed.ok()) << mixed.status();
    auto rf = features->Update(window), re = exact->Update(window), rm = mixed->Update(window);
    ASSERT_TRUE(rf.ok() && re.ok() && rm.ok()) << rm.status();
    ASSERT_TRUE(rm->diagnostics.dual.feasible) << rm->diagnostics.dual.message;
    EXPECT_EQ(rm->diagnostics.hyper.value_bandwidths, rf->diagnostics.hyper.value_bandwidths);
    EXPECT_EQ(rm->diagnostics.hyper.action_bandwidths, rf->diagnostics.hyper.action_bandwidths);
    EXPECT_EQ(rm->diagnostics.hyper.embedding_regularizer,
              rf->diagnostics.hyper.embedding_regularizer);
    if (!search) {
      EXPECT_EQ(rm->diagnostics.dual_dimension, re->diagnostics.dual_dimension);
      EXPECT_EQ(rm->diagnostics.dual.eta, re->diagnostics.dual.eta);
      EXPECT_EQ(rm->weights, re->weights);
    }
    EXPECT_NE(rm->diagnostics.dual.eta, rf->diagnostics.dual.eta);
    ASSERT_TRUE(rm->feature_policy.has_value());
    EXPECT_FALSE(re->feature_policy.has_value());
    ASSERT_TRUE(rf->feature_policy.has_value());
    // The same policy map (seed, bandwidths), other weights.
    EXPECT_EQ(rm->feature_policy->features().fingerprint(),
              rf->feature_policy->features().fingerprint());
    EXPECT_NE(rm->feature_policy->mean_weights(), rf->feature_policy->mean_weights());
  }
  LearnerOptions bad = PendulumLikeOptions(40, false);
  bad.method = LearnerMethod::kFeaturesExactDual;
  bad.pca = true;
  absl::Status st = bad.Validate();
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(st), HasSubstr("rff-exact-dual needs pca off"));
  bad.pca = false;
  bad.method = static_cast<LearnerMethod>(12);
  EXPECT_THAT(Message(bad.Validate()),
              HasSubstr("method 12 is unknown (0: rff, 1: exact, 2: rff-exact-dual, "
                        "3: subsample, 4: nystrom-dual, 5: rbf-grid, 6: spgp, 7: plv, "
                        "8: sparse-gp)"));
}

// One list of methods: the enumerators in declaration order without gaps (so a new one
// inserted before kSparseRegression and left out of the list fails here), each accepted by Validate
// and its name parsing back to it; other names are refused with the valid ones.
TEST(LearnerTest, EveryMethodIsListedAndItsNameParsesBack) {
  const int n = static_cast<int>(std::size(kAllLearnerMethods));
  EXPECT_EQ(n, static_cast<int>(LearnerMethod::kSparseRegression) + 1);
  for (int i = 0; i < n; ++i) {
    const LearnerMethod m = kAllLearnerMethods[i];
    EXPECT_EQ(static_cast<int>(m), i);
    absl::StatusOr<LearnerMethod> back = ParseLearnerMethod(LearnerMethodName(m));
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(*back, m);
    LearnerOptions o = PendulumLikeOptions(40, false);
    o.method = m;
    if (m == LearnerMethod::kSubsample) o.subsample_transitions = 20;
    EXPECT_TRUE(o.Validate().ok()) << LearnerMethodName(m) << ": " << o.Validate();
  }
  EXPECT_THAT(Message(ParseLearnerMethod("kernel").status()),
              HasSubstr("method 'kernel' is not valid; valid: rff, exact, rff-exact-dual, "
                        "subsample, nystrom-dual, rbf-grid, spgp, plv, sparse-gp"));
  EXPECT_FALSE(ParseLearnerMethod("").ok());
  EXPECT_FALSE(ParseLearnerMethod("RFF").ok());
}

TEST(LearnerTest, PcaProjectionShrinksTheDualAndReportsPhases) {
  const auto window = testing::PendulumRollouts(12, 6, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(150, false);
  auto plain = Learner::Create(o);
  o.pca = true;
  auto pca = Learner::Create(o);
  auto rp = plain->Update(window), rq = pca->Update(window);
  ASSERT_TRUE(rp.ok() && rq.ok());
  EXPECT_LT(rq->diagnostics.dual_dimension, rp->diagnostics.dual_dimension);
  EXPECT_GT(rq->diagnostics.dual_dimension, 0);
  const PhaseSeconds& t = rp->diagnostics.seconds;
  EXPECT_GT(t.total, 0.0);
  EXPECT_GE(t.total, t.embedding + t.dual + t.policy);
  EXPECT_EQ(rp->diagnostics.num_transitions, CountTransitions(window));
  EXPECT_EQ(rp->diagnostics.num_rollouts, 12);
}

TEST(LearnerTest, ValueBasisComponentsCapsTheDualOnBothPaths) {
  const auto window = testing::PendulumRollouts(12, 6, 0.95, 60);
  for (const LearnerMethod method : {LearnerMethod::kFeatures, LearnerMethod::kExact}) {
    LearnerOptions o = PendulumLikeOptions(150, false);
    o.method = method;
    auto plain = Learner::Create(o);
    o.value_basis_components = 7;
    auto capped = Learner::Create(o);
    auto rp = plain->Update(window), rc = capped->Update(window);
    ASSERT_TRUE(rp.ok() && rc.ok());
    ASSERT_GT(rp->diagnostics.dual_dimension, 7);
    EXPECT_EQ(rc->diagnostics.dual_dimension, 7);
  }
}

TEST(LearnerTest, UpdateValueBasisRatioRefinesOnlyTheUpdatesDual) {
  // V's bandwidths searched (on the default cut basis), the update's dual on a finer one: the
  // search's choices are those without the option, the dual has more directions, and a ratio
  // equal to the search's gives the plain update bit for bit.
  const auto window = testing::PendulumRollouts(12, 8, 0.95, 60);
  for (const LearnerMethod method : {LearnerMethod::kFeatures, LearnerMethod::kExact}) {
    LearnerOptions o = PendulumLikeOptions(150, false);
    o.method = method;
    o.optimize_value_bandwidths = true;
    o.update_value_basis_ratio = 0.0;  // off (the default is a finer cut)
    auto plain = Learner::Create(o);
    o.update_value_basis_ratio = o.value_basis_ratio;
    auto same = Learner::Create(o);
    o.update_value_basis_ratio = 1e-12;
    auto fine = Learner::Create(o);
    ASSERT_TRUE(plain.ok() && same.ok() && fine.ok());
    auto rp = plain->Update(window), rs = same->Update(window), rf = fine->Update(window);
    ASSERT_TRUE(rp.ok() && rs.ok() && rf.ok()) << rf.status();
    EXPECT_EQ(rf->diagnostics.hyper.value_bandwidths, rp->diagnostics.hyper.value_bandwidths);
    EXPECT_GT(rf->diagnostics.dual_dimension, rp->diagnostics.dual_dimension);
    EXPECT_NE(rf->diagnostics.dual.eta, rp->diagnostics.dual.eta);
    EXPECT_EQ(rs->diagnostics.dual_dimension, rp->diagnostics.dual_dimension);
    EXPECT_EQ(rs->diagnostics.dual.eta, rp->diagnostics.dual.eta);
    EXPECT_EQ(rs->weights, rp->weights);
  }
}

TEST(LearnerTest, AnInfeasibleFinerUpdateBasisFallsBackToTheSearchBasis) {
  // A small window on the exact path: with every direction kept (the default 1e-16) the dual's
  // constraints cannot be met within KL 0.5. The update then solves on V's search basis and is
  // the update without the option, bit for bit.
  const auto window = testing::PendulumRollouts(12, 3, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.method = LearnerMethod::kExact;
  // The paper's two folds for V's search (the default), pinned: the bandwidths they pick on
  // this window make the fine dual infeasible; ten folds pick a V whose fine dual is feasible.
  o.value_cv_folds = 2;
  ASSERT_EQ(o.update_value_basis_ratio, 1e-16);
  auto fine = Learner::Create(o);
  o.update_value_basis_ratio = 0.0;
  auto plain = Learner::Create(o);
  ASSERT_TRUE(fine.ok() && plain.ok());
  auto rf = fine->Update(window), rp = plain->Update(window);
  ASSERT_TRUE(rf.ok() && rp.ok());
  ASSERT_NE(rp->policy, nullptr) << rp->diagnostics.dual.message;
  EXPECT_FALSE(rp->diagnostics.update_basis_fallback);
  EXPECT_TRUE(rf->diagnostics.update_basis_fallback);
  ASSERT_NE(rf->policy, nullptr) << rf->diagnostics.dual.message;
  EXPECT_EQ(rf->diagnostics.dual_dimension, rp->diagnostics.dual_dimension);
  EXPECT_EQ(rf->diagnostics.dual.eta, rp->diagnostics.dual.eta);
  EXPECT_EQ(rf->weights, rp->weights);

  // The fine basis is what fails here: a learner with the fine cut for its searches and its
  // update alike (so nothing to fall back to) finds no feasible dual on this window.
  o.value_basis_ratio = 1e-16;
  auto all_fine = Learner::Create(o);
  ASSERT_TRUE(all_fine.ok());
  auto ra = all_fine->Update(window);
  ASSERT_TRUE(ra.ok());
  EXPECT_EQ(ra->policy, nullptr);
  EXPECT_FALSE(ra->diagnostics.update_basis_fallback);
}

TEST(LearnerTest, AnInfeasibleExactDualFallsBackToTheFeaturesSearchBasis) {
  // kFeaturesExactDual on a small window whose exact dual (every direction kept) cannot meet
  // KL 0.5: the update then solves the features' dual on V's search basis, which is what
  // kFeatures without the finer update basis solves, bit for bit, and still ships a feature
  // policy.
  const auto window = testing::PendulumRollouts(8, 3, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.value_cv_folds = 2;
  o.method = LearnerMethod::kFeaturesExactDual;
  auto mixed = Learner::Create(o);
  o.method = LearnerMethod::kFeatures;
  o.update_value_basis_ratio = 0.0;
  auto plain = Learner::Create(o);
  ASSERT_TRUE(mixed.ok() && plain.ok());
  auto rm = mixed->Update(window), rp = plain->Update(window);
  ASSERT_TRUE(rm.ok() && rp.ok());
  ASSERT_TRUE(rm->diagnostics.update_basis_fallback)
      << "the exact dual was feasible on this window; the test needs another";
  EXPECT_FALSE(rp->diagnostics.update_basis_fallback);
  EXPECT_EQ(rm->diagnostics.dual_dimension, rp->diagnostics.dual_dimension);
  EXPECT_EQ(rm->diagnostics.dual.eta, rp->diagnostics.dual.eta);
  EXPECT_EQ(rm->weights, rp->weights);
  EXPECT_TRUE(rm->feature_policy.has_value());
}

TEST(LearnerTest, ExactMethodsRefuseAWindowAboveMaxExactTransitions) {
  // The exact methods' n x n build is refused above the cap, before any work, with the count and
  // the field in the message; at the cap it runs, and the features method ignores the cap.
  const auto window = testing::PendulumRollouts(6, 5, 0.95, 60);
  const int n = CountTransitions(window);
  ASSERT_GT(n, 20);
  for (LearnerMethod m : {LearnerMethod::kExact, LearnerMethod::kFeaturesExactDual}) {
    LearnerOptions o = PendulumLikeOptions(40, false);
    o.method = m;
    o.max_exact_transitions = n - 1;
    auto refusing = Learner::Create(o);
    ASSERT_TRUE(refusing.ok()) << refusing.status();
    const auto refused = refusing->Update(window);
    ASSERT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument)
        << LearnerMethodName(m) << ": " << refused.status();
    EXPECT_THAT(Message(refused.status()),
                HasSubstr(absl::StrCat("window: ", n, " transitions, more than "
                                       "max_exact_transitions = ", n - 1)));
    EXPECT_THAT(Message(refused.status()),
                HasSubstr(absl::StrCat("method = ", LearnerMethodName(m))));
    EXPECT_EQ(refusing->updates(), 0);
    o.max_exact_transitions = n;
    auto at_cap = Learner::Create(o);
    ASSERT_TRUE(at_cap.ok());
    EXPECT_TRUE(at_cap->Update(window).ok()) << LearnerMethodName(m);
  }
  LearnerOptions o = PendulumLikeOptions(40, false);
  o.max_exact_transitions = 1;
  auto features = Learner::Create(o);
  ASSERT_TRUE(features.ok());
  EXPECT_TRUE(features->Update(window).ok());
  o.max_exact_transitions = -1;
  EXPECT_THAT(Message(Learner::Create(o).status()),
              HasSubstr("max_exact_transitions must be >= 0 (0: no cap), got -1"));
}

TEST(LearnerTest, SubsampleIsTheExactMethodOnARandomSubsetOfTheWindow) {
  // Sec. 3.3's sub-sampling baseline: with at least the window's transitions it is the exact
  // method; with fewer, each update uses that many (its weights, its diagnostics), drawn by the
  // learner's seed, and the exact cap counts them, not the window.
  const auto window = testing::PendulumRollouts(12, 5, 0.95, 60);
  const int n = CountTransitions(window);
  ASSERT_GT(n, 100);
  LearnerOptions o = PendulumLikeOptions(40, false);
  o.method = LearnerMethod::kExact;
  auto exact = Learner::Create(o);
  o.method = LearnerMethod::kSubsample;
  o.subsample_transitions = n;
  auto all = Learner::Create(o);
  ASSERT_TRUE(exact.ok() && all.ok()) << all.status();
  auto re = exact->Update(window), ra = all->Update(window);
  ASSERT_TRUE(re.ok() && ra.ok()) << ra.status();
  EXPECT_EQ(ra->weights, re->weights);
  EXPECT_EQ(ra->diagnostics.dual.eta, re->diagnostics.dual.eta);

  const int m = n / 2;
  o.subsample_transitions = m;
  o.max_exact_transitions = m;  // counts the subset: runs although the window has n > m
  auto a = Learner::Create(o), b = Learner::Create(o);
  o.seed = 2;
  auto other = Learner::Create(o);
  ASSERT_TRUE(a.ok() && b.ok() && other.ok());
  auto r1 = a->Update(window), r2 = b->Update(window), r3 = other->Update(window);
  ASSERT_TRUE(r1.ok() && r2.ok() && r3.ok()) << r1.status();
  ASSERT_NE(r1->policy, nullptr) << r1->diagnostics.dual.message;
  EXPECT_FALSE(r1->feature_policy.has_value());
  EXPECT_EQ(r1->weights.size(), m);
  EXPECT_EQ(r1->diagnostics.num_transitions, m);
  EXPECT_LT(r1->diagnostics.num_rollouts, 13);
  EXPECT_NEAR(r1->diagnostics.dual.kl, 0.5, 0.05);
  EXPECT_EQ(r1->weights, r2->weights);  // the learner's seed draws the subset
  EXPECT_NE(r1->diagnostics.mean_reward, r3->diagnostics.mean_reward);  // another subset
  EXPECT_NE(r1->diagnostics.mean_reward, re->diagnostics.mean_reward);
  // A later update draws anew.
  auto r1b = a->Update(window);
  ASSERT_TRUE(r1b.ok());
  EXPECT_NE(r1b->diagnostics.mean_reward, r1->diagnostics.mean_reward);

  // A subset above the cap is refused by the options themselves (below).
  o.subsample_transitions = 1;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("subsample_transitions must be in [2, 100000], got 1"));
  o.subsample_transitions = 600;
  o.max_exact_transitions = 500;
  EXPECT_THAT(Message(o.Validate()),
              HasSubstr("subsample_transitions is 600 (reps-experiment: --features), more than "
                        "max_exact_transitions = 500"));
  o.max_exact_transitions = 4000;
  o.value_cv = ValueCvCriterion::kMonteCarloReturn;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("method = subsample keeps scattered transitions"));
}

TEST(LearnerTest, NystromDualSolvesOnNystromFeaturesAndShipsTheFeaturePolicy) {
  // kNystromDual: V's and the embedding's features are Nystrom features at window points (so
  // the dual differs from kFeatures'), drawn by the learner's seed; the policy is kFeatures'
  // kind, on the same policy map.
  const auto window = testing::PendulumRollouts(12, 5, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(40, /*search=*/true);
  o.optimize_policy = false;
  auto features = Learner::Create(o);
  o.method = LearnerMethod::kNystromDual;
  auto a = Learner::Create(o), b = Learner::Create(o);
  o.seed = 5;
  auto other = Learner::Create(o);
  ASSERT_TRUE(features.ok() && a.ok() && b.ok() && other.ok()) << a.status();
  auto rf = features->Update(window), ra = a->Update(window), rb = b->Update(window),
       ro = other->Update(window);
  ASSERT_TRUE(rf.ok() && ra.ok() && rb.ok() && ro.ok()) << ra.status();
  ASSERT_TRUE(ra->diagnostics.dual.feasible) << ra->diagnostics.dual.message;
  EXPECT_NEAR(ra->diagnostics.dual.kl, 0.5, 0.05);
  EXPECT_NE(ra->diagnostics.dual.eta, rf->diagnostics.dual.eta);
  EXPECT_EQ(ra->weights, rb->weights);  // the seed draws the inducing inputs
  EXPECT_NE(ra->weights, ro->weights);
  ASSERT_TRUE(ra->feature_policy.has_value());
  ASSERT_TRUE(rf->feature_policy.has_value());
  EXPECT_EQ(ra->feature_policy->features().num_features(), 40);
  EXPECT_NE(ra->feature_policy->mean_weights(), rf->feature_policy->mean_weights());
  // No n x n kernels: the exact methods' cap does not apply.
  o.max_exact_transitions = 10;
  auto uncapped = Learner::Create(o);
  ASSERT_TRUE(uncapped.ok());
  EXPECT_TRUE(uncapped->Update(window).ok());
  EXPECT_FALSE(BuildsExactKernels(LearnerMethod::kNystromDual));
  o.value_feature_draw = FeatureDraw::kHaltonPaired;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("nystrom-dual has no random frequencies"));
}

TEST(LearnerTest, SparseGpMethodsShareNystromDualsDualAndFitSparsePolicies) {
  // kSpgp, kPlv, kSparseRegression: kNystromDual's dual (the same inducing draws, so the same
  // weights), the policy a SparseGpPolicy at num_features_policy window states drawn by the
  // seed, its hyper-parameters searched by the two-fold CV.
  const auto window = testing::PendulumRollouts(12, 5, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(40, /*search=*/true);
  o.optimize_policy = false;
  o.method = LearnerMethod::kNystromDual;
  auto nystrom = Learner::Create(o);
  ASSERT_TRUE(nystrom.ok());
  auto rn = nystrom->Update(window);
  ASSERT_TRUE(rn.ok()) << rn.status();
  for (LearnerMethod m :
       {LearnerMethod::kSpgp, LearnerMethod::kPlv, LearnerMethod::kSparseRegression}) {
    SCOPED_TRACE(LearnerMethodName(m));
    EXPECT_TRUE(FitsSparseGpPolicy(m));
    o.method = m;
    o.optimize_policy = false;
    o.num_features_policy = 25;
    auto a = Learner::Create(o);
    ASSERT_TRUE(a.ok()) << a.status();
    auto ra = a->Update(window);
    ASSERT_TRUE(ra.ok()) << ra.status();
    ASSERT_TRUE(ra->diagnostics.dual.feasible) << ra->diagnostics.dual.message;
    EXPECT_EQ(ra->weights, rn->weights);
    EXPECT_FALSE(ra->feature_policy.has_value());
    const auto* sparse = dynamic_cast<const SparseGpPolicy*>(ra->policy.get());
    ASSERT_NE(sparse, nullptr);
    EXPECT_EQ(sparse->num_inducing(), 25);
    EXPECT_EQ(LearnerMethodName(m), std::string(SparsePolicyKindName(sparse->kind())));
    // With the policy search: deterministic per seed, the seed draws the inducing inputs.
    o.optimize_policy = true;
    auto b = Learner::Create(o), c = Learner::Create(o);
    o.seed = 8;
    auto other = Learner::Create(o);
    o.seed = 1;
    ASSERT_TRUE(b.ok() && c.ok() && other.ok());
    auto rb = b->Update(window), rc = c->Update(window), ro = other->Update(window);
    ASSERT_TRUE(rb.ok() && rc.ok() && ro.ok()) << rb.status();
    ASSERT_NE(rb->policy, nullptr);
    ASSERT_NE(ro->policy, nullptr);
    EXPECT_GT(rb->diagnostics.search_evaluations, ra->diagnostics.search_evaluations);
    // The regression form's l_2 factor is searched with the policy, within [3^-8, 3^4]:
    // started at either end of that range it moves inside (on this window the CV prefers a
    // factor between). The next Update and FitPolicy start from the factor before, within the
    // step limit. The other kinds keep the value they are given.
    constexpr double kLow = 1.0 / 6561, kHigh = 81.0;
    for (double start : {kLow, kHigh}) {
      LearnerOptions so = o;
      so.hyper.policy_ridge_factor = start;
      auto sl = Learner::Create(so);
      ASSERT_TRUE(sl.ok());
      auto sr = sl->Update(window);
      ASSERT_TRUE(sr.ok()) << sr.status();
      const double ridge = sr->diagnostics.hyper.policy_ridge_factor;
      auto again = sl->Update(window);
      ASSERT_TRUE(again.ok()) << again.status();
      const double next = again->diagnostics.hyper.policy_ridge_factor;
      // FitPolicy on a learner without updates: its first fit starts from the option's value
      // (not warm: the whole range), its second from the first's, here within a step limit of
      // 1.01.
      so.search_step_limit = 1.01;
      auto fl = Learner::Create(so);
      ASSERT_TRUE(fl.ok());
      auto fit = fl->FitPolicy(window, again->weights);
      auto fit2 = fl->FitPolicy(window, again->weights);
      ASSERT_TRUE(fit.ok() && fit2.ok());
      const double fitted = fit->diagnostics.hyper.policy_ridge_factor;
      const double refit = fit2->diagnostics.hyper.policy_ridge_factor;
      if (m == LearnerMethod::kSparseRegression) {
        EXPECT_GT(ridge, kLow * (1 + 1e-6)) << start;
        EXPECT_LT(ridge, kHigh * (1 - 1e-6)) << start;
        EXPECT_GE(next, ridge / 2 * (1 - 1e-9)) << start;
        EXPECT_LE(next, ridge * 2 * (1 + 1e-9)) << start;
        EXPECT_GE(refit, fitted / 1.01 * (1 - 1e-9)) << start;
        EXPECT_LE(refit, fitted * 1.01 * (1 + 1e-9)) << start;
      } else {
        EXPECT_EQ(ridge, start);
        EXPECT_EQ(next, start);
        EXPECT_EQ(refit, start);
      }
    }
    Eigen::VectorXd mb, mc, mo;
    double vb, vc, vo;
    const Eigen::Vector2d s(0.4, -1.0);
    rb->policy->Evaluate(s, &mb, &vb);
    rc->policy->Evaluate(s, &mc, &vc);
    ro->policy->Evaluate(s, &mo, &vo);
    EXPECT_EQ(mb, mc);
    EXPECT_EQ(vb, vc);
    EXPECT_NE(mb, mo);
    // FitPolicy works on these methods too.
    auto fit = b->FitPolicy(window, Eigen::VectorXd::Ones(rb->diagnostics.num_transitions));
    ASSERT_TRUE(fit.ok()) << fit.status();
    EXPECT_NE(dynamic_cast<const SparseGpPolicy*>(fit->policy.get()), nullptr);
  }
  EXPECT_FALSE(FitsSparseGpPolicy(LearnerMethod::kNystromDual));
  EXPECT_FALSE(FitsSparseGpPolicy(LearnerMethod::kExact));
  o.value_feature_draw = FeatureDraw::kHaltonPaired;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("sparse-gp has no random frequencies"));
  o.value_feature_draw = FeatureDraw::kIid;
  o.hyper.policy_ridge_factor = 0.0;
  EXPECT_THAT(Message(o.Validate()),
              HasSubstr("hyper.policy_ridge_factor must be positive and finite, got 0"));
}

TEST(LearnerTest, RbfGridSolvesOnAGridFixedAtTheFirstUpdate) {
  // kRbfGrid: V's centres on a 5 x 5 grid over (angle, velocity), psi's on 5 x 5 x 5 over
  // (angle, velocity, torque): the circle, the first window's velocity range, the action bounds.
  const auto window = testing::PendulumRollouts(12, 5, 0.95, 60);
  const auto later = testing::PendulumRollouts(12, 9, 0.95, 60, /*action_std=*/4.0);
  LearnerOptions o = PendulumLikeOptions(40, /*search=*/true);
  o.optimize_policy = false;
  o.method = LearnerMethod::kRbfGrid;
  o.grid_points = 5;
  auto a = Learner::Create(o), b = Learner::Create(o);
  o.method = LearnerMethod::kNystromDual;
  auto nystrom = Learner::Create(o);
  ASSERT_TRUE(a.ok() && b.ok() && nystrom.ok()) << a.status();
  EXPECT_EQ(a->value_grid().size(), 0);  // set by the first update
  auto ra = a->Update(window), rb = b->Update(window), rn = nystrom->Update(window);
  ASSERT_TRUE(ra.ok() && rb.ok() && rn.ok()) << ra.status();
  ASSERT_TRUE(ra->diagnostics.dual.feasible) << ra->diagnostics.dual.message;
  EXPECT_NEAR(ra->diagnostics.dual.kl, 0.5, 0.05);
  EXPECT_LE(ra->diagnostics.dual_dimension, 25);  // V's basis: the 25 centres at most
  EXPECT_EQ(ra->weights, rb->weights);  // the same options, the same update
  EXPECT_NE(ra->diagnostics.dual.eta, rn->diagnostics.dual.eta);
  ASSERT_TRUE(ra->feature_policy.has_value());
  EXPECT_EQ(ra->feature_policy->features().num_features(), 40);  // the policy keeps its L

  const Eigen::MatrixXd grid = a->value_grid();
  ASSERT_EQ(grid.rows(), 25);
  ASSERT_EQ(a->embedding_grid().rows(), 125);
  double lo = 1e300, hi = -1e300;
  for (const Rollout& r : window) {
    lo = std::min(lo, r.observations.col(1).minCoeff());
    hi = std::max(hi, r.observations.col(1).maxCoeff());
  }
  EXPECT_DOUBLE_EQ(grid.col(1).minCoeff(), lo);
  EXPECT_DOUBLE_EQ(grid.col(1).maxCoeff(), hi);
  EXPECT_NEAR(grid.col(0).minCoeff(), -M_PI, 1e-12);
  EXPECT_DOUBLE_EQ(a->embedding_grid().col(2).minCoeff(), -5.0);
  EXPECT_DOUBLE_EQ(a->embedding_grid().col(2).maxCoeff(), 5.0);
  // A later window with another velocity range leaves the grid where it is.
  double later_lo = 1e300, later_hi = -1e300;
  for (const Rollout& r : later) {
    later_lo = std::min(later_lo, r.observations.col(1).minCoeff());
    later_hi = std::max(later_hi, r.observations.col(1).maxCoeff());
  }
  ASSERT_TRUE(later_lo != lo && later_hi != hi);
  ASSERT_TRUE(a->Update(later).ok());
  EXPECT_EQ(a->value_grid(), grid);
  EXPECT_EQ(a->embedding_grid().rows(), 125);

  // The maps use the grid: with no searches nothing in V or the embedding depends on the seed,
  // so another seed gives the same dual weights, update after update (random features would
  // not: the contrast below).
  LearnerOptions fixed = PendulumLikeOptions(40, /*search=*/false);
  fixed.method = LearnerMethod::kRbfGrid;
  fixed.grid_points = 4;
  auto g1 = Learner::Create(fixed);
  fixed.seed = 5;
  auto g5 = Learner::Create(fixed);
  fixed.method = LearnerMethod::kFeatures;
  auto f5 = Learner::Create(fixed);
  fixed.seed = 1;
  auto f1 = Learner::Create(fixed);
  ASSERT_TRUE(g1.ok() && g5.ok() && f1.ok() && f5.ok());
  for (const auto* w : {&window, &later}) {
    auto r1 = g1->Update(*w), r5 = g5->Update(*w), rf1 = f1->Update(*w), rf5 = f5->Update(*w);
    ASSERT_TRUE(r1.ok() && r5.ok() && rf1.ok() && rf5.ok()) << r1.status();
    EXPECT_EQ(r1->weights, r5->weights);
    EXPECT_LE(r1->diagnostics.dual_dimension, 16);  // 4 x 4 centres
    EXPECT_NE(rf1->weights, rf5->weights);
  }

  o.method = LearnerMethod::kRbfGrid;
  o.grid_points = 1;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("grid_points must be in [2, 100], got 1"));
  o.grid_points = 10;
  o.state_dim = 5;
  o.periodic = std::vector<bool>(5, false);
  EXPECT_THAT(Message(o.Validate()),
              HasSubstr("grid_points = 10 over 5 state and 1 action dims needs 1e+06 centres "
                        "for the embedding's grid, more than 4000"));
  o = PendulumLikeOptions(40, true);
  o.method = LearnerMethod::kRbfGrid;
  o.embedding_feature_draw = FeatureDraw::kHaltonPaired;
  EXPECT_THAT(Message(o.Validate()), HasSubstr("rbf-grid has no random frequencies"));
}

TEST(LearnerTest, CommonScaleSearchKeepsTheBandwidthRatiosAndMovesTheScale) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.hyper.value_bandwidths = {0.5, 3.0};  // the start (ratio 6)
  auto per_group = Learner::Create(o);
  o.value_bandwidth_common_scale = true;
  auto common = Learner::Create(o);
  ASSERT_TRUE(per_group.ok() && common.ok());
  auto rp = per_group->Update(window), rc = common->Update(window);
  ASSERT_TRUE(rp.ok() && rc.ok()) << rc.status();
  const std::vector<double>& c = rc->diagnostics.hyper.value_bandwidths;
  const std::vector<double>& p = rp->diagnostics.hyper.value_bandwidths;
  ASSERT_EQ(c.size(), 2u);
  EXPECT_NEAR(c[1] / c[0], 6.0, 1e-9);
  EXPECT_GT(std::abs(std::log(c[0] / 0.5)), 1e-3);  // the scale was searched, not kept
  EXPECT_GT(std::abs(p[1] / p[0] - 6.0), 1e-3);     // per group, the ratio moves
}

TEST(LearnerTest, ValueBandwidthsFromPolicyTakeThePreviousPolicyBandwidthsAfterTheFirstUpdate) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  const auto window2 = testing::PendulumRollouts(12, 8, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.value_bandwidths_from_policy = true;
  auto learner = Learner::Create(o);
  ASSERT_TRUE(learner.ok()) << learner.status();
  // The first update searches V as usual: the same choice as without the option.
  LearnerOptions plain_options = o;
  plain_options.value_bandwidths_from_policy = false;
  auto plain = Learner::Create(plain_options);
  ASSERT_TRUE(plain.ok());
  auto r1 = learner->Update(window), p1 = plain->Update(window);
  ASSERT_TRUE(r1.ok() && p1.ok()) << r1.status();
  EXPECT_EQ(r1->diagnostics.hyper.value_bandwidths, p1->diagnostics.hyper.value_bandwidths);
  const std::vector<double> policy1 = r1->diagnostics.hyper.policy_bandwidths;
  ASSERT_EQ(policy1.size(), 2u);
  ASSERT_NE(policy1, r1->diagnostics.hyper.value_bandwidths);  // else the test shows nothing
  // The second: V's bandwidths are the first update's policy bandwidths, kept unsearched.
  auto r2 = learner->Update(window2);
  ASSERT_TRUE(r2.ok()) << r2.status();
  EXPECT_EQ(r2->diagnostics.hyper.value_bandwidths, policy1);
  // It needs the policy's bandwidths searched.
  o.optimize_policy_bandwidths = false;
  o.hyper.policy_bandwidths = {0.5, 3.0};
  const auto bad = Learner::Create(o);
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()),
              HasSubstr("value_bandwidths_from_policy needs the policy's bandwidths searched"));
}

TEST(LearnerTest, SearchesChooseHyperParametersAndFixedOnesStay) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.optimize_value_bandwidths = false;
  o.hyper.value_bandwidths = {0.9, 2.5};
  auto learner = Learner::Create(o);
  auto r = learner->Update(window);
  ASSERT_TRUE(r.ok()) << r.status();
  const HyperParameters& h = r->diagnostics.hyper;
  EXPECT_EQ(h.value_bandwidths, (std::vector<double>{0.9, 2.5}));  // fixed
  ASSERT_EQ(h.action_bandwidths.size(), 1u);
  ASSERT_EQ(h.policy_bandwidths.size(), 2u);
  EXPECT_GT(h.embedding_regularizer, 0.0);
  EXPECT_GE(h.policy_noise_variance, o.PolicyNoiseFloor());
  EXPECT_GT(r->diagnostics.seconds.hyperparameters, 0.0);
}

TEST(LearnerTest, SampleTransitionModelSkipsTheEmbeddingSearchAndChangesTheUpdate) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.hyper.action_bandwidths = {3.5};
  o.hyper.embedding_regularizer = 0.07;
  auto embedding = Learner::Create(o);
  o.transition_model = TransitionModel::kSamples;
  auto samples = Learner::Create(o);
  ASSERT_TRUE(embedding.ok() && samples.ok());
  auto e = embedding->Update(window);
  auto s = samples->Update(window);
  ASSERT_TRUE(e.ok() && s.ok()) << e.status() << s.status();
  // No embedding to tune (the embedding run moves l_C from the given 0.07), and none reported.
  EXPECT_TRUE(s->diagnostics.hyper.action_bandwidths.empty());
  EXPECT_EQ(s->diagnostics.hyper.embedding_regularizer, 0.0);
  EXPECT_NE(e->diagnostics.hyper.embedding_regularizer, 0.07);
  // A one-roll-out window is refused only for the searches that run: with the policy's and
  // V's searches off, the sample model has none.
  o.optimize_value_bandwidths = o.optimize_policy = false;
  o.hyper.value_bandwidths = {0.9, 2.5};
  o.hyper.policy_bandwidths = {0.9, 2.5};
  o.hyper.policy_prior_variance = o.hyper.policy_noise_variance = 4.0;
  auto single = Learner::Create(o);
  ASSERT_TRUE(single.ok()) << single.status();
  const std::vector<Rollout> one(window.begin(), window.begin() + 1);
  EXPECT_TRUE(single->Update(one).ok());
  EXPECT_TRUE(s->diagnostics.dual.feasible);
  EXPECT_NEAR(s->diagnostics.dual.kl, o.epsilon, 0.05 * o.epsilon);
  EXPECT_NE(s->diagnostics.dual.eta, e->diagnostics.dual.eta);
}

TEST(LearnerTest, SeparateEmbeddingStateBandwidthsAreSearchedAndTiedOnesAreNot) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.optimize_value_bandwidths = false;
  o.hyper.value_bandwidths = {0.9, 2.5};
  auto tied = Learner::Create(o);
  auto rt = tied->Update(window);
  ASSERT_TRUE(rt.ok()) << rt.status();
  EXPECT_TRUE(rt->diagnostics.hyper.embedding_state_bandwidths.empty());
  o.separate_embedding_state_bandwidths = true;
  auto separate = Learner::Create(o);
  auto rs = separate->Update(window);
  ASSERT_TRUE(rs.ok()) << rs.status();
  const HyperParameters& h = rs->diagnostics.hyper;
  ASSERT_EQ(h.embedding_state_bandwidths.size(), 2u);
  EXPECT_EQ(h.value_bandwidths, (std::vector<double>{0.9, 2.5}));  // still fixed
  // Searched from V's values: at least one of them moved.
  EXPECT_NE(h.embedding_state_bandwidths, h.value_bandwidths);
  // A second update warm-starts from the first's choice and moves each by at most the step
  // limit.
  auto rs2 = separate->Update(window);
  ASSERT_TRUE(rs2.ok());
  for (int g = 0; g < 2; ++g) {
    const double before = h.embedding_state_bandwidths[g];
    const double after = rs2->diagnostics.hyper.embedding_state_bandwidths[g];
    EXPECT_LE(after, before * o.search_step_limit * (1 + 1e-12)) << g;
    EXPECT_GE(after, before / o.search_step_limit * (1 - 1e-12)) << g;
  }
  // Fixed (no embedding search): stays where the options put it.
  o.optimize_embedding = false;
  o.hyper.embedding_state_bandwidths = {0.4, 1.5};
  o.hyper.action_bandwidths = {3.0};
  o.hyper.embedding_regularizer = 0.1;
  auto fixed = Learner::Create(o);
  auto rf = fixed->Update(window);
  ASSERT_TRUE(rf.ok());
  EXPECT_EQ(rf->diagnostics.hyper.embedding_state_bandwidths, (std::vector<double>{0.4, 1.5}));
}

TEST(LearnerTest, ActionBandwidthCapBoundsTheEmbeddingSearch) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  // Uncapped, the search's answer on this window (from the median distance of the actions).
  auto free_learner = Learner::Create(o);
  ASSERT_TRUE(free_learner.ok());
  double free_bandwidth = 0.0;
  for (int k = 0; k < 3; ++k) {
    auto r = free_learner->Update(window);
    ASSERT_TRUE(r.ok()) << r.status();
    free_bandwidth = r->diagnostics.hyper.action_bandwidths[0];
  }
  // A cap below it: 0.2 half ranges of [-5, 5] = 1.0, at every update.
  const double cap = 1.0;
  ASSERT_GT(free_bandwidth, cap) << "the cap would not bind; the test would prove nothing";
  o.max_action_bandwidth_half_ranges = 0.2;
  auto capped = Learner::Create(o);
  ASSERT_TRUE(capped.ok());
  for (int k = 0; k < 3; ++k) {
    auto r = capped->Update(window);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_LE(r->diagnostics.hyper.action_bandwidths[0], cap * (1 + 1e-12)) << "update " << k;
    EXPECT_GT(r->diagnostics.hyper.action_bandwidths[0], 0.0);
  }
  o.max_action_bandwidth_half_ranges = -1.0;
  EXPECT_THAT(Message(Learner::Create(o).status()),
              HasSubstr("max_action_bandwidth_half_ranges must be finite and >= 0, got -1"));
}

TEST(LearnerTest, PolicyPriorCapBoundsThePriorSearch) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);  // actions in [-5, 5]
  o.max_policy_prior_half_ranges = 0.0;  // uncapped (the default caps at 1 half range)
  auto free_learner = Learner::Create(o);
  ASSERT_TRUE(free_learner.ok());
  double free_prior = 0.0;
  for (int k = 0; k < 3; ++k) {
    auto r = free_learner->Update(window);
    ASSERT_TRUE(r.ok()) << r.status();
    free_prior = r->diagnostics.hyper.policy_prior_variance;
  }
  // 0.1 half ranges of [-5, 5]: a prior sd of at most 0.5, variance 0.25.
  const double cap = 0.25;
  ASSERT_GT(free_prior, cap) << "the cap would not bind; the test would prove nothing";
  o.max_policy_prior_half_ranges = 0.1;
  auto capped = Learner::Create(o);
  ASSERT_TRUE(capped.ok());
  for (int k = 0; k < 3; ++k) {
    auto r = capped->Update(window);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_LE(r->diagnostics.hyper.policy_prior_variance, cap * (1 + 1e-12)) << "update " << k;
    EXPECT_GT(r->diagnostics.hyper.policy_prior_variance, 0.0);
  }
  o.max_policy_prior_half_ranges = -2.0;
  EXPECT_THAT(Message(Learner::Create(o).status()),
              HasSubstr("max_policy_prior_half_ranges must be finite and >= 0, got -2"));
}

TEST(LearnerTest, PeriodicBandwidthCapBoundsOnlyTheAngleGroups) {
  // theta (periodic) and theta' (not): the cap binds theta's V and policy bandwidths only.
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.max_periodic_bandwidth = 0.3;
  auto capped = Learner::Create(o);
  ASSERT_TRUE(capped.ok());
  bool velocity_above_cap = false;
  for (int k = 0; k < 3; ++k) {
    auto r = capped->Update(window);
    ASSERT_TRUE(r.ok()) << r.status();
    const HyperParameters& h = r->diagnostics.hyper;
    EXPECT_LE(h.value_bandwidths[0], 0.3 * (1 + 1e-12)) << "update " << k;
    EXPECT_LE(h.policy_bandwidths[0], 0.3 * (1 + 1e-12)) << "update " << k;
    velocity_above_cap = velocity_above_cap || h.value_bandwidths[1] > 0.3;
  }
  EXPECT_TRUE(velocity_above_cap) << "theta' is not periodic and must not be capped";
  // Without the cap theta's bandwidths go above it on this window (else the test proves
  // nothing).
  o.max_periodic_bandwidth = 0.0;
  auto free_learner = Learner::Create(o);
  ASSERT_TRUE(free_learner.ok());
  auto r = free_learner->Update(window);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GT(std::max(r->diagnostics.hyper.value_bandwidths[0],
                     r->diagnostics.hyper.policy_bandwidths[0]),
            0.3);
  o.max_periodic_bandwidth = std::nan("");
  EXPECT_THAT(Message(Learner::Create(o).status()),
              HasSubstr("max_periodic_bandwidth must be finite and >= 0, got nan"));
}

TEST(LearnerTest, ValueRangeFromWindowBoundsVByTheCurrentWindowsScale) {
  // The same roll-outs squeezed 100-fold in state: a window narrowed onto one behaviour.
  const auto wide = testing::PendulumRollouts(12, 7, 0.95, 60);
  std::vector<Rollout> narrow = wide;
  for (Rollout& r : narrow) r.observations *= 0.01;
  const absl::StatusOr<TransitionData> data = FlattenWindow(narrow, 2, 1);
  ASSERT_TRUE(data.ok()) << data.status();
  LearnerOptions o = PendulumLikeOptions(60, true);
  std::vector<double> upper(2);
  for (int d = 0; d < 2; ++d) {
    upper[d] = o.search_range * MedianBandwidth(data->all_states, {d}, o.periodic);
  }
  auto run = [&](bool follow) {
    o.value_range_from_window = follow;
    auto learner = Learner::Create(o);
    EXPECT_TRUE(learner.ok());
    EXPECT_TRUE(learner->Update(wide).ok());
    auto r = learner->Update(narrow);
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? r->diagnostics.hyper.value_bandwidths : std::vector<double>{};
  };
  const std::vector<double> follow = run(true), first = run(false);
  ASSERT_EQ(follow.size(), 2u);
  ASSERT_EQ(first.size(), 2u);
  for (int d = 0; d < 2; ++d) {
    // Following the window, V's range is the narrow window's, whatever the step limit allows.
    EXPECT_LE(follow[d], upper[d] * (1 + 1e-12)) << "dim " << d;
    // The first window's range keeps V far wider (else the test proves nothing).
    EXPECT_GT(first[d], upper[d]) << "dim " << d;
  }
}

TEST(LearnerTest, FixedPolicyBandwidthsStayWhilePriorAndNoiseAreSearched) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.optimize_policy_bandwidths = false;
  o.hyper.policy_bandwidths = {0.6, 2.2};
  auto learner = Learner::Create(o);
  auto r = learner->Update(window);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->diagnostics.hyper.policy_bandwidths, (std::vector<double>{0.6, 2.2}));
  // The same learner with the bandwidths searched moves them; prior or noise move either way.
  o.optimize_policy_bandwidths = true;
  auto searched = Learner::Create(o);
  auto rs = searched->Update(window);
  ASSERT_TRUE(rs.ok());
  EXPECT_NE(rs->diagnostics.hyper.policy_bandwidths, (std::vector<double>{0.6, 2.2}));
  const HyperParameters& h = r->diagnostics.hyper;
  const double mean_square = [&] {
    double sum = 0;
    int n = 0;
    for (const Rollout& ro : window) {
      sum += ro.actions.squaredNorm();
      n += static_cast<int>(ro.actions.size());
    }
    return sum / n;
  }();
  // Both start at the actions' mean square; the search moves at least one of them.
  EXPECT_TRUE(h.policy_prior_variance != mean_square || h.policy_noise_variance != mean_square);
}

TEST(LearnerTest, InSampleNoiseIsTheWeightedResidualVarianceAndKeepsTheSearchedMean) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  auto plain = Learner::Create(o);
  o.policy_noise_in_sample = true;
  auto in_sample = Learner::Create(o);
  ASSERT_TRUE(plain.ok() && in_sample.ok());
  auto a = plain->Update(window);
  auto b = in_sample->Update(window);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status() << b.status();
  ASSERT_TRUE(a->feature_policy.has_value() && b->feature_policy.has_value());
  // The same searches and weights; only the noise and prior move, by one factor.
  const HyperParameters& ha = a->diagnostics.hyper;
  const HyperParameters& hb = b->diagnostics.hyper;
  EXPECT_EQ(ha.policy_bandwidths, hb.policy_bandwidths);
  EXPECT_EQ(a->weights, b->weights);
  EXPECT_NEAR(hb.policy_prior_variance / hb.policy_noise_variance,
              ha.policy_prior_variance / ha.policy_noise_variance,
              1e-12 * ha.policy_prior_variance / ha.policy_noise_variance);
  // The slow reference: the weighted mean square of the window's actions about the searched
  // policy's mean, from the roll-outs themselves.
  const Eigen::VectorXd w = NormalizePolicyWeights(a->weights);
  double sum = 0, total_weight = 0;
  int i = 0;
  for (const Rollout& r : window) {
    for (Eigen::Index t = 0; t < r.actions.rows(); ++t, ++i) {
      const Eigen::VectorXd s = r.observations.row(t).transpose();
      const double e = r.actions(t, 0) - a->feature_policy->Mean(s)(0);
      sum += w(i) * e * e;
      total_weight += w(i);
    }
  }
  ASSERT_EQ(i, w.size());
  EXPECT_NEAR(hb.policy_noise_variance, sum / total_weight, 1e-9 * sum / total_weight);
  EXPECT_NE(hb.policy_noise_variance, ha.policy_noise_variance);
  for (double th : {-2.0, 0.0, 1.0}) {
    const Eigen::Vector2d s(th, 0.3);
    EXPECT_NEAR(b->feature_policy->Mean(s)(0), a->feature_policy->Mean(s)(0), 1e-8) << th;
  }
  // Without the policy search a hand-set noise and prior stay as they are.
  o.optimize_policy = false;
  o.hyper.policy_noise_variance = 0.7;
  o.hyper.policy_prior_variance = 2.5;
  auto fixed = Learner::Create(o);
  ASSERT_TRUE(fixed.ok());
  auto c = fixed->Update(window);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->diagnostics.hyper.policy_noise_variance, 0.7);
  EXPECT_EQ(c->diagnostics.hyper.policy_prior_variance, 2.5);
}

TEST(LearnerTest, FitPolicyWithTheUpdatesWeightsIsTheUpdatesPolicyStep) {
  const auto window = testing::PendulumRollouts(12, 7, 0.95, 60);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.policy_noise_in_sample = true;
  auto updating = Learner::Create(o);
  auto fitting = Learner::Create(o);
  ASSERT_TRUE(updating.ok() && fitting.ok());
  auto u = updating->Update(window);
  ASSERT_TRUE(u.ok()) << u.status();
  ASSERT_TRUE(u->feature_policy.has_value());
  auto f = fitting->FitPolicy(window, 3.0 * u->weights);  // any scale
  ASSERT_TRUE(f.ok()) << f.status();
  ASSERT_TRUE(f->feature_policy.has_value());
  EXPECT_NEAR((f->weights - u->weights).cwiseAbs().maxCoeff(), 0.0, 1e-12);
  const HyperParameters& hu = u->diagnostics.hyper;
  const HyperParameters& hf = f->diagnostics.hyper;
  ASSERT_EQ(hf.policy_bandwidths.size(), hu.policy_bandwidths.size());
  for (std::size_t g = 0; g < hu.policy_bandwidths.size(); ++g) {
    EXPECT_NEAR(hf.policy_bandwidths[g], hu.policy_bandwidths[g], 1e-9 * hu.policy_bandwidths[g]);
  }
  EXPECT_NEAR(hf.policy_noise_variance, hu.policy_noise_variance, 1e-9 * hu.policy_noise_variance);
  for (double th : {-2.0, 0.0, 1.0}) {
    const Eigen::Vector2d s(th, 0.3);
    EXPECT_NEAR(f->feature_policy->Mean(s)(0), u->feature_policy->Mean(s)(0), 1e-8) << th;
  }
  EXPECT_NEAR(hf.policy_prior_variance, hu.policy_prior_variance, 1e-9 * hu.policy_prior_variance);
  EXPECT_GT(f->diagnostics.search_evaluations, 0);
}

TEST(LearnerTest, FitPolicyWithUniformWeightsIsRidgeRegressionOnTheDrawsAndLeavesTheLearnerAlone) {
  auto window = testing::PendulumRollouts(8, 9, 0.95, 40);
  // Labels other than the applied actions: the fit must regress on the draws.
  for (Rollout& r : window) {
    r.raw_actions.resize(r.steps(), 1);
    for (int t = 0; t < r.steps(); ++t) {
      r.raw_actions(t, 0) = 2.0 * std::sin(r.observations(t, 0)) - 0.5 * r.observations(t, 1);
    }
  }
  LearnerOptions o = PendulumLikeOptions(80, false);
  o.hyper.policy_bandwidths = {0.8, 2.0};
  o.hyper.policy_prior_variance = 3.0;
  o.hyper.policy_noise_variance = 0.05;
  auto learner = Learner::Create(o);
  ASSERT_TRUE(learner.ok());
  const int n = CountTransitions(window);
  auto f = learner->FitPolicy(window, Eigen::VectorXd::Ones(n));
  ASSERT_TRUE(f.ok()) << f.status();
  ASSERT_TRUE(f->feature_policy.has_value());
  EXPECT_EQ(learner->updates(), 0);
  // The slow reference: ridge regression in the policy's features, (Phi^T Phi + l/p I) m =
  // Phi^T y, solved from the normal equations built row by row.
  const FeatureMap& map = f->feature_policy->features();
  const int L = map.num_features();
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(L, L);
  Eigen::VectorXd cross = Eigen::VectorXd::Zero(L);
  for (const Rollout& r : window) {
    for (int t = 0; t < r.steps(); ++t) {
      const Eigen::VectorXd z = map.Features(r.observations.row(t).transpose());
      gram += z * z.transpose();
      cross += z * r.raw_actions(t, 0);
    }
  }
  gram.diagonal().array() += 0.05 / 3.0;
  const Eigen::VectorXd m = gram.ldlt().solve(cross);
  double worst = 0.0;
  for (double th : {-2.5, -1.0, 0.0, 0.7, 2.0}) {
    for (double w : {-1.0, 0.0, 1.5}) {
      const Eigen::Vector2d s(th, w);
      worst = std::max(worst, std::abs(f->feature_policy->Mean(s)(0) - map.Features(s).dot(m)));
    }
  }
  EXPECT_LT(worst, 1e-6);
  // The fit reproduces the labels, not the applied (random) actions.
  const Eigen::Vector2d s(1.0, 0.5);
  EXPECT_NEAR(f->feature_policy->Mean(s)(0), 2.0 * std::sin(1.0) - 0.25, 0.3);
  // Nothing carried into the next update: it is a fresh learner's update.
  o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = true;
  auto a = Learner::Create(o);
  auto b = Learner::Create(o);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_TRUE(a->FitPolicy(window, Eigen::VectorXd::Ones(n)).ok());
  auto ua = a->Update(window);
  auto ub = b->Update(window);
  ASSERT_TRUE(ua.ok() && ub.ok()) << ua.status() << ub.status();
  EXPECT_EQ(ua->weights, ub->weights);
  EXPECT_EQ(ua->diagnostics.hyper.policy_bandwidths, ub->diagnostics.hyper.policy_bandwidths);
  EXPECT_EQ(a->updates(), 1);
}

TEST(LearnerTest, SuccessiveFitPolicyCallsAreWarmStartedWithinTheStepLimit) {
  const auto first = testing::PendulumRollouts(8, 9, 0.95, 40);
  const auto second = testing::PendulumRollouts(8, 31, 0.95, 40);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.search_step_limit = 1.01;
  auto warm = Learner::Create(o);
  auto fresh = Learner::Create(o);
  ASSERT_TRUE(warm.ok() && fresh.ok());
  auto a = warm->FitPolicy(first, Eigen::VectorXd::Ones(CountTransitions(first)));
  ASSERT_TRUE(a.ok()) << a.status();
  auto b = warm->FitPolicy(second, Eigen::VectorXd::Ones(CountTransitions(second)));
  // The contrast: a learner whose only fit is on `second` is not held near `first`'s values.
  auto c = fresh->FitPolicy(second, Eigen::VectorXd::Ones(CountTransitions(second)));
  ASSERT_TRUE(b.ok() && c.ok()) << b.status() << c.status();
  ExpectHeldWithinStepLimit(a->diagnostics.hyper.policy_bandwidths,
                            b->diagnostics.hyper.policy_bandwidths,
                            c->diagnostics.hyper.policy_bandwidths, 1.01);
  EXPECT_EQ(warm->updates(), 0);
}

TEST(LearnerTest, FitPolicyAfterAnUpdateStartsFromItsValuesWithinTheStepLimit) {
  // As in a second update: the policy search starts from the update's values and moves them by
  // at most the step limit.
  const auto first = testing::PendulumRollouts(8, 9, 0.95, 40);
  const auto second = testing::PendulumRollouts(8, 31, 0.95, 40);
  const int n = CountTransitions(second);
  LearnerOptions o = PendulumLikeOptions(60, true);
  o.search_step_limit = 1.01;
  auto updated = Learner::Create(o);
  auto fresh = Learner::Create(o);
  ASSERT_TRUE(updated.ok() && fresh.ok());
  auto u = updated->Update(first);
  ASSERT_TRUE(u.ok() && u->policy) << u.status();
  auto f = updated->FitPolicy(second, Eigen::VectorXd::Ones(n));
  // The contrast: a learner without that update is not held near its values.
  auto c = fresh->FitPolicy(second, Eigen::VectorXd::Ones(n));
  ASSERT_TRUE(f.ok() && c.ok()) << f.status() << c.status();
  ExpectHeldWithinStepLimit(u->diagnostics.hyper.policy_bandwidths,
                            f->diagnostics.hyper.policy_bandwidths,
                            c->diagnostics.hyper.policy_bandwidths, 1.01);
  EXPECT_EQ(updated->updates(), 1);
}

TEST(LearnerTest, ARefusedWindowOrBadWeightsLeaveTheLearnerAsItWas) {
  // The first accepted window fixes the search ranges' scales (and rbf-grid's grid): a refused
  // call must not, or the next update would search around the refused window's scales.
  const auto good = testing::PendulumRollouts(8, 9, 0.95, 40);
  const auto other = testing::PendulumRollouts(6, 44, 0.95, 40);
  for (LearnerMethod method : {LearnerMethod::kFeatures, LearnerMethod::kRbfGrid}) {
    LearnerOptions o = PendulumLikeOptions(60, true);
    o.method = method;
    o.grid_points = 5;
    auto fresh = Learner::Create(o);
    auto refused = Learner::Create(o);
    ASSERT_TRUE(fresh.ok() && refused.ok()) << fresh.status();
    // Update refuses one roll-out; FitPolicy refuses weights of the wrong size.
    EXPECT_FALSE(refused->Update({other[0]}).ok());
    EXPECT_FALSE(refused->FitPolicy(other, Eigen::VectorXd::Ones(3)).ok());
    auto a = fresh->Update(good);
    auto b = refused->Update(good);
    ASSERT_TRUE(a.ok() && b.ok()) << a.status() << b.status();
    EXPECT_EQ(a->weights, b->weights) << LearnerMethodName(method);
    EXPECT_EQ(a->diagnostics.hyper.value_bandwidths, b->diagnostics.hyper.value_bandwidths);
    EXPECT_EQ(a->diagnostics.hyper.policy_bandwidths, b->diagnostics.hyper.policy_bandwidths);
    EXPECT_EQ(fresh->value_grid(), refused->value_grid());
  }
}

TEST(LearnerTest, FitPolicyTakesHugeWeightsAsTheirRatios) {
  const auto window = testing::PendulumRollouts(6, 5, 0.95, 30);
  const int n = CountTransitions(window);
  LearnerOptions o = PendulumLikeOptions(40, true);
  auto a = Learner::Create(o);
  auto b = Learner::Create(o);
  ASSERT_TRUE(a.ok() && b.ok());
  auto ones = a->FitPolicy(window, Eigen::VectorXd::Ones(n));
  auto huge = b->FitPolicy(window, Eigen::VectorXd::Constant(n, 1e308));  // their sum overflows
  ASSERT_TRUE(ones.ok() && huge.ok()) << ones.status() << huge.status();
  EXPECT_EQ(huge->weights, Eigen::VectorXd::Ones(n));
  const Eigen::Vector2d s(0.5, -0.2);
  EXPECT_EQ(huge->policy->MeanAction(s), ones->policy->MeanAction(s));
}

TEST(LearnerTest, FitPolicyRefusesBadWeightsAndTheSubsampleMethod) {
  const auto window = testing::PendulumRollouts(4, 3, 0.9, 20);
  const int n = CountTransitions(window);
  auto learner = Learner::Create(PendulumLikeOptions(40, true));
  ASSERT_TRUE(learner.ok());
  auto wrong_size = learner->FitPolicy(window, Eigen::VectorXd::Ones(n + 1));
  EXPECT_EQ(wrong_size.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(wrong_size.status()), HasSubstr(absl::StrCat(n + 1, " values")));
  Eigen::VectorXd negative = Eigen::VectorXd::Ones(n);
  negative(2) = -1.0;
  Eigen::VectorXd nan = Eigen::VectorXd::Ones(n);
  nan(0) = std::nan("");
  for (const Eigen::VectorXd& w : {negative, nan, Eigen::VectorXd::Zero(n).eval()}) {
    auto r = learner->FitPolicy(window, w);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(Message(r.status()), HasSubstr("weights"));
  }
  auto one = learner->FitPolicy({window[0]}, Eigen::VectorXd::Ones(window[0].steps()));
  EXPECT_THAT(Message(one.status()), HasSubstr("at least two"));
  LearnerOptions so = PendulumLikeOptions(40, true);
  so.method = LearnerMethod::kSubsample;
  so.subsample_transitions = 10;
  auto sub = Learner::Create(so);
  ASSERT_TRUE(sub.ok()) << sub.status();
  auto r = sub->FitPolicy(window, Eigen::VectorXd::Ones(n));
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(r.status()), HasSubstr("subsample"));
  EXPECT_EQ(learner->updates(), 0);
}

TEST(LearnerTest, KeepsNoPolicyWhenTheDualIsInfeasibleAndSaysWhy) {
  // Three short roll-outs, a rich value basis and no fallback: the constraints cannot be met.
  LearnerOptions o = PendulumLikeOptions(200, false);
  o.value_basis_ratio = 1e-9;
  o.dual.fallback_rank_tolerances.clear();
  o.epsilon = 0.1;
  auto learner = Learner::Create(o);
  auto r = learner->Update(testing::PendulumRollouts(3, 8, 0.7, 8));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->diagnostics.dual.feasible);
  EXPECT_EQ(r->policy, nullptr);
  EXPECT_FALSE(r->feature_policy.has_value());
  EXPECT_THAT(r->diagnostics.dual.message, HasSubstr("no feasible solution"));
}

TEST(LearnerTest, RejectsBadWindowsWithAMessageSayingWhat) {
  auto learner = Learner::Create(PendulumLikeOptions(20, true));
  ASSERT_TRUE(learner.ok());
  EXPECT_THAT(Message(learner->Update({}).status()), HasSubstr("no roll-outs"));
  auto nan_obs = testing::PendulumRollouts(3, 9);
  nan_obs[2].observations(1, 1) = std::nan("");
  EXPECT_THAT(Message(learner->Update(nan_obs).status()),
              HasSubstr("window[2]: rollout 'r2': observations[1][1] is nan"));
  auto inf_action = testing::PendulumRollouts(3, 9);
  inf_action[0].actions(0, 0) = INFINITY;
  EXPECT_THAT(Message(learner->Update(inf_action).status()), HasSubstr("actions[0][0] is inf"));
  auto wrong_dims = testing::PendulumRollouts(3, 9);
  wrong_dims[1].observations.conservativeResize(Eigen::NoChange, 3);
  EXPECT_THAT(Message(learner->Update(wrong_dims).status()),
              HasSubstr("observations must be"));
  EXPECT_THAT(Message(learner->Update(testing::PendulumRollouts(1, 9)).status()),
              HasSubstr("need at least two"));
  // Without searches one roll-out is enough.
  auto fixed = Learner::Create(PendulumLikeOptions(20, false));
  EXPECT_TRUE(fixed->Update(testing::PendulumRollouts(1, 9, 0.95, 40)).ok());
  for (const auto& s : {learner->Update({}).status()}) {
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST(LearnerTest, OptionsValidateNamesTheFieldAndValue) {
  auto check = [](void (*mutate)(LearnerOptions&), const char* needle) {
    LearnerOptions o = PendulumLikeOptions(20, true);
    mutate(o);
    const absl::Status s = o.Validate();
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << needle;
    EXPECT_THAT(Message(s), HasSubstr(needle));
  };
  check([](LearnerOptions& o) { o.state_dim = 0; }, "state_dim must be >= 1, got 0");
  check([](LearnerOptions& o) { o.periodic = {true}; }, "periodic: expected 2");
  check([](LearnerOptions& o) { o.bandwidth_groups = {0, 2}; }, "bandwidth_groups");
  check([](LearnerOptions& o) { o.gamma = 1.5; }, "gamma must be in (0, 1], got 1.5");
  check([](LearnerOptions& o) { o.epsilon = 0; }, "epsilon");
  check([](LearnerOptions& o) { o.alpha_l2 = -1; }, "alpha_l2");
  check([](LearnerOptions& o) { o.num_features_policy = 0; }, "num_features_policy");
  check([](LearnerOptions& o) { o.hyper.value_bandwidths = {1.0}; },
        "hyper.value_bandwidths: expected 2 values, got 1");
  check([](LearnerOptions& o) { o.hyper.action_bandwidths = {-2.0}; },
        "hyper.action_bandwidths[0] must be positive");
  check([](LearnerOptions& o) { o.hyper.embedding_state_bandwidths = {1.0, 0.0}; },
        "hyper.embedding_state_bandwidths[1] must be positive");
  check([](LearnerOptions& o) { o.action_bounds.high(0) = -10; }, "action_bounds[0]");
  check([](LearnerOptions& o) { o.value_basis_ratio = 0; }, "value_basis_ratio");
  check([](LearnerOptions& o) { o.value_basis_components = -3; },
        "value_basis_components must be >= 0 (0: no cap), got -3");
  check([](LearnerOptions& o) { o.min_policy_noise_variance = -1; }, "min_policy_noise_variance");
  check([](LearnerOptions& o) { o.value_cv_folds = 1; }, "value_cv_folds must be >= 2, got 1");
  check([](LearnerOptions& o) { o.policy_cv_folds = 1; },
        "policy_cv_folds must be 0 (the method's own folds) or >= 2, got 1");
  check([](LearnerOptions& o) { o.policy_cv_folds = -2; }, "policy_cv_folds must be 0");
  check([](LearnerOptions& o) { o.search_step_limit = 1; },
        "search_step_limit must be > 1, got 1");
  check([](LearnerOptions& o) { o.search_range = 0.5; }, "search_range must be > 1, got 0.5");
  check([](LearnerOptions& o) { o.value_cv_scored_folds = -1; },
        "value_cv_scored_folds must be >= 0 (0: all folds), got -1");
  check(
      [](LearnerOptions& o) {
        o.value_cv_by_transition = true;
        o.value_cv = ValueCvCriterion::kMonteCarloReturn;
      },
      "value_cv_by_transition needs whole roll-outs");
  check(
      [](LearnerOptions& o) {
        o.transition_model = TransitionModel::kSamples;
        o.value_cv = ValueCvCriterion::kPredictedTdError;
      },
      "value_cv = td-predicted needs the embedding's prediction");
  check(
      [](LearnerOptions& o) {
        o.transition_model = TransitionModel::kSamples;
        o.value_cv = ValueCvCriterion::kHeldOutDual;
      },
      "value_cv = dual needs the embedding's prediction");
  // ... and the criteria that use the observed s' are accepted with it.
  for (ValueCvCriterion c :
       {ValueCvCriterion::kSampledTdError, ValueCvCriterion::kAbsoluteTdError,
        ValueCvCriterion::kMonteCarloReturn, ValueCvCriterion::kLstdTdError}) {
    LearnerOptions o = PendulumLikeOptions(20, true);
    o.transition_model = TransitionModel::kSamples;
    o.value_cv = c;
    EXPECT_TRUE(o.Validate().ok()) << ValueCvCriterionName(c);
  }
  check([](LearnerOptions& o) { o.update_value_basis_ratio = 1.5; },
        "update_value_basis_ratio must be 0 (off) or in (0, 1), got 1.5");
  check(
      [](LearnerOptions& o) {
        o.censored_policy_cv = true;
        o.policy_cv_weighted_noise = true;
      },
      "censored_policy_cv and policy_cv_weighted_noise");
  check([](LearnerOptions& o) { o.dual.eta_max = 0; }, "dual.eta_min and dual.eta_max");
  EXPECT_FALSE(Learner::Create([] {
                 LearnerOptions o;
                 return o;
               }()).ok());
}

}  // namespace
}  // namespace reps
