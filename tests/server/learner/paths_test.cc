// The Sec. 2.6 objectives of both paths against slow, dense reference computations.
#include "server/learner/paths.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "Eigen/LU"
#include "Eigen/SVD"
#include "client/runtime/feature_map.h"
#include "gtest/gtest.h"
#include "server/learner/dual.h"
#include "server/learner/embedding.h"
#include "server/learner/learner.h"
#include "server/learner/kernels.h"
#include "server/learner/policy_fit.h"
#include "tests/server/learner/path_fixtures.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using testing::LogNormalWeights;
using testing::SmallPathData;
using testing::SmallPathHyper;
using testing::SmallPathSettings;

std::vector<std::vector<int>> RowsByRollout(const TransitionData& d) {
  std::vector<std::vector<int>> rows(d.num_rollouts);
  for (int i = 0; i < d.size(); ++i) rows[d.rollout[i]].push_back(i);
  return rows;
}

// The policy CV's folds as PathSettings::policy_cv_folds says: one per roll-out (0), or
// roll-out r in fold r mod k.
std::vector<std::vector<int>> PolicyFoldRows(const PathSettings& s, const TransitionData& d) {
  if (s.policy_cv_folds < 2) return RowsByRollout(d);
  std::vector<std::vector<int>> rows(s.policy_cv_folds);
  for (int i = 0; i < d.size(); ++i) rows[d.rollout[i] % s.policy_cv_folds].push_back(i);
  return rows;
}

struct Prediction {
  double mean = 0, var = 0;
};

// The complement of a roll-out's transitions.
std::vector<int> TrainingRows(const TransitionData& d, const std::vector<int>& test) {
  std::vector<int> train;
  for (int i = 0; i < d.size(); ++i) {
    if (std::find(test.begin(), test.end(), i) == test.end()) train.push_back(i);
  }
  return train;
}

// Per transition, the prediction of Eq. 15 refitted densely (explicit inverse of the posterior
// precision) to `targets` on every other roll-out: the feature path's policy CV written out.
std::vector<Prediction> DenseFeatureRefits(const PathSettings& s, const HyperParameters& h,
                                           const TransitionData& d, const Eigen::VectorXd& w,
                                           const Eigen::MatrixXd& targets) {
  const int num = s.num_features_policy;
  auto map = FeatureMap::Create({s.periodic, ExpandGroups(h.policy_bandwidths, s.groups), num,
                                 s.seed_policy});
  EXPECT_TRUE(map.ok());
  const Eigen::MatrixXd phi = map->FeaturesBatch(d.states);
  const double beta = 1 / h.policy_noise_variance, alpha = 1 / h.policy_prior_variance;
  std::vector<Prediction> out(d.size());
  for (const std::vector<int>& test : PolicyFoldRows(s, d)) {
    Eigen::MatrixXd p = alpha * Eigen::MatrixXd::Identity(num, num);
    Eigen::VectorXd b = Eigen::VectorXd::Zero(num);
    for (int i : TrainingRows(d, test)) {
      p += beta * w(i) * phi.row(i).transpose() * phi.row(i);
      b += beta * w(i) * phi.row(i).transpose() * targets(i, 0);
    }
    const Eigen::MatrixXd s_n = p.fullPivLu().inverse();
    for (int i : test) {
      const Eigen::VectorXd f = phi.row(i).transpose();
      out[i] = {f.dot(s_n * b), f.dot(s_n * f) + h.policy_noise_variance};
    }
  }
  return out;
}

// The same for Eq. 16-17 (explicit inverse of K + l D): the kernel path's policy CV.
std::vector<Prediction> DenseKernelRefits(const PathSettings& s, const HyperParameters& h,
                                          const TransitionData& d, const Eigen::VectorXd& w,
                                          const Eigen::MatrixXd& targets) {
  const KernelSpec k{s.periodic, ExpandGroups(h.policy_bandwidths, s.groups),
                     h.policy_prior_variance};
  std::vector<Prediction> out(d.size());
  for (const std::vector<int>& test : PolicyFoldRows(s, d)) {
    const std::vector<int> train = TrainingRows(d, test);
    const Eigen::MatrixXd st = TransitionData::Rows(d.states, train);
    Eigen::MatrixXd a = GaussianGram(k, st, st);
    for (std::size_t j = 0; j < train.size(); ++j) a(j, j) += h.policy_noise_variance / w(train[j]);
    const Eigen::MatrixXd a_inv = a.fullPivLu().inverse();
    const Eigen::VectorXd y = TransitionData::Rows(targets, train).col(0);
    for (int i : test) {
      const Eigen::VectorXd kq = GaussianGram(k, st, d.states.row(i)).col(0);
      out[i] = {kq.dot(a_inv * y),
                h.policy_prior_variance + h.policy_noise_variance - kq.dot(a_inv * kq)};
    }
  }
  return out;
}

double GaussTerm(double a, double mean, double var) {
  return 0.5 * std::log(2 * M_PI * var) + 0.5 * (a - mean) * (a - mean) / var;
}

// sum_i w_i term(i, prediction_i) / sum_i w_i.
template <typename Term>
double WeightedMeanLoss(const std::vector<Prediction>& pred, const Eigen::VectorXd& w,
                        Term term) {
  double loss = 0;
  for (std::size_t i = 0; i < pred.size(); ++i) {
    loss += w(static_cast<Eigen::Index>(i)) * term(static_cast<int>(i), pred[i]);
  }
  return loss / w.sum();
}

