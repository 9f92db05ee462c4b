#include "server/learner/paths.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>
#include <utility>

#include "Eigen/QR"
#include "server/learner/dual.h"
#include "server/learner/embedding.h"

namespace reps {

std::vector<double> ExpandGroups(const std::vector<double>& per_group,
                                 const std::vector<int>& groups) {
  std::vector<double> out(groups.size());
  for (std::size_t d = 0; d < groups.size(); ++d) out[d] = per_group[groups[d]];
  return out;
}

const std::vector<double>& EmbeddingStateBandwidths(const HyperParameters& h) {
  return h.embedding_state_bandwidths.empty() ? h.value_bandwidths : h.embedding_state_bandwidths;
}

double WeightedGaussianLoss(const Eigen::MatrixXd& actions, const Eigen::MatrixXd& means,
                            const Eigen::VectorXd& variances, const Eigen::VectorXd& weights) {
  double loss = 0.0;
  for (Eigen::Index i = 0; i < actions.rows(); ++i) {
    const double v = variances(i);
    const double sq = (actions.row(i) - means.row(i)).squaredNorm();
    loss += weights(i) * (0.5 * static_cast<double>(actions.cols()) * std::log(2.0 * M_PI * v) +
                          0.5 * sq / v);
  }
  return loss;
}

double WeightedNoiseGaussianLoss(const Eigen::MatrixXd& actions, const Eigen::MatrixXd& means,
                                 const Eigen::VectorXd& variances, const Eigen::VectorXd& weights,
                                 double noise_variance) {
  const Eigen::VectorXd v =
      variances.array() + noise_variance * (weights.array().inverse() - 1.0);
  return WeightedGaussianLoss(actions, means, v, Eigen::VectorXd::Ones(actions.rows()));
}

double LogNormalCdf(double x) {
  if (x > -30.0) return std::log(0.5 * std::erfc(-x / std::sqrt(2.0)));
  // Far tail: Phi(x) = phi(x) / |x| (1 - 1/x^2 + 3/x^4 - ...).
  const double x2 = x * x;
  return -0.5 * x2 - std::log(-x) - 0.5 * std::log(2.0 * M_PI) +
         std::log1p(-1.0 / x2 + 3.0 / (x2 * x2));
}

double WeightedCensoredGaussianLoss(const Eigen::MatrixXd& raw, const Eigen::MatrixXd& applied,
                                    const ActionBounds& bounds, const Eigen::MatrixXd& means,
                                    const Eigen::VectorXd& variances,
                                    const Eigen::VectorXd& weights) {
  double loss = 0.0;
  for (Eigen::Index i = 0; i < raw.rows(); ++i) {
    const double v = variances(i), sd = std::sqrt(v);
    double term = 0.0;
    for (Eigen::Index d = 0; d < raw.cols(); ++d) {
      const double m = means(i, d);
      if (raw(i, d) != applied(i, d) && applied(i, d) >= bounds.high(d)) {
        term -= LogNormalCdf((m - bounds.high(d)) / sd);
      } else if (raw(i, d) != applied(i, d) && applied(i, d) <= bounds.low(d)) {
        term -= LogNormalCdf((bounds.low(d) - m) / sd);
      } else {
        const double e = raw(i, d) - m;
        term += 0.5 * std::log(2.0 * M_PI * v) + 0.5 * e * e / v;
      }
    }
    loss += weights(i) * term;
  }
  return loss;
}

std::vector<std::vector<int>> LearnerPath::PolicyFolds(const TransitionData& data,
                                                       int own) const {
  int k = settings_.policy_cv_folds >= 2 ? settings_.policy_cv_folds : own;
  if (k <= 0 || k > data.num_rollouts) k = data.num_rollouts;
  std::vector<std::vector<int>> rows(k);
  for (int i = 0; i < data.size(); ++i) rows[data.rollout[i] % k].push_back(i);
  return rows;
}

double LearnerPath::HeldOutPolicyLoss(const TransitionData& data, const std::vector<int>& rows,
                                      const Eigen::MatrixXd& raw, const Eigen::MatrixXd& means,
                                      const Eigen::VectorXd& variances,
                                      const Eigen::VectorXd& weights,
                                      double noise_variance) const {
  if (settings_.policy_cv_weighted_noise) {
    return WeightedNoiseGaussianLoss(raw, means, variances, weights, noise_variance);
  }
  if (!settings_.censored_policy_cv) return WeightedGaussianLoss(raw, means, variances, weights);
  return WeightedCensoredGaussianLoss(raw, TransitionData::Rows(data.actions, rows),
                                      settings_.bounds, means, variances, weights);
}

double LearnerPath::TdCvError(const TransitionData& data, const HyperParameters& h) const {
  const bool by_transition = settings_.value_cv_by_transition;
  const int units = by_transition ? data.size() : data.num_rollouts;
  const int k = std::clamp(settings_.value_cv_folds, 2, std::max(units, 2));
  const std::vector<std::vector<int>> folds =
      by_transition ? TransitionFolds(units, k) : Folds(units, k);
  // Only the first `scored` folds are held out (value_cv_scored_folds); each still trains on
  // every other fold.
  const int scored =
      settings_.value_cv_scored_folds > 0 ? std::min(settings_.value_cv_scored_folds, k) : k;
  std::vector<double> total(scored, 0.0);
  std::vector<int> count(scored, 0);
  auto fold = [&](int f) {
    std::vector<int> train_rows;
    for (int g = 0; g < k; ++g) {
      if (g != f) train_rows.insert(train_rows.end(), folds[g].begin(), folds[g].end());
    }
    std::sort(train_rows.begin(), train_rows.end());
    const TransitionData train =
        by_transition ? data.SubsetTransitions(train_rows) : data.Subset(train_rows);
    const TransitionData test =
        by_transition ? data.SubsetTransitions(folds[f]) : data.Subset(folds[f]);
    absl::StatusOr<Design> design = BuildDesign(train, h);
    const bool needs_prediction = settings_.value_cv == ValueCvCriterion::kHeldOutDual ||
                                  settings_.value_cv == ValueCvCriterion::kPredictedTdError;
    // (No prediction: TransitionModel::kSamples, which LearnerOptions refuses with these.)
    if (!design.ok() || (needs_prediction && !design->predict_next)) {
      total[f] = std::numeric_limits<double>::infinity();
      return;
    }
    if (settings_.value_cv == ValueCvCriterion::kMonteCarloReturn) {
      // Least squares of the training returns on [y(s), 1]; held-out mean squared error.
      const Eigen::MatrixXd y_train = design->basis(train.states);
      Eigen::MatrixXd x(y_train.rows(), y_train.cols() + 1);
      x << y_train, Eigen::VectorXd::Ones(y_train.rows());
      // Rank-revealing QR: the basis is already cut to its numerical range, the intercept may
      // still be (nearly) in its span.
      const Eigen::VectorXd coef = x.colPivHouseholderQr().solve(train.ReturnsToGo());
      const Eigen::MatrixXd y_test = design->basis(test.states);
      const Eigen::VectorXd pred =
          y_test * coef.head(y_test.cols()) +
          Eigen::VectorXd::Constant(y_test.rows(), coef(y_test.cols()));
      const double sq = (pred - test.ReturnsToGo()).squaredNorm();
      total[f] = std::isfinite(sq) ? sq : std::numeric_limits<double>::infinity();
      count[f] = test.size();
      return;
    }
    if (settings_.value_cv == ValueCvCriterion::kLstdTdError) {
      // td = r - rho - x^T alpha with x = y(s) - gamma y(s') - (1 - gamma) mu_1 (Eq. 14's reset)
      // and rho the average reward. LSTD on the training fold: the instruments z = [y(s), 1]
      // are orthogonal to its TD errors, Z^T ([X, 1] [alpha; rho] - r) = 0, solved by
      // rank-revealing QR (the intercept may be nearly in the basis' span).
      auto regressors = [&](const TransitionData& part) {
        const Eigen::MatrixXd y_s = design->basis(part.states);
        const Eigen::MatrixXd y_next =
            design->basis(TransitionData::Rows(part.all_states, part.next_row));
        Eigen::MatrixXd x(part.size(), y_s.cols() + 1);
        x.leftCols(y_s.cols()) = y_s - settings_.gamma * y_next;
        x.leftCols(y_s.cols()).rowwise() -=
            (1.0 - settings_.gamma) * design->initial_mean.transpose();
        x.col(y_s.cols()).setOnes();
        Eigen::MatrixXd z(part.size(), y_s.cols() + 1);
        z << y_s, Eigen::VectorXd::Ones(part.size());
        return std::make_pair(std::move(x), std::move(z));
      };
      const auto [x_train, z_train] = regressors(train);
      const Eigen::VectorXd coef = (z_train.transpose() * x_train)
                                       .colPivHouseholderQr()
                                       .solve(z_train.transpose() * train.rewards);
      const Eigen::MatrixXd x_test = regressors(test).first;
      const double sq = (test.rewards - x_test * coef).squaredNorm();
      total[f] = std::isfinite(sq) ? sq : std::numeric_limits<double>::infinity();
      count[f] = test.size();
      return;
    }
    const DualSolution sol = MinimizeDual(train.rewards, design->design, settings_.epsilon,
                                          settings_.alpha_l2, settings_.dual);
    if (!sol.feasible) {
      total[f] = std::numeric_limits<double>::infinity();
      return;
    }
    if (settings_.value_cv == ValueCvCriterion::kHeldOutDual) {
      // Eq. 11 on the held-out Bellman errors delta = r + D_test alpha, D_test built with the
      // training fold's embedding and initial-state mean.
      const Eigen::MatrixXd d_test =
          BellmanDesign(design->basis(test.states), design->predict_next(test.states, test.actions),
                        design->initial_mean, settings_.gamma);
      const double g = DualProblem(test.rewards, d_test, settings_.epsilon, settings_.alpha_l2)
                           .Value(sol.eta, sol.alpha);
      total[f] = std::isfinite(g) ? g * test.size() : std::numeric_limits<double>::infinity();
      count[f] = test.size();
      return;
    }
    // Held-out TD errors of V = y^T alpha with the next value (observed s' or the embedding's
    // prediction) and the reset term (Eq. 14), centred by the training fold's mean Bellman
    // error (the average-reward offset).
    const double offset = sol.delta.mean();
    const Eigen::VectorXd v_s = design->basis(test.states) * sol.alpha;
    const double v_reset = design->initial_mean.dot(sol.alpha);
    const Eigen::VectorXd v_next =
        (settings_.value_cv != ValueCvCriterion::kPredictedTdError
             ? design->basis(TransitionData::Rows(test.all_states, test.next_row))
             : design->predict_next(test.states, test.actions)) *
        sol.alpha;
    const Eigen::VectorXd td = (test.rewards.array() - offset +
                                settings_.gamma * v_next.array() +
                                (1.0 - settings_.gamma) * v_reset - v_s.array()).matrix();
    total[f] = settings_.value_cv == ValueCvCriterion::kAbsoluteTdError ? td.lpNorm<1>()
                                                                         : td.squaredNorm();
    count[f] = test.size();
  };
  // The folds are independent: two threads take alternate folds (the result does not depend
  // on which finishes first; they are combined in fold order).
  std::thread other([&] {
    for (int f = 1; f < scored; f += 2) fold(f);
  });
  for (int f = 0; f < scored; f += 2) fold(f);
  other.join();
  double sum = 0.0;
  int n = 0;
  for (int f = 0; f < scored; ++f) {
    sum += total[f];
    n += count[f];
  }
  return sum / std::max(n, 1);
}

}  // namespace reps
