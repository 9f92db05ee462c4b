// The sparse GP policies of Sec. 2.7 against the paper's formulas written out densely (single
// kernel evaluations, pivoted LU solves, the pre-Woodbury forms), against the exact weighted GP
// of Eq. 16-17 when every state is an inducing input, and their path's two-fold policy CV
// against a refit by hand.
#include "server/learner/sparse_policy.h"

#include <cmath>
#include <vector>

#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/learner/nystrom.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"
#include "server/learner/window.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

const KernelSpec kSpec{{true, false}, {0.7, 2.0}, 2.5};
const ActionBounds kBounds{Eigen::VectorXd::Constant(2, -5), Eigen::VectorXd::Constant(2, 5)};
constexpr double kNoise = 0.3;

struct Problem {
  Eigen::MatrixXd z, x, y, q;  // inducing, states, actions (2 dims), query states
  Eigen::VectorXd w;           // weights, mean 1
};

Problem MakeProblem(int m, int n, uint64_t seed) {
  Rng rng(seed);
  Problem p;
  p.x = testing::RandomMatrix(n, 2, rng, 1.5);
  p.z = p.x.topRows(m) + testing::RandomMatrix(m, 2, rng, 0.1);  // near some states
  p.y = testing::RandomMatrix(n, 2, rng, 2.0);
  p.q = testing::RandomMatrix(9, 2, rng, 1.5);
  p.w.resize(n);
  for (int i = 0; i < n; ++i) p.w(i) = std::exp(1.5 * rng.Normal());
  p.w /= p.w.mean();
  return p;
}

Eigen::MatrixXd SlowGram(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  Eigen::MatrixXd k(a.rows(), b.rows());
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    for (Eigen::Index j = 0; j < b.rows(); ++j) {
      k(i, j) = GaussianKernel(kSpec, a.row(i).transpose(), b.row(j).transpose());
    }
  }
  return k;
}

struct Reference {
  Eigen::MatrixXd mean;  // queries x action dims
  Eigen::VectorXd var;
};

// PLV and SPGP as the paper first writes them (before the Woodbury identity):
// mu(x) = k_m(x)^T K_mm^{-1} K_mn (K_nm K_mm^{-1} K_mn + G)^{-1} y, G = l D (+ Lambda);
// sigma^2(x) = k(x, x) - k_m(x)^T (K_mm^{-1} - Q^{-1}) k_m(x) + l, Q = K_mm + K_mn G^{-1} K_nm.
Reference SlowPlvOrSpgp(const Problem& p, bool spgp) {
  Eigen::MatrixXd kmm = SlowGram(p.z, p.z);
  kmm.diagonal().array() += NystromMap::kRelativeJitter * kSpec.variance;
  const Eigen::MatrixXd kmn = SlowGram(p.z, p.x);
  const Eigen::FullPivLU<Eigen::MatrixXd> kmm_lu(kmm);
  const Eigen::MatrixXd kmm_inv_kmn = kmm_lu.solve(kmn);
  Eigen::VectorXd g = kNoise * p.w.cwiseInverse();
  if (spgp) {
    for (Eigen::Index i = 0; i < p.x.rows(); ++i) {
      g(i) += kSpec.variance - kmn.col(i).dot(kmm_inv_kmn.col(i));
    }
  }
  Eigen::MatrixXd cov = kmn.transpose() * kmm_inv_kmn;  // K_nm K_mm^{-1} K_mn
  cov.diagonal() += g;
  const Eigen::MatrixXd alpha = cov.fullPivLu().solve(p.y);
  const Eigen::MatrixXd kmq = SlowGram(p.z, p.q);
  Reference r;
  r.mean = kmq.transpose() * kmm_lu.solve(kmn * alpha);
  const Eigen::MatrixXd q = kmm + kmn * g.cwiseInverse().asDiagonal() * kmn.transpose();
  const Eigen::MatrixXd diff = kmm_lu.solve(kmq) - q.fullPivLu().solve(kmq);
  r.var.resize(p.q.rows());
  for (Eigen::Index j = 0; j < p.q.rows(); ++j) {
    r.var(j) = kSpec.variance - kmq.col(j).dot(diff.col(j)) + kNoise;
  }
  return r;
}