TEST(PathsTest, FeaturePolicyCvLossEqualsDenseRefits) {
  const PathSettings s = SmallPathSettings(30);
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(6, 1);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 2);
  const double loss = WeightedMeanLoss(
      DenseFeatureRefits(s, h, d, w, d.actions), w,
      [&](int i, const Prediction& p) { return GaussTerm(d.actions(i, 0), p.mean, p.var); });
  EXPECT_NEAR(MakeFeaturePath(s)->PolicyCvLoss(d, w, h), loss, 1e-6 * std::abs(loss));
}

TEST(PathsTest, PolicyCvFoldsGroupRollOutsOnBothPaths) {
  // policy_cv_folds = 3 on 6 roll-outs: roll-outs {0, 3}, {1, 4}, {2, 5} held out together.
  PathSettings s = SmallPathSettings(30);
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(6, 1);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 2);
  auto loss_of = [&](const std::vector<Prediction>& pred) {
    return WeightedMeanLoss(pred, w, [&](int i, const Prediction& p) {
      return GaussTerm(d.actions(i, 0), p.mean, p.var);
    });
  };
  const double feature_per_rollout = MakeFeaturePath(s)->PolicyCvLoss(d, w, h);
  const double kernel_per_rollout = MakeKernelPath(s)->PolicyCvLoss(d, w, h);
  s.policy_cv_folds = 3;
  const double feature_loss = loss_of(DenseFeatureRefits(s, h, d, w, d.actions));
  const double kernel_loss = loss_of(DenseKernelRefits(s, h, d, w, d.actions));
  EXPECT_NEAR(MakeFeaturePath(s)->PolicyCvLoss(d, w, h), feature_loss,
              1e-6 * std::abs(feature_loss));
  EXPECT_NEAR(MakeKernelPath(s)->PolicyCvLoss(d, w, h), kernel_loss, 1e-6 * std::abs(kernel_loss));
  // Holding out more per fit is a different score.
  EXPECT_GT(std::abs(feature_loss - feature_per_rollout), 1e-3 * std::abs(feature_loss));
  EXPECT_GT(std::abs(kernel_loss - kernel_per_rollout), 1e-3 * std::abs(kernel_loss));
  // More folds than roll-outs: one per roll-out.
  s.policy_cv_folds = 50;
  EXPECT_NEAR(MakeFeaturePath(s)->PolicyCvLoss(d, w, h), feature_per_rollout,
              1e-12 * std::abs(feature_per_rollout));
}

// Phi(x) by Simpson's rule over [x - 14, x] (the mass below x - 14 is below 1e-40 of Phi(x)
// for x <= 0), or 1 - the mass above x for x > 0.
double SlowNormalCdf(double x) {
  const double lo = x <= 0 ? x - 14.0 : x, hi = x <= 0 ? x : x + 14.0;
  const int n = 20000;
  const double h = (hi - lo) / n;
  auto phi = [](double t) { return std::exp(-0.5 * t * t) / std::sqrt(2 * M_PI); };
  double sum = phi(lo) + phi(hi);
  for (int i = 1; i < n; ++i) sum += (i % 2 ? 4.0 : 2.0) * phi(lo + i * h);
  const double mass = sum * h / 3.0;
  return x <= 0 ? mass : 1.0 - mass;
}

TEST(PathsTest, LogNormalCdfMatchesNumericalIntegrationIntoTheFarTail) {
  for (double x : {-37.0, -31.0, -30.0, -29.9, -12.0, -3.0, -0.5, 0.0, 1.0, 2.5}) {
    const double want = std::log(SlowNormalCdf(x));
    EXPECT_NEAR(LogNormalCdf(x), want, 1e-6 * std::max(1.0, std::abs(want))) << x;
  }
}

TEST(PathsTest, CensoredLossScoresClippedDrawsByTheirTailProbability) {
  const ActionBounds b{Eigen::Vector2d(-1.0, -2.0), Eigen::Vector2d(1.0, 2.0)};
  Eigen::MatrixXd raw(3, 2), applied(3, 2), means(3, 2);
  raw << 0.3, 2.5,  // dim 1 clipped at its upper bound
      -1.7, -0.4,   // dim 0 clipped at its lower bound
      1.0, 0.0;     // exactly at the bound but not clipped: an ordinary draw
  applied << 0.3, 2.0, -1.0, -0.4, 1.0, 0.0;
  means << 0.1, 1.2, -0.2, 0.3, 0.8, -0.1;
  const Eigen::Vector3d var(0.5, 2.0, 0.3), w(1.5, 0.7, 1.1);
  const auto gauss = GaussTerm;
  const double want =
      w(0) * (gauss(0.3, 0.1, 0.5) - std::log(SlowNormalCdf((1.2 - 2.0) / std::sqrt(0.5)))) +
      w(1) * (-std::log(SlowNormalCdf((-1.0 + 0.2) / std::sqrt(2.0))) + gauss(-0.4, 0.3, 2.0)) +
      w(2) * (gauss(1.0, 0.8, 0.3) + gauss(0.0, -0.1, 0.3));
  EXPECT_NEAR(WeightedCensoredGaussianLoss(raw, applied, b, means, var, w), want, 1e-9);
  // Nothing clipped: the plain loss of the draws.
  EXPECT_NEAR(WeightedCensoredGaussianLoss(applied, applied, b, means, var, w),
              WeightedGaussianLoss(applied, means, var, w), 1e-12);
}

