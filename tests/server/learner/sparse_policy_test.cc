// The sparse GP policies of Sec. 2.7 against the paper's formulas written out densely (single
// kernel evaluations, pivoted LU solves, PLV and SPGP as GPs with the effective kernel before
// the Woodbury identity), against the exact weighted GP
// of Eq. 16-17 when every state is an inducing input, and their path's two-fold policy CV
// against a refit by hand.
#include "server/learner/sparse_policy.h"

#include <cmath>
#include <limits>
#include <vector>

#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/learner/nystrom.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"
#include "server/learner/window.h"
#include "tests/server/learner/path_fixtures.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

const KernelSpec kSpec{{true, false}, {0.7, 2.0}, 2.5};
const ActionBounds kBounds{Eigen::VectorXd::Constant(2, -5), Eigen::VectorXd::Constant(2, 5)};
constexpr double kNoise = 0.3;

struct Problem {
  Eigen::MatrixXd z, x, y, q;  // inducing, states, actions, query states
  Eigen::VectorXd w;           // weights, used as given: sample i's noise is noise / w_i
  KernelSpec spec = kSpec;
  double noise = kNoise;
  double ridge = 1.0;  // the regression form's l_2 = ridge x noise / variance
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

Eigen::MatrixXd SlowGram(const KernelSpec& spec, const Eigen::MatrixXd& a,
                         const Eigen::MatrixXd& b) {
  Eigen::MatrixXd k(a.rows(), b.rows());
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    for (Eigen::Index j = 0; j < b.rows(); ++j) {
      k(i, j) = GaussianKernel(spec, a.row(i).transpose(), b.row(j).transpose());
    }
  }
  return k;
}

struct Reference {
  Eigen::MatrixXd mean;  // queries x action dims
  Eigen::VectorXd var;
};

// PLV and SPGP as GPs with the effective kernel Q_ab = K_am K_mm^{-1} K_mb (the paper's form
// before the Woodbury identity), observed with noise G = l D (+ Lambda), D_ii = 1 / w_i:
// mu(x) = Q_xn (Q_nn + G)^{-1} y, sigma^2(x) = k(x, x) - Q_xn (Q_nn + G)^{-1} Q_nx + l.
Reference SlowPlvOrSpgp(const Problem& p, bool spgp) {
  Eigen::MatrixXd kmm = SlowGram(p.spec, p.z, p.z);
  kmm.diagonal().array() += NystromMap::kRelativeJitter * p.spec.variance;
  const Eigen::FullPivLU<Eigen::MatrixXd> kmm_lu(kmm);
  const Eigen::MatrixXd kmn = SlowGram(p.spec, p.z, p.x), kmq = SlowGram(p.spec, p.z, p.q);
  const Eigen::MatrixXd qnn = kmn.transpose() * kmm_lu.solve(kmn);
  const Eigen::MatrixXd qqn = kmq.transpose() * kmm_lu.solve(kmn);
  Eigen::VectorXd g = p.noise * p.w.cwiseInverse();
  if (spgp) g.array() += p.spec.variance - qnn.diagonal().array();  // Lambda
  Eigen::MatrixXd cov = qnn;
  cov.diagonal() += g;
  const Eigen::FullPivLU<Eigen::MatrixXd> cov_lu(cov);
  Reference r;
  r.mean = qqn * cov_lu.solve(p.y);
  const Eigen::MatrixXd sol = cov_lu.solve(qqn.transpose());
  r.var.resize(p.q.rows());
  for (Eigen::Index j = 0; j < p.q.rows(); ++j) {
    r.var(j) = p.spec.variance - qqn.row(j).dot(sol.col(j)) + p.noise;
  }
  return r;
}

// The regression-based sparse GP as the paper writes it, with W = diag(w) and
// l_2 = ridge x l / variance.
Reference SlowRegression(const Problem& p) {
  Eigen::MatrixXd kt = SlowGram(p.spec, p.z, p.z);
  kt.diagonal().array() += p.noise;  // K~
  const Eigen::FullPivLU<Eigen::MatrixXd> kt_lu(kt);
  const Eigen::MatrixXd design = kt_lu.solve(SlowGram(p.spec, p.z, p.x)).transpose();
  Eigen::MatrixXd normal = design.transpose() * p.w.asDiagonal() * design;
  normal.diagonal().array() += p.ridge * p.noise / p.spec.variance;
  const Eigen::MatrixXd pseudo =
      normal.fullPivLu().solve(design.transpose() * p.w.asDiagonal() * p.y);
  const Eigen::MatrixXd kmq = SlowGram(p.spec, p.z, p.q);
  Reference r;
  r.mean = kmq.transpose() * kt_lu.solve(pseudo);
  const Eigen::MatrixXd sol = kt_lu.solve(kmq);
  r.var.resize(p.q.rows());
  for (Eigen::Index j = 0; j < p.q.rows(); ++j) {
    r.var(j) = p.spec.variance - kmq.col(j).dot(sol.col(j)) + p.noise;
  }
  return r;
}