// The regression-based sparse GP as the paper writes it, with W = diag(w) and l_2 = l / variance.
Reference SlowRegression(const Problem& p) {
  Eigen::MatrixXd kt = SlowGram(p.z, p.z);
  kt.diagonal().array() += kNoise;  // K~
  const Eigen::FullPivLU<Eigen::MatrixXd> kt_lu(kt);
  const Eigen::MatrixXd design = kt_lu.solve(SlowGram(p.z, p.x)).transpose();  // K_nm K~^{-1}
  Eigen::MatrixXd normal = design.transpose() * p.w.asDiagonal() * design;
  normal.diagonal().array() += kNoise / kSpec.variance;
  const Eigen::MatrixXd pseudo =
      normal.fullPivLu().solve(design.transpose() * p.w.asDiagonal() * p.y);
  const Eigen::MatrixXd kmq = SlowGram(p.z, p.q);
  Reference r;
  r.mean = kmq.transpose() * kt_lu.solve(pseudo);
  const Eigen::MatrixXd sol = kt_lu.solve(kmq);
  r.var.resize(p.q.rows());
  for (Eigen::Index j = 0; j < p.q.rows(); ++j) {
    r.var(j) = kSpec.variance - kmq.col(j).dot(sol.col(j)) + kNoise;
  }
  return r;
}

void ExpectMatches(const SparseGpPolicy& policy, const Problem& p, const Reference& r,
                   double tol) {
  Eigen::MatrixXd means;
  Eigen::VectorXd vars;
  policy.EvaluateBatch(p.q, &means, &vars);
  ASSERT_EQ(means.rows(), p.q.rows());
  ASSERT_EQ(means.cols(), 2);
  EXPECT_LT((means - r.mean).cwiseAbs().maxCoeff(), tol * (1 + r.mean.cwiseAbs().maxCoeff()));
  EXPECT_LT((vars - r.var).cwiseAbs().maxCoeff(), tol * (1 + r.var.cwiseAbs().maxCoeff()));
  // Evaluate (one state) gives the batch's numbers.
  for (Eigen::Index j = 0; j < p.q.rows(); j += 4) {
    Eigen::VectorXd mean;
    double var = 0;
    policy.Evaluate(p.q.row(j).transpose(), &mean, &var);
    EXPECT_NEAR((mean - means.row(j).transpose()).cwiseAbs().maxCoeff(), 0.0, 1e-10);
    EXPECT_NEAR(var, vars(j), 1e-10);
  }
}

absl::StatusOr<SparseGpPolicy> FitKind(SparsePolicyKind kind, const Problem& p,
                                       const Eigen::VectorXd& w) {
  return SparseGpPolicy::Fit(kind, kSpec, p.z, p.x, p.y, w, kNoise, kBounds);
}