TEST(PathsTest, CensoredPolicyCvLossEqualsDenseRefitsOnBothPaths) {
  // Dense leave-one-roll-out-out refits on the draws (DenseFeatureRefits, DenseKernelRefits),
  // scored with the censored term where the draw was clipped to +-5.
  PathSettings s = SmallPathSettings(30);
  s.censored_policy_cv = true;
  const HyperParameters h = SmallPathHyper();
  TransitionData d = SmallPathData(6, 5);
  d.policy_actions = d.actions;
  int clipped = 0;
  for (int i = 0; i < d.size(); i += 3) {  // every third step drew beyond a bound
    const double sign = i % 2 ? 1.0 : -1.0;
    d.policy_actions(i, 0) = sign * (5.0 + 0.5 + 0.1 * (i % 7));
    d.actions(i, 0) = sign * 5.0;
    ++clipped;
  }
  ASSERT_GT(clipped, 5);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 6);
  auto term = [&](int i, const Prediction& p) {
    if (d.policy_actions(i, 0) != d.actions(i, 0)) {
      const double z = d.actions(i, 0) > 0 ? (p.mean - 5.0) : (-5.0 - p.mean);
      return -std::log(SlowNormalCdf(z / std::sqrt(p.var)));
    }
    return GaussTerm(d.policy_actions(i, 0), p.mean, p.var);
  };
  const double feature_loss =
      WeightedMeanLoss(DenseFeatureRefits(s, h, d, w, d.policy_actions), w, term);
  const double kernel_loss =
      WeightedMeanLoss(DenseKernelRefits(s, h, d, w, d.policy_actions), w, term);
  EXPECT_NEAR(MakeFeaturePath(s)->PolicyCvLoss(d, w, h), feature_loss,
              1e-6 * std::abs(feature_loss));
  EXPECT_NEAR(MakeKernelPath(s)->PolicyCvLoss(d, w, h), kernel_loss, 1e-6 * std::abs(kernel_loss));
  // Off, the same data are scored by the draws' density: a different number.
  s.censored_policy_cv = false;
  EXPECT_GT(std::abs(MakeFeaturePath(s)->PolicyCvLoss(d, w, h) - feature_loss),
            1e-3 * std::abs(feature_loss));
}

TEST(PathsTest, WeightedNoiseLossScoresEachStepWithNoiseOverItsWeight) {
  Eigen::MatrixXd a(3, 1), m(3, 1);
  a << 0.5, -1.0, 2.0;
  m << 0.1, 0.4, 2.5;
  // variances: epistemic part 0.2, 0.0, 1.0 plus the noise 0.5
  const Eigen::Vector3d var(0.7, 0.5, 1.5), w(2.0, 0.25, 1.0);
  const double want = GaussTerm(0.5, 0.1, 0.2 + 0.5 / 2.0) + GaussTerm(-1.0, 0.4, 0.5 / 0.25) +
                      GaussTerm(2.0, 2.5, 1.0 + 0.5);
  EXPECT_NEAR(WeightedNoiseGaussianLoss(a, m, var, w, 0.5), want, 1e-12);
}

TEST(PathsTest, WeightedNoisePolicyCvLossEqualsDenseRefitsOnBothPaths) {
  // The same dense leave-one-roll-out-out refits, each held-out step scored unweighted with
  // its noise l / w_i: sigma_f^2 + l / w_i = prediction variance - l + l / w_i.
  PathSettings s = SmallPathSettings(30);
  s.policy_cv_weighted_noise = true;
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(6, 7);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 8);
  const double l = h.policy_noise_variance;
  auto term = [&](int i, const Prediction& p) {
    return GaussTerm(d.actions(i, 0), p.mean, p.var - l + l / w(i)) / w(i);
  };
  // WeightedMeanLoss multiplies by w_i and divides by sum w: the unweighted sum / sum w.
  const double feature_loss = WeightedMeanLoss(DenseFeatureRefits(s, h, d, w, d.actions), w, term);
  const double kernel_loss = WeightedMeanLoss(DenseKernelRefits(s, h, d, w, d.actions), w, term);
  EXPECT_NEAR(MakeFeaturePath(s)->PolicyCvLoss(d, w, h), feature_loss,
              1e-6 * std::abs(feature_loss));
  EXPECT_NEAR(MakeKernelPath(s)->PolicyCvLoss(d, w, h), kernel_loss, 1e-6 * std::abs(kernel_loss));
  // Off, the weighted likelihood: a different number.
  s.policy_cv_weighted_noise = false;
  EXPECT_GT(std::abs(MakeFeaturePath(s)->PolicyCvLoss(d, w, h) - feature_loss),
            1e-3 * std::abs(feature_loss));
}

TEST(PathsTest, KernelPolicyCvLossEqualsDenseRefits) {
  const PathSettings s = SmallPathSettings(30);
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(5, 3);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 4);
  const double loss = WeightedMeanLoss(
      DenseKernelRefits(s, h, d, w, d.actions), w,
      [&](int i, const Prediction& p) { return GaussTerm(d.actions(i, 0), p.mean, p.var); });
  EXPECT_NEAR(MakeKernelPath(s)->PolicyCvLoss(d, w, h), loss, 1e-7 * std::abs(loss));
}