Reference Slow(SparsePolicyKind kind, const Problem& p) {
  return kind == SparsePolicyKind::kRegression ? SlowRegression(p)
                                                : SlowPlvOrSpgp(p, kind == SparsePolicyKind::kSpgp);
}

void ExpectMatches(const SparseGpPolicy& policy, const Problem& p, const Reference& r,
                   double tol) {
  Eigen::MatrixXd means;
  Eigen::VectorXd vars;
  policy.EvaluateBatch(p.q, &means, &vars);
  ASSERT_EQ(means.rows(), p.q.rows());
  ASSERT_EQ(means.cols(), r.mean.cols());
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
    ExpectMatches(*policy, p, Slow(kind, p), 1e-7);
    // FitWithNoiseWeights takes the weights as given: 7 w is seven times less noise per sample.
    Problem seven = p;
    seven.w *= 7.0;
    absl::StatusOr<SparseGpPolicy> as_given = SparseGpPolicy::FitWithNoiseWeights(
        kind, kSpec, p.z, p.x, p.y, seven.w, kNoise, kBounds);
    ASSERT_TRUE(as_given.ok()) << as_given.status();
    ExpectMatches(*as_given, seven, Slow(kind, seven), 1e-7);
  }
  // The three are different estimators: PLV and SPGP differ by Lambda, the regression form
  // by its pseudo-outputs.
  const Reference plv = SlowPlvOrSpgp(p, false), spgp = SlowPlvOrSpgp(p, true);
  EXPECT_GT((plv.mean - spgp.mean).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_GT((plv.mean - SlowRegression(p).mean).cwiseAbs().maxCoeff(), 1e-3);
}