TEST(SparsePolicyTest, EachKindIsThePapersFormula) {
  const Problem p = MakeProblem(12, 40, 3);
  for (SparsePolicyKind kind :
       {SparsePolicyKind::kPlv, SparsePolicyKind::kSpgp, SparsePolicyKind::kRegression}) {
    SCOPED_TRACE(SparsePolicyKindName(kind));
    absl::StatusOr<SparseGpPolicy> policy = FitKind(kind, p, p.w);
    ASSERT_TRUE(policy.ok()) << policy.status();
    EXPECT_EQ(policy->num_inducing(), 12);
    EXPECT_EQ(policy->state_dim(), 2);
    EXPECT_EQ(policy->action_dim(), 2);
    const Reference r = kind == SparsePolicyKind::kRegression
                            ? SlowRegression(p)
                            : SlowPlvOrSpgp(p, kind == SparsePolicyKind::kSpgp);
    ExpectMatches(*policy, p, r, 1e-7);
  }
  // The three are different estimators: PLV and SPGP differ by Lambda, the regression form
  // by its pseudo-outputs.
  const Reference plv = SlowPlvOrSpgp(p, false), spgp = SlowPlvOrSpgp(p, true);
  EXPECT_GT((plv.mean - spgp.mean).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_GT((plv.mean - SlowRegression(p).mean).cwiseAbs().maxCoeff(), 1e-3);
}

TEST(SparsePolicyTest, EveryStateAnInducingInputIsTheWeightedGp) {
  // With Z = X the effective kernel is the exact one (up to the jitter) and Lambda vanishes:
  // PLV and SPGP are Eq. 16-17.
  Problem p = MakeProblem(30, 30, 8);
  p.z = p.x;
  absl::StatusOr<KernelPolicy> gp = KernelPolicy::Fit(kSpec, p.x, p.y, p.w, kNoise, kBounds);
  ASSERT_TRUE(gp.ok()) << gp.status();
  Eigen::MatrixXd gp_means;
  Eigen::VectorXd gp_vars;
  gp->EvaluateBatch(p.q, &gp_means, &gp_vars);
  for (SparsePolicyKind kind : {SparsePolicyKind::kPlv, SparsePolicyKind::kSpgp}) {
    SCOPED_TRACE(SparsePolicyKindName(kind));
    absl::StatusOr<SparseGpPolicy> policy = FitKind(kind, p, p.w);
    ASSERT_TRUE(policy.ok()) << policy.status();
    ExpectMatches(*policy, p, {gp_means, gp_vars}, 1e-4);
  }
}

TEST(SparsePolicyTest, WeightsActByTheirRatiosAndPullTheMean) {
  const Problem p = MakeProblem(12, 40, 5);
  Eigen::VectorXd heavy = p.w;
  heavy(7) *= 1e4;  // one sample dominates
  for (SparsePolicyKind kind :
       {SparsePolicyKind::kPlv, SparsePolicyKind::kSpgp, SparsePolicyKind::kRegression}) {
    SCOPED_TRACE(SparsePolicyKindName(kind));
    absl::StatusOr<SparseGpPolicy> a = FitKind(kind, p, p.w);
    absl::StatusOr<SparseGpPolicy> scaled = FitKind(kind, p, 7.0 * p.w);
    absl::StatusOr<SparseGpPolicy> h = FitKind(kind, p, heavy);
    ASSERT_TRUE(a.ok() && scaled.ok() && h.ok());
    Eigen::VectorXd ma, ms, mh;
    double va, vs, vh;
    const Eigen::VectorXd s7 = p.x.row(7).transpose();
    a->Evaluate(s7, &ma, &va);
    scaled->Evaluate(s7, &ms, &vs);
    h->Evaluate(s7, &mh, &vh);
    EXPECT_LT((ma - ms).cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_NEAR(va, vs, 1e-9);
    // The heavy sample's action is closer to the mean at its state than before.
    const Eigen::VectorXd y7 = p.y.row(7).transpose();
    EXPECT_LT((mh - y7).norm(), 0.5 * (ma - y7).norm());
    EXPECT_GE(vh, kNoise);  // never below the noise
  }
}

TEST(SparsePolicyTest, BadInputsAreRefusedByName) {
  const Problem p = MakeProblem(6, 20, 2);
  auto fit = [&](KernelSpec spec, const Eigen::MatrixXd& z, const Eigen::MatrixXd& y,
                 const Eigen::VectorXd& w, double noise) {
    return SparseGpPolicy::Fit(SparsePolicyKind::kSpgp, std::move(spec), z, p.x, y, w, noise,
                               kBounds)
        .status();
  };
  EXPECT_TRUE(fit(kSpec, p.z, p.y, p.w, kNoise).ok());
  EXPECT_THAT(std::string(fit(kSpec, p.z, p.y, p.w, 0.0).message()),
              HasSubstr("noise variance must be positive and finite, got 0"));
  KernelSpec bad = kSpec;
  bad.variance = -1;
  EXPECT_THAT(std::string(fit(bad, p.z, p.y, p.w, kNoise).message()),
              HasSubstr("prior variance must be positive"));
  bad = kSpec;
  bad.bandwidths[1] = 0;
  EXPECT_THAT(std::string(fit(bad, p.z, p.y, p.w, kNoise).message()),
              HasSubstr("bandwidth of dim 1 is 0"));
  EXPECT_THAT(std::string(fit(kSpec, Eigen::MatrixXd(0, 2), p.y, p.w, kNoise).message()),
              HasSubstr("inducing inputs 0 x 2"));
  EXPECT_THAT(std::string(fit(kSpec, p.z, p.y.topRows(5), p.w, kNoise).message()),
              HasSubstr("actions 5 x 2"));
  Eigen::VectorXd w = p.w;
  w(3) = -1;
  EXPECT_THAT(std::string(fit(kSpec, p.z, p.y, w, kNoise).message()),
              HasSubstr("weights need finite values >= 0"));
  Eigen::MatrixXd z = p.z;
  z(0, 0) = NAN;
  EXPECT_THAT(std::string(fit(kSpec, z, p.y, p.w, kNoise).message()), HasSubstr("must be finite"));
  EXPECT_STREQ(SparsePolicyKindName(SparsePolicyKind::kRegression), "sparse-gp");
}

TEST(SparsePolicyTest, PathFitsTheSparsePolicyAndItsCvIsTwoFoldsByHand) {
  auto window = FlattenWindow(testing::PendulumRollouts(6, 4, 0.85, 15), 2, 1);
  ASSERT_TRUE(window.ok()) << window.status();
  const TransitionData& d = *window;
  PathSettings s;
  s.periodic = {true, false};
  s.groups = {0, 1};
  s.bounds = {Eigen::VectorXd::Constant(1, -5), Eigen::VectorXd::Constant(1, 5)};
  s.num_features_value = s.num_features_embedding = s.num_features_policy = 20;
  s.value_inducing = d.all_states.topRows(10);
  s.embedding_inducing = d.StateActions().topRows(10);
  s.policy_inducing = d.states.bottomRows(15);
  HyperParameters h;
  h.value_bandwidths = {0.8, 2.0};
  h.action_bandwidths = {1.5};
  h.embedding_regularizer = 0.05;
  h.policy_bandwidths = {0.7, 1.8};
  h.policy_prior_variance = 3.0;
  h.policy_noise_variance = 0.4;
  Rng rng(9);
  Eigen::VectorXd w(d.size());
  for (int i = 0; i < d.size(); ++i) w(i) = std::exp(rng.Normal());
  w /= w.mean();
  const KernelSpec spec{s.periodic, h.policy_bandwidths, h.policy_prior_variance};

  for (SparsePolicyKind kind :
       {SparsePolicyKind::kPlv, SparsePolicyKind::kSpgp, SparsePolicyKind::kRegression}) {
    SCOPED_TRACE(SparsePolicyKindName(kind));
    const std::unique_ptr<LearnerPath> path = MakeSparsePolicyPath(s, kind);
    // The dual and the embedding's CV are the feature path's with the same settings.
    const std::unique_ptr<LearnerPath> features = MakeFeaturePath(s);
    auto design = path->BuildDesign(d, h), feature_design = features->BuildDesign(d, h);
    ASSERT_TRUE(design.ok() && feature_design.ok());
    EXPECT_EQ(design->design, feature_design->design);
    EXPECT_EQ(path->EmbeddingCvError(d, h), features->EmbeddingCvError(d, h));
    // FitPolicy: the sparse policy at the policy's inducing inputs.
    absl::StatusOr<FittedPolicy> fitted = path->FitPolicy(d, w, h);
    ASSERT_TRUE(fitted.ok()) << fitted.status();
    EXPECT_FALSE(fitted->feature_policy.has_value());
    absl::StatusOr<SparseGpPolicy> direct = SparseGpPolicy::Fit(
        kind, spec, s.policy_inducing, d.states, d.policy_actions, w, 0.4, s.bounds);
    ASSERT_TRUE(direct.ok());
    Eigen::VectorXd m1, m2;
    double v1, v2;
    fitted->policy->Evaluate(d.states.row(3).transpose(), &m1, &v1);
    direct->Evaluate(d.states.row(3).transpose(), &m2, &v2);
    EXPECT_EQ(m1, m2);
    EXPECT_EQ(v1, v2);
    // The CV: fit on the odd roll-outs, score the even ones, and the other way round; the
    // weighted Gaussian loss over the held-out steps, divided by the weights' sum.
    double loss = 0.0;
    for (int held = 0; held < 2; ++held) {
      std::vector<int> train, test;
      for (int i = 0; i < d.size(); ++i) {
        (d.rollout[i] % 2 == held ? test : train).push_back(i);
      }
      absl::StatusOr<SparseGpPolicy> fold = SparseGpPolicy::Fit(
          kind, spec, s.policy_inducing, TransitionData::Rows(d.states, train),
          TransitionData::Rows(d.policy_actions, train), TransitionData::Rows(w, train), 0.4,
          s.bounds);
      ASSERT_TRUE(fold.ok());
      Eigen::MatrixXd means;
      Eigen::VectorXd vars;
      fold->EvaluateBatch(TransitionData::Rows(d.states, test), &means, &vars);
      loss += WeightedGaussianLoss(TransitionData::Rows(d.policy_actions, test), means, vars,
                                   TransitionData::Rows(w, test));
    }
    loss /= w.sum();
    EXPECT_NEAR(path->PolicyCvLoss(d, w, h), loss, 1e-9 * std::abs(loss));
    // It is not the feature path's leave-one-roll-out loss.
    EXPECT_GT(std::abs(features->PolicyCvLoss(d, w, h) - loss), 1e-3 * std::abs(loss));
  }
}

}  // namespace
}  // namespace reps