TEST(PathsTest, FeatureEmbeddingCvErrorEqualsTheGramWeightedError) {
  // Sec. 2.6: sum over held-out i of e_i^T G e_i, G = Z~^T Z~ over all window states, with
  // e_i the error of the ridge prediction of z(s'_i) from psi(s_i, a_i); two folds by roll-out.
  const PathSettings s = SmallPathSettings(25);
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(6, 5);
  auto zmap = FeatureMap::Create({s.periodic, ExpandGroups(h.value_bandwidths, s.groups), 25,
                                  s.seed_value});
  auto psimap = FeatureMap::Create({{true, false, false}, {0.8, 2.0, 1.5}, 25, s.seed_embedding});
  ASSERT_TRUE(zmap.ok() && psimap.ok());
  const Eigen::MatrixXd z_all = zmap->FeaturesBatch(d.all_states);
  const Eigen::MatrixXd g = z_all.transpose() * z_all;
  Eigen::MatrixXd sa(d.size(), 3);
  sa << d.states, d.actions;
  const Eigen::MatrixXd psi = psimap->FeaturesBatch(sa);
  const Eigen::MatrixXd z_next = TransitionData::Rows(z_all, d.next_row);
  const auto folds = TwoFolds(d.num_rollouts);
  double total = 0;
  for (int f = 0; f < 2; ++f) {
    std::vector<int> train, test;
    for (int i = 0; i < d.size(); ++i) {
      const bool in_test =
          std::find(folds[f].begin(), folds[f].end(), d.rollout[i]) != folds[f].end();
      (in_test ? test : train).push_back(i);
    }
    const Eigen::MatrixXd pt = TransitionData::Rows(psi, train);
    const Eigen::MatrixXd wgt = (pt.transpose() * pt + h.embedding_regularizer *
                                 Eigen::MatrixXd::Identity(25, 25)).fullPivLu()
                                    .solve(pt.transpose() * TransitionData::Rows(z_next, train));
    const Eigen::MatrixXd e =
        TransitionData::Rows(z_next, test) - TransitionData::Rows(psi, test) * wgt;
    total += (e * g * e.transpose()).trace();
  }
  total /= d.size();
  EXPECT_NEAR(MakeFeaturePath(s)->EmbeddingCvError(d, h), total, 1e-6 * total);
}

TEST(PathsTest, KernelEmbeddingCvErrorEqualsTheDefinition) {
  const PathSettings s = SmallPathSettings(25);
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(4, 6);
  const KernelSpec ks{s.periodic, ExpandGroups(h.value_bandwidths, s.groups), 1.0};
  const KernelSpec ka{{false}, h.action_bandwidths, 1.0};
  const auto folds = TwoFolds(d.num_rollouts);
  const Eigen::MatrixXd next = TransitionData::Rows(d.all_states, d.next_row);
  double total = 0;
  for (int f = 0; f < 2; ++f) {
    std::vector<int> train, test;
    for (int i = 0; i < d.size(); ++i) {
      const bool in_test =
          std::find(folds[f].begin(), folds[f].end(), d.rollout[i]) != folds[f].end();
      (in_test ? test : train).push_back(i);
    }
    const Eigen::MatrixXd s_tr = TransitionData::Rows(d.states, train);
    const Eigen::MatrixXd a_tr = TransitionData::Rows(d.actions, train);
    Eigen::MatrixXd k = GaussianGram(ks, s_tr, s_tr).cwiseProduct(GaussianGram(ka, a_tr, a_tr));
    k += h.embedding_regularizer * Eigen::MatrixXd::Identity(train.size(), train.size());
    for (int i : test) {
      const Eigen::VectorXd kq = GaussianGram(ks, s_tr, d.states.row(i)).col(0).cwiseProduct(
          GaussianGram(ka, a_tr, d.actions.row(i)).col(0));
      const Eigen::VectorXd beta = k.fullPivLu().solve(kq);
      for (int j = 0; j < d.all_states.rows(); ++j) {
        double pred = 0;
        for (std::size_t l = 0; l < train.size(); ++l) {
          pred += beta(l) * GaussianKernel(ks, d.all_states.row(j).transpose(),
                                           next.row(train[l]).transpose());
        }
        const double e = GaussianKernel(ks, d.all_states.row(j).transpose(),
                                        next.row(i).transpose()) - pred;
        total += e * e;
      }
    }
  }
  total /= d.size();
  EXPECT_NEAR(MakeKernelPath(s)->EmbeddingCvError(d, h), total, 1e-8 * total);
}

TEST(PathsTest, CachedObjectivesEqualFreshOnesAsParametersChange) {
  const PathSettings s = SmallPathSettings(30);
  const TransitionData d = SmallPathData(6, 8);
  const Eigen::VectorXd w = LogNormalWeights(d.size(), 9);
  const auto path = MakeFeaturePath(s);
  const std::unique_ptr<CvCache> cache = path->NewCache();
  HyperParameters h = SmallPathHyper();
  // A search's sequence: the cheap parameter, then a bandwidth, then the cheap one again.
  for (int step = 0; step < 6; ++step) {
    if (step % 3 == 1) h.action_bandwidths[0] *= 1.7; else h.embedding_regularizer *= 2.5;
    if (step % 3 == 1) h.policy_bandwidths[1] *= 0.6; else h.policy_noise_variance *= 0.7;
    EXPECT_EQ(path->EmbeddingCvError(d, h, cache.get()), path->EmbeddingCvError(d, h)) << step;
    EXPECT_EQ(path->PolicyCvLoss(d, w, h, cache.get()), path->PolicyCvLoss(d, w, h)) << step;
  }
}

// The feature path and the kernel path with the same settings.
std::vector<std::unique_ptr<LearnerPath>> BothPaths(const PathSettings& s) {
  std::vector<std::unique_ptr<LearnerPath>> paths;
  paths.push_back(MakeFeaturePath(s));
  paths.push_back(MakeKernelPath(s));
  return paths;
}

TEST(PathsTest, TdCvErrorIsFiniteAndPositiveOnBothPaths) {
  PathSettings s = SmallPathSettings(60);
  s.gamma = 0.95;
  const HyperParameters h = SmallPathHyper();
  auto flat = FlattenWindow(testing::PendulumRollouts(16, 7, 0.95, 60), 2, 1);
  ASSERT_TRUE(flat.ok());
  const TransitionData& d = *flat;
  const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
  for (const auto& path : paths) {
    const double td = path->TdCvError(d, h);
    EXPECT_TRUE(std::isfinite(td));
    EXPECT_GT(td, 0.0);
  }
}