TEST(SparsePolicyTest, TheRidgeFactorScalesTheRegressionFormsL2Only) {
  Problem p = MakeProblem(12, 40, 6);
  Problem ridge = p;
  ridge.ridge = 30.0;
  for (SparsePolicyKind kind :
       {SparsePolicyKind::kPlv, SparsePolicyKind::kSpgp, SparsePolicyKind::kRegression}) {
    SCOPED_TRACE(SparsePolicyKindName(kind));
    absl::StatusOr<SparseGpPolicy> one = FitKind(kind, p, p.w);
    absl::StatusOr<SparseGpPolicy> thirty =
        SparseGpPolicy::Fit(kind, kSpec, p.z, p.x, p.y, p.w, kNoise, kBounds, 30.0);
    ASSERT_TRUE(one.ok() && thirty.ok()) << thirty.status();
    Eigen::MatrixXd m1, m30;
    Eigen::VectorXd v1, v30;
    one->EvaluateBatch(p.q, &m1, &v1);
    thirty->EvaluateBatch(p.q, &m30, &v30);
    EXPECT_EQ(v1, v30);  // the variance does not depend on the pseudo-outputs
    if (kind == SparsePolicyKind::kRegression) {
      ExpectMatches(*thirty, ridge, SlowRegression(ridge), 1e-7);
      EXPECT_GT((m1 - m30).cwiseAbs().maxCoeff(), 1e-3);  // the contrast
      // The prior and the noise scaled together (the learner's in-sample noise step) leave
      // the mean as it was, whatever the factor.
      KernelSpec scaled = kSpec;
      scaled.variance *= 3.7;
      absl::StatusOr<SparseGpPolicy> both =
          SparseGpPolicy::Fit(kind, scaled, p.z, p.x, p.y, p.w, 3.7 * kNoise, kBounds, 30.0);
      ASSERT_TRUE(both.ok());
      Eigen::MatrixXd mb;
      Eigen::VectorXd vb;
      both->EvaluateBatch(p.q, &mb, &vb);
      EXPECT_LT((mb - m30).cwiseAbs().maxCoeff(), 1e-9 * (1 + m30.cwiseAbs().maxCoeff()));
    } else {
      EXPECT_EQ(m1, m30);
    }
    for (double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN()}) {
      EXPECT_THAT(std::string(SparseGpPolicy::Fit(kind, kSpec, p.z, p.x, p.y, p.w, kNoise,
                                                  kBounds, bad)
                                  .status()
                                  .message()),
                  HasSubstr("ridge factor must be positive and finite"));
    }
  }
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
  const TransitionData d = testing::SmallPathData(6, 4);
  PathSettings s = testing::SmallPathSettings(20);
  s.value_inducing = d.all_states.topRows(10);
  s.embedding_inducing = d.StateActions().topRows(10);
  s.policy_inducing = d.states.bottomRows(15);
  const HyperParameters h = testing::SmallPathHyper();
  const Eigen::VectorXd w = testing::LogNormalWeights(d.size(), 9);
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
    // The CV: fit on the odd roll-outs, score the even ones, and the other way round, with
    // the window's normalisation of the weights (not each fold's); the weighted Gaussian loss
    // over the held-out steps, divided by the weights' sum. The fits are the dense references.
    auto by_hand = [&](int folds, bool renormalise, double ridge = 1.0) {
      double loss = 0.0;
      for (int held = 0; held < folds; ++held) {
        std::vector<int> train, test;
        for (int i = 0; i < d.size(); ++i) {
          (d.rollout[i] % folds == held ? test : train).push_back(i);
        }
        Problem fold;
        fold.z = s.policy_inducing;
        fold.x = TransitionData::Rows(d.states, train);
        fold.y = TransitionData::Rows(d.policy_actions, train);
        fold.w = TransitionData::Rows(w, train);
        if (renormalise) fold.w /= fold.w.mean();
        fold.q = TransitionData::Rows(d.states, test);
        fold.spec = spec;
        fold.noise = 0.4;
        fold.ridge = ridge;
        const Reference r = Slow(kind, fold);
        loss += WeightedGaussianLoss(TransitionData::Rows(d.policy_actions, test), r.mean, r.var,
                                     TransitionData::Rows(w, test));
      }
      return loss / w.sum();
    };
    const double loss = by_hand(2, false);
    EXPECT_NEAR(path->PolicyCvLoss(d, w, h), loss, 1e-7 * std::abs(loss));
    // The CV normalises the weights it is given to mean 1 over the window first.
    EXPECT_NEAR(path->PolicyCvLoss(d, 7.0 * w, h), loss, 1e-7 * std::abs(loss));
    EXPECT_GT(std::abs(by_hand(2, true) - loss), 1e-4 * std::abs(loss));  // the contrast
    PathSettings three = s;
    three.policy_cv_folds = 3;
    const double loss3 = by_hand(3, false);
    EXPECT_NEAR(MakeSparsePolicyPath(three, kind)->PolicyCvLoss(d, w, h), loss3,
                1e-7 * std::abs(loss3));
    // It is not the feature path's leave-one-roll-out loss.
    EXPECT_GT(std::abs(features->PolicyCvLoss(d, w, h) - loss), 1e-3 * std::abs(loss));
    // The regression form's l_2 factor reaches the fits and the CV; the other kinds ignore it.
    HyperParameters ridged = h;
    ridged.policy_ridge_factor = 30.0;
    if (kind == SparsePolicyKind::kRegression) {
      const double loss30 = by_hand(2, false, 30.0);
      EXPECT_GT(std::abs(loss30 - loss), 1e-4 * std::abs(loss));
      EXPECT_NEAR(path->PolicyCvLoss(d, w, ridged), loss30, 1e-7 * std::abs(loss30));
    } else {
      EXPECT_EQ(path->PolicyCvLoss(d, w, ridged), path->PolicyCvLoss(d, w, h));
    }
    absl::StatusOr<FittedPolicy> fitted30 = path->FitPolicy(d, w, ridged);
    absl::StatusOr<SparseGpPolicy> direct30 = SparseGpPolicy::Fit(
        kind, spec, s.policy_inducing, d.states, d.policy_actions, w, 0.4, s.bounds, 30.0);
    ASSERT_TRUE(fitted30.ok() && direct30.ok());
    fitted30->policy->Evaluate(d.states.row(3).transpose(), &m1, &v1);
    direct30->Evaluate(d.states.row(3).transpose(), &m2, &v2);
    EXPECT_EQ(m1, m2);
  }
}

}  // namespace
}  // namespace reps