TEST(PathsTest, PredictNextReproducesTheDesignAtTheTrainingSamples) {
  // The design is gamma E[y(s')|s, a] + (1 - gamma) mu_1 - y(s); predict_next must be that
  // expectation, so at the training samples it gives the design back on both paths.
  PathSettings s = SmallPathSettings(40);
  s.gamma = 0.93;
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(5, 11);
  const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
  for (const auto& path : paths) {
    auto design = path->BuildDesign(d, h);
    ASSERT_TRUE(design.ok()) << design.status();
    Eigen::MatrixXd rebuilt = s.gamma * design->predict_next(d.states, d.actions) -
                              design->basis(d.states);
    rebuilt.rowwise() += (1 - s.gamma) * design->initial_mean.transpose();
    EXPECT_LT((rebuilt - design->design).cwiseAbs().maxCoeff(),
              1e-9 * (1 + design->design.cwiseAbs().maxCoeff()));
  }
}

TEST(PathsTest, SampleTransitionModelUsesTheObservedSuccessorsOnBothPaths) {
  // Eq. 14 with E[y(s') | s_i, a_i] = y(s'_i): the design is gamma y(s') + (1 - gamma) mu_1 -
  // y(s), written out from the basis at the window's states.
  PathSettings s = SmallPathSettings(40);
  s.gamma = 0.93;
  s.transition_model = TransitionModel::kSamples;
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = SmallPathData(5, 11);
  PathSettings embedding = s;
  embedding.transition_model = TransitionModel::kEmbedding;
  const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
  const std::vector<std::unique_ptr<LearnerPath>> embedding_paths = BothPaths(embedding);
  for (std::size_t p = 0; p < paths.size(); ++p) {
    auto design = paths[p]->BuildDesign(d, h);
    ASSERT_TRUE(design.ok()) << design.status();
    EXPECT_FALSE(design->predict_next);
    const Eigen::MatrixXd next = TransitionData::Rows(d.all_states, d.next_row);
    const Eigen::MatrixXd initial = TransitionData::Rows(d.all_states, d.initial_row);
    const Eigen::VectorXd mu = design->basis(initial).colwise().mean().transpose();
    Eigen::MatrixXd want = s.gamma * design->basis(next) - design->basis(d.states);
    want.rowwise() += (1 - s.gamma) * mu.transpose();
    EXPECT_LT((want - design->design).cwiseAbs().maxCoeff(),
              1e-9 * (1 + want.cwiseAbs().maxCoeff()));
    // Not the embedding's design under another name.
    auto learned = embedding_paths[p]->BuildDesign(d, h);
    ASSERT_TRUE(learned.ok()) << learned.status();
    EXPECT_GT((learned->design - design->design).cwiseAbs().maxCoeff(), 1e-3);
  }
}

// V's CV with the sample model: the criteria that LearnerOptions accepts with it give a finite
// error (they never ask for a prediction), on the feature path all four, on the exact path the
// two without a dual (on these 8-roll-out folds its TD criteria come out +inf with the sample
// model: no acceptable dual solution; whole windows of the experiments solve); the two criteria
// LearnerOptions refuses give +inf instead of calling the missing predict_next.
TEST(PathsTest, SampleTransitionModelTdCvErrorUsesOnlyTheObservedSuccessors) {
  const HyperParameters h = SmallPathHyper();
  auto flat = FlattenWindow(testing::PendulumRollouts(16, 7, 0.95, 60), 2, 1);
  ASSERT_TRUE(flat.ok());
  PathSettings s = SmallPathSettings(60);
  s.gamma = 0.95;
  s.transition_model = TransitionModel::kSamples;
  for (ValueCvCriterion c :
       {ValueCvCriterion::kSampledTdError, ValueCvCriterion::kAbsoluteTdError,
        ValueCvCriterion::kMonteCarloReturn, ValueCvCriterion::kLstdTdError}) {
    s.value_cv = c;
    const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
    const bool dual = c == ValueCvCriterion::kSampledTdError ||
                      c == ValueCvCriterion::kAbsoluteTdError;
    for (std::size_t p = 0; p < (dual ? 1 : paths.size()); ++p) {
      const double e = paths[p]->TdCvError(*flat, h);
      EXPECT_TRUE(std::isfinite(e) && e > 0) << ValueCvCriterionName(c) << ": " << e << ", path "
                                             << p;
    }
  }
  for (ValueCvCriterion c : {ValueCvCriterion::kPredictedTdError, ValueCvCriterion::kHeldOutDual}) {
    s.value_cv = c;
    for (const auto& path : BothPaths(s)) {
      EXPECT_EQ(path->TdCvError(*flat, h), std::numeric_limits<double>::infinity())
          << ValueCvCriterionName(c);
    }
  }
}

TEST(PathsTest, EmbeddingStateBandwidthsEqualToVsGiveTheTiedDesign) {
  const PathSettings s = SmallPathSettings(40);
  const HyperParameters tied = SmallPathHyper();
  HyperParameters same = tied, other = tied;
  same.embedding_state_bandwidths = tied.value_bandwidths;
  other.embedding_state_bandwidths = {0.3, 4.0};
  const TransitionData d = SmallPathData(5, 15);
  const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
  for (const auto& path : paths) {
    auto a = path->BuildDesign(d, tied), b = path->BuildDesign(d, same),
         c = path->BuildDesign(d, other);
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    EXPECT_LT((a->design - b->design).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_GT((a->design - c->design).cwiseAbs().maxCoeff(), 1e-3);  // the input kernel matters
    EXPECT_EQ(path->EmbeddingCvError(d, tied), path->EmbeddingCvError(d, same));
    EXPECT_NE(path->EmbeddingCvError(d, tied), path->EmbeddingCvError(d, other));
  }
}

TEST(PathsTest, KernelPredictNextAtNewPointsEqualsTheEmbeddingDefinition) {
  // Eq. 9: E[y(s')|s, a] = sum_l beta_l(s, a) y(s'_l), beta = (K_sa + l_C I)^{-1} k_sa(s, a),
  // at state-actions the design never saw; written out with the slow kernel. The embedding's
  // input state kernel has its own bandwidths here (V's basis keeps value_bandwidths).
  const PathSettings s = SmallPathSettings(25);
  HyperParameters h = SmallPathHyper();
  h.embedding_state_bandwidths = {0.5, 3.0};
  const TransitionData d = SmallPathData(3, 12);
  const TransitionData q = SmallPathData(2, 13);
  auto design = MakeKernelPath(s)->BuildDesign(d, h);
  ASSERT_TRUE(design.ok()) << design.status();
  const KernelSpec ks{s.periodic, ExpandGroups(h.embedding_state_bandwidths, s.groups), 1.0};
  const KernelSpec ka{{false}, h.action_bandwidths, 1.0};
  const int n = d.size();
  Eigen::MatrixXd k(n, n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      k(i, j) = GaussianKernel(ks, d.states.row(i).transpose(), d.states.row(j).transpose()) *
                GaussianKernel(ka, d.actions.row(i).transpose(), d.actions.row(j).transpose());
    }
  }
  k += h.embedding_regularizer * Eigen::MatrixXd::Identity(n, n);
  const Eigen::MatrixXd y_next =
      design->basis(TransitionData::Rows(d.all_states, d.next_row));
  const Eigen::MatrixXd got = design->predict_next(q.states, q.actions);
  ASSERT_EQ(got.rows(), q.size());
  for (int r = 0; r < q.size(); ++r) {
    Eigen::VectorXd kq(n);
    for (int i = 0; i < n; ++i) {
      kq(i) = GaussianKernel(ks, d.states.row(i).transpose(), q.states.row(r).transpose()) *
              GaussianKernel(ka, d.actions.row(i).transpose(), q.actions.row(r).transpose());
    }
    const Eigen::RowVectorXd want = k.fullPivLu().solve(kq).transpose() * y_next;
    EXPECT_LT((got.row(r) - want).cwiseAbs().maxCoeff(), 1e-8 * (1 + want.cwiseAbs().maxCoeff()))
        << r;
  }
}

// The k folds by roll-out of the Sec. 2.6 CVs (roll-out r held out in fold r mod k; k = 0:
// the path's value_cv_folds, at most one per unit; scored > 0: only folds 0 .. scored - 1):
// per_fold(train, test, design built on train).
template <typename PerFold>
void ForEachFold(const LearnerPath& path, const TransitionData& d, const HyperParameters& h,
                 PerFold per_fold, int k = 0, bool by_transition = false, int scored = 0) {
  const int units = by_transition ? d.size() : d.num_rollouts;
  if (k == 0) k = std::min(path.settings().value_cv_folds, units);
  const int held_out = scored > 0 ? std::min(scored, k) : k;
  for (int f = 0; f < held_out; ++f) {
    std::vector<int> train_units, test_units;
    for (int u = 0; u < units; ++u) (u % k == f ? test_units : train_units).push_back(u);
    const TransitionData train =
        by_transition ? d.SubsetTransitions(train_units) : d.Subset(train_units);
    const TransitionData test =
        by_transition ? d.SubsetTransitions(test_units) : d.Subset(test_units);
    absl::StatusOr<Design> design = path.BuildDesign(train, h);
    ASSERT_TRUE(design.ok()) << design.status();
    per_fold(train, test, *design);
  }
}

// The Sec. 2.6 TD-error CV written out: k folds by roll-out, the dual on the training fold,
// held-out TD errors with the chosen next value, centred by the training fold's mean delta.
double SlowTdCvError(const LearnerPath& path, const TransitionData& d, const HyperParameters& h,
                     bool predicted, int k = 0, bool by_transition = false,
                     bool absolute = false, int scored = 0) {
  const PathSettings& s = path.settings();
  double total = 0;
  int count = 0;
  ForEachFold(path, d, h, [&](const TransitionData& train, const TransitionData& test,
                              const Design& design) {
    const DualSolution sol =
        MinimizeDual(train.rewards, design.design, s.epsilon, s.alpha_l2, s.dual);
    EXPECT_TRUE(sol.feasible);
    const double offset = sol.delta.mean();
    const double v0 = design.initial_mean.dot(sol.alpha);
    for (int i = 0; i < test.size(); ++i) {
      const Eigen::MatrixXd si = test.states.row(i);
      const double v_s = (design.basis(si) * sol.alpha)(0);
      const double v_next =
          predicted ? (design.predict_next(si, test.actions.row(i)) * sol.alpha)(0)
                    : (design.basis(test.all_states.row(test.next_row[i])) * sol.alpha)(0);
      const double td = test.rewards(i) - offset + s.gamma * v_next + (1 - s.gamma) * v0 - v_s;
      total += absolute ? std::abs(td) : td * td;
      ++count;
    }
  }, k, by_transition, scored);
  return total / count;
}

TEST(PathsTest, TdCvErrorEqualsTheDefinitionForBothNextValues) {
  const HyperParameters h = SmallPathHyper();
  auto flat = FlattenWindow(testing::PendulumRollouts(16, 7, 0.95, 60), 2, 1);
  ASSERT_TRUE(flat.ok());
  const TransitionData& d = *flat;
  for (ValueCvCriterion target :
       {ValueCvCriterion::kSampledTdError, ValueCvCriterion::kPredictedTdError}) {
    PathSettings s = SmallPathSettings(60);
    s.gamma = 0.95;
    s.value_cv = target;
    const std::vector<std::unique_ptr<LearnerPath>> paths = BothPaths(s);
    for (const auto& path : paths) {
      const double want = SlowTdCvError(*path, d, h, target == ValueCvCriterion::kPredictedTdError);
      ASSERT_TRUE(std::isfinite(want) && want > 0) << want;
      EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want);
    }
  }
}

TEST(PathsTest, KFoldTdCvErrorEqualsTheDefinition) {
  const HyperParameters h = SmallPathHyper();
  auto flat = FlattenWindow(testing::PendulumRollouts(16, 7, 0.95, 60), 2, 1);
  ASSERT_TRUE(flat.ok());
  const TransitionData& d = *flat;
  PathSettings s = SmallPathSettings(60);
  s.gamma = 0.95;
  // 16 folds: leave one roll-out out.
  for (int k : {3, 5, 10, 16}) {
    s.value_cv_folds = k;
    for (const auto& path : BothPaths(s)) {
      const double want = SlowTdCvError(*path, d, h, false, k);
      ASSERT_TRUE(std::isfinite(want) && want > 0) << want;
      EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want) << k;
    }
  }
  // More folds than roll-outs: one per roll-out.
  s.value_cv_folds = 40;
  for (const auto& path : BothPaths(s)) {
    const double want = SlowTdCvError(*path, d, h, false, 16);
    EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want);
  }
  // The folds change the criterion (not the same number under another name).
  s.value_cv_folds = 2;
  const double two = BothPaths(s)[0]->TdCvError(d, h);
  s.value_cv_folds = 5;
  EXPECT_GT(std::abs(BothPaths(s)[0]->TdCvError(d, h) - two), 1e-6 * two);
}

// The window of the written-out V-criterion tests below.
TransitionData CriterionWindow() {
  auto flat = FlattenWindow(testing::PendulumRollouts(16, 7, 0.95, 60), 2, 1);
  EXPECT_TRUE(flat.ok()) << flat.status();
  return *std::move(flat);
}

// TdCvError of `s` on both paths against a written-out definition: the sum over s's folds
// of per_fold(settings, train, test, design built on train), divided by all transitions.
template <typename PerFold>
void ExpectTdCvEqualsPerFoldSum(const PathSettings& s, double rel_tol, PerFold per_fold) {
  const TransitionData d = CriterionWindow();
  const HyperParameters h = SmallPathHyper();
  for (const auto& path : BothPaths(s)) {
    double total = 0;
    ForEachFold(*path, d, h, [&](const TransitionData& train, const TransitionData& test,
                                 const Design& design) {
      total += per_fold(train, test, design);
    });
    const double want = total / d.size();
    ASSERT_TRUE(std::isfinite(want)) << want;
    EXPECT_NEAR(path->TdCvError(d, h), want, rel_tol * std::abs(want));
  }
}

PathSettings CriterionSettings(ValueCvCriterion c) {
  PathSettings s = SmallPathSettings(60);
  s.gamma = 0.95;
  s.value_cv = c;
  return s;
}

TEST(PathsTest, ScoredFoldsTdCvErrorEqualsTheDefinition) {
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = CriterionWindow();
  PathSettings s = CriterionSettings(ValueCvCriterion::kSampledTdError);
  s.value_cv_folds = 8;
  // Each scored fold trains on the other seven eighths; only folds 0 .. m - 1 are held out.
  for (int m : {1, 2, 3}) {
    s.value_cv_scored_folds = m;
    for (const auto& path : BothPaths(s)) {
      const double want = SlowTdCvError(*path, d, h, false, 8, false, false, m);
      ASSERT_TRUE(std::isfinite(want) && want > 0) << want;
      EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want) << m;
    }
  }
  // As many scored folds as folds, or more, or 0: all of them.
  const double all = SlowTdCvError(*BothPaths(s)[0], d, h, false, 8);
  for (int m : {0, 8, 20}) {
    s.value_cv_scored_folds = m;
    EXPECT_NEAR(BothPaths(s)[0]->TdCvError(d, h), all, 1e-8 * all) << m;
  }
  // Scoring fewer folds changes the criterion.
  s.value_cv_scored_folds = 2;
  EXPECT_GT(std::abs(BothPaths(s)[0]->TdCvError(d, h) - all), 1e-6 * all);
}

TEST(PathsTest, TransitionFoldTdCvErrorEqualsTheDefinition) {
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = CriterionWindow();
  PathSettings s = CriterionSettings(ValueCvCriterion::kSampledTdError);
  s.value_cv_by_transition = true;
  for (int k : {2, 3}) {
    s.value_cv_folds = k;
    for (const auto& path : BothPaths(s)) {
      const double want = SlowTdCvError(*path, d, h, false, k, /*by_transition=*/true);
      ASSERT_TRUE(std::isfinite(want) && want > 0) << want;
      EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want) << k;
    }
  }
  // Not the roll-out folds under another name.
  s.value_cv_folds = 2;
  const double by_transition = BothPaths(s)[0]->TdCvError(d, h);
  s.value_cv_by_transition = false;
  const double by_rollout = BothPaths(s)[0]->TdCvError(d, h);
  EXPECT_GT(std::abs(by_transition - by_rollout), 1e-6 * by_rollout);
}

TEST(PathsTest, AbsoluteTdCvErrorEqualsTheDefinition) {
  const HyperParameters h = SmallPathHyper();
  const TransitionData d = CriterionWindow();
  const PathSettings s = CriterionSettings(ValueCvCriterion::kAbsoluteTdError);
  for (const auto& path : BothPaths(s)) {
    const double want = SlowTdCvError(*path, d, h, false, 0, false, /*absolute=*/true);
    ASSERT_TRUE(std::isfinite(want) && want > 0) << want;
    EXPECT_NEAR(path->TdCvError(d, h), want, 1e-8 * want);
    // And not the mean square: its square is at most the mean square, and strictly here.
    const double squared = SlowTdCvError(*path, d, h, false);
    EXPECT_LT(want * want, squared);
  }
}

TEST(PathsTest, ReturnsCvEqualsTheDefinition) {
  // Per fold: least squares of the training returns-to-go on [y(s), 1] (solved here by an
  // SVD), then the held-out squared error per held-out transition.
  ExpectTdCvEqualsPerFoldSum(
      CriterionSettings(ValueCvCriterion::kMonteCarloReturn), 1e-6,
      [](const TransitionData& train, const TransitionData& test, const Design& design) {
        auto with_one = [&](const Eigen::MatrixXd& states) {
          const Eigen::MatrixXd y = design.basis(states);
          Eigen::MatrixXd x(y.rows(), y.cols() + 1);
          x << y, Eigen::VectorXd::Ones(y.rows());
          return x;
        };
        const Eigen::MatrixXd x = with_one(train.states);
        const Eigen::VectorXd coef =
            x.jacobiSvd(Eigen::ComputeThinU | Eigen::ComputeThinV).solve(train.ReturnsToGo());
        const Eigen::MatrixXd xt = with_one(test.states);
        const Eigen::VectorXd returns = test.ReturnsToGo();
        double sum = 0;
        for (int i = 0; i < test.size(); ++i) {
          const double e = xt.row(i).dot(coef) - returns(i);
          sum += e * e;
        }
        EXPECT_GT(sum, 0);
        return sum;
      });
}

TEST(PathsTest, LstdCvEqualsTheDefinition) {
  // Per fold, written out transition by transition: the LSTD equations
  //   sum_i z_i (r_i - rho - x_i^T alpha) = 0,  z_i = [y(s_i); 1],
  //   x_i = y(s_i) - gamma y(s'_i) - (1 - gamma) mu_1,
  // accumulated as a (k+1) x (k+1) system and solved by an SVD; then the held-out TD errors
  // r - rho - x^T alpha, their mean square over all held-out transitions.
  const PathSettings s = CriterionSettings(ValueCvCriterion::kLstdTdError);
  ExpectTdCvEqualsPerFoldSum(
      s, 1e-6, [&](const TransitionData& train, const TransitionData& test, const Design& design) {
        const int k = static_cast<int>(design.initial_mean.size());
        auto x_of = [&](const TransitionData& part, int i) {
          Eigen::VectorXd x(k + 1);
          const Eigen::MatrixXd si = part.states.row(i);
          const Eigen::MatrixXd ni = part.all_states.row(part.next_row[i]);
          x.head(k) = (design.basis(si) - s.gamma * design.basis(ni)).row(0).transpose() -
                      (1 - s.gamma) * design.initial_mean;
          x(k) = 1.0;
          return x;
        };
        Eigen::MatrixXd a = Eigen::MatrixXd::Zero(k + 1, k + 1);
        Eigen::VectorXd b = Eigen::VectorXd::Zero(k + 1);
        for (int i = 0; i < train.size(); ++i) {
          Eigen::VectorXd z(k + 1);
          z.head(k) = design.basis(train.states.row(i)).row(0).transpose();
          z(k) = 1.0;
          a += z * x_of(train, i).transpose();
          b += z * train.rewards(i);
        }
        const Eigen::VectorXd coef =
            a.jacobiSvd(Eigen::ComputeThinU | Eigen::ComputeThinV).solve(b);
        double sum = 0;
        for (int i = 0; i < test.size(); ++i) {
          const double td = test.rewards(i) - x_of(test, i).dot(coef);
          sum += td * td;
        }
        EXPECT_GT(sum, 0);
        return sum;
      });
}

TEST(PathsTest, HeldOutDualCvEqualsTheDefinition) {
  // Eq. 11 at the training fold's (eta, alpha) on the held-out Bellman errors
  // delta_i = r_i + alpha^T (gamma E[y(s')|s_i, a_i] + (1 - gamma) mu_1 - y(s_i)), written
  // out: eta eps + eta log(1/n sum exp(delta / eta)) + l2 |alpha|^2, weighted by fold size.
  PathSettings s = CriterionSettings(ValueCvCriterion::kHeldOutDual);
  s.alpha_l2 = 1e-3;
  ExpectTdCvEqualsPerFoldSum(
      s, 1e-8, [&](const TransitionData& train, const TransitionData& test, const Design& design) {
        const DualSolution sol =
            MinimizeDual(train.rewards, design.design, s.epsilon, s.alpha_l2, s.dual);
        EXPECT_TRUE(sol.feasible);
        double sum_exp = 0;
        for (int i = 0; i < test.size(); ++i) {
          const Eigen::MatrixXd si = test.states.row(i);
          const double delta =
              test.rewards(i) +
              (s.gamma * design.predict_next(si, test.actions.row(i)) - design.basis(si))
                  .row(0)
                  .dot(sol.alpha) +
              (1 - s.gamma) * design.initial_mean.dot(sol.alpha);
          sum_exp += std::exp(delta / sol.eta);
        }
        const double g = sol.eta * s.epsilon + sol.eta * std::log(sum_exp / test.size()) +
                         s.alpha_l2 * sol.alpha.squaredNorm();
        return g * test.size();
      });
}

}  // namespace
}  // namespace reps
