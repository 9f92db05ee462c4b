#include "server/learner/dual.h"

#include <cmath>
#include <string>
#include <vector>

#include "Eigen/Eigenvalues"
#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/learner/embedding.h"
#include "server/learner/kernels.h"
#include "tests/server/learner/designs.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using testing::DesignCase;

double Std(const Eigen::VectorXd& v) {
  return std::sqrt((v.array() - v.mean()).square().mean());
}

// A point (eta, alpha) where the weights are neither uniform nor degenerate.
void RandomPoint(const DesignCase& c, Rng& rng, double* eta, Eigen::VectorXd* alpha) {
  *eta = rng.Uniform(0.3, 2.0) * Std(c.rewards);
  const double col_scale = std::sqrt(c.design.squaredNorm() / c.design.size());
  *alpha = testing::RandomMatrix(static_cast<int>(c.design.cols()), 1, rng,
                                 0.3 * Std(c.rewards) / (col_scale * std::sqrt(c.design.cols())));
}

class DualPathTest : public ::testing::TestWithParam<std::string> {
 protected:
  DesignCase Case(uint64_t seed) const {
    return GetParam() == "features" ? testing::FeatureDesignCase(seed)
                                    : testing::KernelDesignCase(14);
  }
};

TEST_P(DualPathTest, GradientAndHessianMatchCentralFiniteDifferences) {
  const DesignCase c = Case(11);
  for (double l2 : {0.0, 0.01}) {
    const DualProblem dual(c.rewards, c.design, 0.5, l2);
    Rng rng(5);
    for (int trial = 0; trial < 3; ++trial) {
      double eta;
      Eigen::VectorXd alpha;
      RandomPoint(c, rng, &eta, &alpha);
      const int m = dual.dimension();
      Eigen::VectorXd x(1 + m);
      x << eta, alpha;
      auto value = [&](const Eigen::VectorXd& p) { return dual.Value(p(0), p.tail(m)); };
      auto grad = [&](const Eigen::VectorXd& p) {
        Eigen::VectorXd g;
        dual.Derivatives(p(0), p.tail(m), nullptr, &g, nullptr);
        return g;
      };
      double g0;
      Eigen::VectorXd grad0;
      Eigen::MatrixXd hess0;
      dual.Derivatives(eta, alpha, &g0, &grad0, &hess0);
      EXPECT_NEAR(g0, value(x), 1e-12 * std::abs(g0));
      Eigen::VectorXd fd_grad(1 + m);
      Eigen::MatrixXd fd_hess(1 + m, 1 + m);
      for (int j = 0; j <= m; ++j) {
        const double h = 1e-5 * std::max(1.0, std::abs(x(j)));
        Eigen::VectorXd xp = x, xm = x;
        xp(j) += h;
        xm(j) -= h;
        fd_grad(j) = (value(xp) - value(xm)) / (2 * h);
        fd_hess.col(j) = (grad(xp) - grad(xm)) / (2 * h);
      }
      const double grad_err = (grad0 - fd_grad).norm() / fd_grad.norm();
      const double hess_err = (hess0 - fd_hess).norm() / fd_hess.norm();
      EXPECT_LT(grad_err, 1e-5) << GetParam() << " l2=" << l2 << " trial " << trial;
      EXPECT_LT(hess_err, 1e-5) << GetParam() << " l2=" << l2 << " trial " << trial;
      // The Hessian is symmetric and positive semi-definite (App. A).
      EXPECT_LT((hess0 - hess0.transpose()).norm(), 1e-12 * hess0.norm());
      EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(hess0).eigenvalues().minCoeff(),
                -1e-9 * hess0.norm());
    }
  }
}

TEST_P(DualPathTest, DualIsConvexAlongRandomLines) {
  const DesignCase c = Case(12);
  const DualProblem dual(c.rewards, c.design, 0.5, 0.0);
  Rng rng(6);
  for (int line = 0; line < 10; ++line) {
    double eta;
    Eigen::VectorXd alpha, d_alpha;
    RandomPoint(c, rng, &eta, &alpha);
    double unused;
    RandomPoint(c, rng, &unused, &d_alpha);
    const double d_eta = rng.Uniform(-0.4, 0.4) * eta;
    std::vector<double> g;
    for (int k = -20; k <= 20; ++k) {
      const double t = k / 20.0;
      g.push_back(dual.Value(eta + t * d_eta, alpha + t * d_alpha));
    }
    for (std::size_t k = 1; k + 1 < g.size(); ++k) {
      EXPECT_GE(g[k - 1] - 2 * g[k] + g[k + 1], -1e-10 * std::abs(g[k])) << "line " << line;
    }
  }
}

TEST_P(DualPathTest, MinimiserMeetsKlBoundAndBeatsPerturbedPoints) {
  const DesignCase c = Case(13);
  for (double eps : {0.5, 1.0}) {
    const DualSolution sol = MinimizeDual(c.rewards, c.design, eps, 0.0, DualSolverOptions{});
    ASSERT_TRUE(sol.feasible) << sol.message;
    EXPECT_TRUE(sol.converged) << sol.message;
    // Solved with every numerically relevant direction (no fallback), so the perturbations below
    // test optimality of the full problem.
    ASSERT_EQ(sol.rank_tolerance_used, DualSolverOptions{}.rank_tolerance) << sol.message;
    EXPECT_NEAR(sol.kl, eps, 0.05) << GetParam();
    EXPECT_GT(sol.ess, 1.0);
    EXPECT_LE(sol.ess, c.rewards.size());
    const DualProblem dual(c.rewards, c.design, eps, 0.0);
    EXPECT_NEAR(dual.Value(sol.eta, sol.alpha), sol.value, 1e-9 * std::abs(sol.value));
    // The weights the solution reports are softmax(delta / eta) with the reported KL.
    EXPECT_NEAR(WeightsKl(SoftmaxWeights(sol.delta, sol.eta)), sol.kl, 1e-7 * sol.kl);
    Rng rng(7);
    for (int k = 0; k < 40; ++k) {
      double scale = (k % 4 + 1) * 0.02;
      double eta_p = sol.eta * (1.0 + scale * rng.Normal());
      Eigen::VectorXd alpha_p = sol.alpha;
      for (Eigen::Index j = 0; j < alpha_p.size(); ++j) {
        alpha_p(j) += scale * (std::abs(sol.alpha(j)) + 1e-3) * rng.Normal();
      }
      if (eta_p <= 0) continue;
      EXPECT_GE(dual.Value(eta_p, alpha_p), sol.value - 1e-9 * std::abs(sol.value))
          << GetParam() << " eps=" << eps << " perturbation " << k;
    }
  }
}

TEST_P(DualPathTest, WarmStartReachesTheSameSolutionFaster) {
  const DesignCase c = Case(14);
  const DualSolution cold = MinimizeDual(c.rewards, c.design, 0.5, 0.0, DualSolverOptions{});
  ASSERT_TRUE(cold.converged) << cold.message;
  const DualSolution warm =
      MinimizeDual(c.rewards, c.design, 0.5, 0.0, DualSolverOptions{}, cold.eta, cold.alpha);
  ASSERT_TRUE(warm.converged) << warm.message;
  EXPECT_NEAR(warm.value, cold.value, 1e-8 * std::abs(cold.value));
  EXPECT_LE(warm.newton_steps, cold.newton_steps);
  EXPECT_LE(warm.iterations, 2);
}

// Newton's method on the profiled dual converges quadratically near the minimum: from the
// reward-only start a handful of steps reach the gradient tolerance. Plain alternation of
// fixed-eta Newton steps and eta minimisations (the solver before 2026-12-18) needs several
// times as many here, as eta and alpha are coupled.
TEST_P(DualPathTest, ConvergesInFewNewtonStepsFromTheRewardOnlyStart) {
  for (uint64_t seed : {13, 14, 15, 16}) {
    const DesignCase c = Case(seed);
    const DualSolution sol = MinimizeDual(c.rewards, c.design, 0.5, 0.0, DualSolverOptions{});
    ASSERT_TRUE(sol.converged) << sol.message;
    // Measured: 7-10 steps (the plain alternation: 24-46 on the same cases).
    EXPECT_LE(sol.newton_steps, 15) << GetParam() << " seed " << seed;
    EXPECT_EQ(sol.profiled_steps, sol.newton_steps);  // phase 1 only
    EXPECT_EQ(sol.iterations, sol.newton_steps + 1);  // one step per round but the last
  }
}

INSTANTIATE_TEST_SUITE_P(BothPaths, DualPathTest, ::testing::Values("features", "kernels"),
                         [](const auto& info) { return info.param; });

// With a large epsilon the KL bound need not bind: the minimum is at eta -> 0 (g tends to
// max_i delta_i, a linear program in alpha), with KL below epsilon. The profiled Newton steps
// crawl there (the dual is nearly piecewise linear); the solver's second phase, the plain
// alternation, ends at eta_min. Without it this case stopped after 100 rounds at a relative
// gradient of about 0.6, reported infeasible (the pendulum with epsilon = 5 did so in 197 of
// 200 updates).
TEST(DualTest, LargeEpsilonWhereTheKlBoundDoesNotBindEndsAtEtaMin) {
  const DesignCase c = testing::FeatureDesignCase(16);
  const double eps = 4.0;
  const DualSolverOptions options;
  const DualSolution sol = MinimizeDual(c.rewards, c.design, eps, 0.0, options);
  ASSERT_TRUE(sol.feasible) << sol.message;
  EXPECT_TRUE(sol.converged) << sol.message;
  EXPECT_EQ(sol.eta, options.eta_min);
  EXPECT_LT(sol.kl, 0.9 * eps);
  EXPECT_EQ(sol.profiled_steps, options.max_profiled_steps) << "phase 1 ran out";
  EXPECT_GT(sol.newton_steps, sol.profiled_steps) << "phase 2 finished";
  // Optimal against perturbations of alpha, at eta_min and at larger eta.
  const DualProblem dual(c.rewards, c.design, eps, 0.0);
  EXPECT_NEAR(dual.Value(sol.eta, sol.alpha), sol.value, 1e-9 * std::abs(sol.value));
  Rng rng(8);
  for (int k = 0; k < 40; ++k) {
    const double scale = (k % 4 + 1) * 0.02;
    Eigen::VectorXd alpha_p = sol.alpha;
    for (Eigen::Index j = 0; j < alpha_p.size(); ++j) {
      alpha_p(j) += scale * (std::abs(sol.alpha(j)) + 1e-3) * rng.Normal();
    }
    for (double eta : {options.eta_min, 1e-4, 1e-1}) {
      EXPECT_GE(dual.Value(eta, alpha_p), sol.value - 1e-9 * std::abs(sol.value))
          << "perturbation " << k << " eta " << eta;
    }
  }
}

TEST(DualTest, RankReductionDoesNotChangeTheMinimum) {
  // D = A B has the row space of B: the minimum over alpha equals the minimum of the full-rank
  // problem in A (alpha' = B alpha spans R^5).
  Rng rng(21);
  const int n = 80;
  const Eigen::MatrixXd a = testing::RandomMatrix(n, 5, rng);
  const Eigen::MatrixXd b = testing::RandomMatrix(5, 30, rng);
  const Eigen::VectorXd r = testing::RandomMatrix(n, 1, rng);
  const Eigen::MatrixXd d = a * b;
  const DualSolution low = MinimizeDual(r, d, 0.5, 0.0, DualSolverOptions{});
  const DualSolution full = MinimizeDual(r, a, 0.5, 0.0, DualSolverOptions{});
  ASSERT_TRUE(low.converged) << low.message;
  ASSERT_TRUE(full.converged) << full.message;
  EXPECT_EQ(low.reduced_dimension, 5);
  EXPECT_NEAR(low.value, full.value, 1e-8 * std::abs(full.value));
  // Wide designs (m > n) take the other branch of the reduction (rank 5 < n, so the
  // constraints can be met).
  const Eigen::MatrixXd wide = testing::RandomMatrix(20, 5, rng) * testing::RandomMatrix(5, 50, rng);
  const Eigen::VectorXd r20 = testing::RandomMatrix(20, 1, rng);
  const DualSolution w = MinimizeDual(r20, wide, 0.5, 0.0, DualSolverOptions{});
  ASSERT_TRUE(w.feasible) << w.message;
  EXPECT_NEAR(w.kl, 0.5, 0.05);
  const DualProblem dual(r20, wide, 0.5, 0.0);
  EXPECT_NEAR(dual.Value(w.eta, w.alpha), w.value, 1e-8 * std::abs(w.value));
}

TEST(DualTest, L2TermIsPenalisedOnAlphaItself) {
  // With l2 > 0 the reduced solution must be the minimum-norm one: compare g at the solution
  // with g after adding a null-space component (which can only increase the penalty).
  Rng rng(22);
  const Eigen::MatrixXd d = testing::RandomMatrix(60, 4, rng) * testing::RandomMatrix(4, 12, rng);
  const Eigen::VectorXd r = testing::RandomMatrix(60, 1, rng);
  const DualSolution sol = MinimizeDual(r, d, 0.5, 0.1, DualSolverOptions{});
  ASSERT_TRUE(sol.converged) << sol.message;
  Eigen::FullPivLU<Eigen::MatrixXd> lu(d);
  const Eigen::MatrixXd null = lu.kernel();
  ASSERT_GT(null.cols(), 0);
  const DualProblem dual(r, d, 0.5, 0.1);
  EXPECT_GT(dual.Value(sol.eta, sol.alpha + 0.1 * null.col(0)), sol.value);
  EXPECT_LT((d * null.col(0)).norm(), 1e-9);
}

// Eq. 13: with the indicator state-action kernel (beta(s_i, a_i) = e_i for l_C = 0) and a
// linear state kernel k_s(s, s') = phi(s)^T phi(s'), the kernel dual at alpha equals the
// sample-based REPS dual with delta_i = r_i + theta^T (phi(s'_i) - phi(s_i)),
// theta = Phi_S~^T alpha (gamma = 1: no resets, as in Eq. 13).
TEST(DualTest, IndicatorAndLinearKernelsGiveTheSampleBasedRepsDual) {
  const auto rollouts = testing::PendulumRollouts(4, 31, 0.9, 15);
  const testing::Flattened f = testing::Flatten(rollouts);
  auto phi = [](const Eigen::MatrixXd& s) {  // hand-crafted features
    Eigen::MatrixXd p(s.rows(), 4);
    p.col(0) = s.col(0).array().cos();
    p.col(1) = s.col(0).array().sin();
    p.col(2) = s.col(1);
    p.col(3) = s.col(1).array().square();
    return p;
  };
  Eigen::MatrixXd sa(f.s.rows(), 3);
  sa << f.s, f.a;
  const Eigen::MatrixXd k_sa = IndicatorGram(sa, sa);
  auto emb = KernelEmbedding::Fit(k_sa, 0.0);
  ASSERT_TRUE(emb.ok()) << emb.status();
  const Eigen::MatrixXd y = LinearGram(phi(f.s), phi(f.all_states));
  const Eigen::MatrixXd y_next = LinearGram(phi(f.next), phi(f.all_states));
  const Eigen::VectorXd mu = LinearGram(phi(f.initial), phi(f.all_states)).colwise().mean();
  const Eigen::MatrixXd design = BellmanDesign(y, emb->Predict(k_sa, y_next), mu, 1.0);
  const DualProblem kernel_dual(f.r, design, 0.5, 0.0);
  Rng rng(8);
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd alpha = testing::RandomMatrix(f.all_states.rows(), 1, rng, 0.05);
    const Eigen::VectorXd theta = phi(f.all_states).transpose() * alpha;
    const double eta = rng.Uniform(0.5, 3.0);
    // The sample-based REPS dual (Eq. 7 with Eq. 13), written out directly.
    double sum = 0.0;
    const int n = static_cast<int>(f.r.size());
    const Eigen::MatrixXd ps = phi(f.s), pn = phi(f.next);
    for (int i = 0; i < n; ++i) {
      const double delta = f.r(i) + theta.dot((pn.row(i) - ps.row(i)).transpose());
      sum += std::exp(delta / eta) / n;
    }
    const double reps = eta * 0.5 + eta * std::log(sum);
    EXPECT_NEAR(kernel_dual.Value(eta, alpha), reps, 1e-10 * std::abs(reps)) << trial;
  }
}

TEST(DualTest, FallsBackToTheStrongConstraintDirectionsWhenInfeasible) {
  // An exact-kernel design where, with all ~70 numerically relevant directions, the constraints
  // cannot be met within KL 0.5; dropping the weakest directions makes it feasible.
  const testing::Flattened f = testing::Flatten(testing::PendulumRollouts(60, 13, 0.9, 20));
  const KernelSpec ks{{true, false}, {1.0, 2.5}, 1.0};
  const KernelSpec ka{{false}, {1.5}, 1.0};
  const Eigen::MatrixXd k_sa = GaussianGram(ks, f.s, f.s).cwiseProduct(GaussianGram(ka, f.a, f.a));
  auto emb = KernelEmbedding::Fit(k_sa, 1e-1);
  ASSERT_TRUE(emb.ok());
  const Eigen::MatrixXd design = BellmanDesign(
      GaussianGram(ks, f.s, f.all_states),
      emb->Predict(k_sa, GaussianGram(ks, f.next, f.all_states)),
      GaussianGram(ks, f.initial, f.all_states).colwise().mean().transpose(), 0.9);
  DualSolverOptions strict;
  strict.fallback_rank_tolerances.clear();
  const DualSolution full = MinimizeDual(f.r, design, 0.5, 0.0, strict);
  EXPECT_FALSE(full.feasible);
  const DualSolution sol = MinimizeDual(f.r, design, 0.5, 0.0, DualSolverOptions{});
  ASSERT_TRUE(sol.feasible) << sol.message;
  EXPECT_GT(sol.rank_tolerance_used, strict.rank_tolerance);
  EXPECT_LT(sol.reduced_dimension, full.reduced_dimension);
  EXPECT_NEAR(sol.kl, 0.5, 0.05);
  EXPECT_THAT(sol.message, ::testing::HasSubstr("constraints infeasible with all"));
}

TEST(DualTest, ReportsInfeasibleConstraintsInsteadOfGarbage) {
  // Every row of D has a first entry >= 1, so no weighting of the samples makes the weighted
  // feature difference zero: the dual is unbounded below and there is no feasible solution.
  Rng rng(23);
  Eigen::MatrixXd d = testing::RandomMatrix(50, 3, rng);
  d.col(0) = d.col(0).cwiseAbs().array() + 1.0;
  const Eigen::VectorXd r = testing::RandomMatrix(50, 1, rng);
  DualSolverOptions options;
  options.max_outer_iterations = 30;
  const DualSolution sol = MinimizeDual(r, d, 0.5, 0.0, options);
  EXPECT_FALSE(sol.feasible);
  EXPECT_FALSE(sol.converged);
  EXPECT_THAT(sol.message, ::testing::HasSubstr("no feasible solution"));
  // The advice fits the case: with eta at its floor and epsilon above log N (the largest KL N
  // weights can have) it says to use a smaller epsilon (before, "try a larger epsilon" always).
  const DualSolution big = MinimizeDual(r, d, 20.0, 0.0, options);
  ASSERT_FALSE(big.feasible);
  EXPECT_EQ(big.eta, options.eta_min);
  EXPECT_THAT(big.message, ::testing::HasSubstr(
                               "epsilon 20 is above log N = 3.91, the largest KL the weights of "
                               "these N = 50 transitions can have, so it never binds: use a "
                               "smaller epsilon"));
  EXPECT_THAT(big.message, ::testing::Not(::testing::HasSubstr("try a larger epsilon")));
  // Where eta is not at its floor, a larger epsilon may help, and the advice says so.
  EXPECT_GT(sol.eta, options.eta_min);
  EXPECT_THAT(sol.message, ::testing::HasSubstr("try a larger epsilon"));
}

// The dual is equivariant in the rewards' unit: rewards c r with the same design give eta c
// eta, alpha c alpha and the same weights. Before the eta bounds moved with the rewards' range,
// c = 1e-9 ended at eta_min with the KL below the bound and c = 1e12 was reported infeasible.
TEST(DualTest, TheSolutionScalesWithTheRewardsUnit) {
  const DesignCase c = testing::FeatureDesignCase(16);
  const DualSolverOptions options;
  const DualSolution ref = MinimizeDual(c.rewards, c.design, 0.5, 0.0, options);
  ASSERT_TRUE(ref.feasible) << ref.message;
  for (double unit : {1e-12, 1e-9, 1e6, 1e12, 1e60}) {
    const Eigen::VectorXd rewards = unit * c.rewards;
    const DualSolution sol = MinimizeDual(rewards, c.design, 0.5, 0.0, options);
    ASSERT_TRUE(sol.feasible) << "unit " << unit << ": " << sol.message;
    EXPECT_NEAR(sol.kl, ref.kl, 1e-6) << unit;
    EXPECT_NEAR(sol.eta / unit, ref.eta, 1e-8 * ref.eta) << unit;
    EXPECT_LE((sol.alpha / unit - ref.alpha).norm(), 1e-6 * ref.alpha.norm()) << unit;
    EXPECT_LE((SoftmaxWeights(sol.delta, sol.eta) - SoftmaxWeights(ref.delta, ref.eta)).norm(),
              1e-9)
        << unit;
  }
}

TEST(DualTest, EtaBoundsMoveOnlyWithARewardRangeOutsideOneThousandthToOneThousand) {
  const DualSolverOptions given;
  auto rewards_with_range = [](double range) {
    Eigen::VectorXd r(3);
    r << -7.0 * range, -6.5 * range, -6.0 * range;  // range = max - min
    return r;
  };
  for (double range : {1e-3, 0.5, 1.0, 222.0, 1e3}) {
    const DualSolverOptions o = WithEtaBoundsForRewards(given, rewards_with_range(range));
    EXPECT_EQ(o.eta_min, given.eta_min) << range;  // bit for bit: ordinary units unchanged
    EXPECT_EQ(o.eta_max, given.eta_max) << range;
  }
  DualSolverOptions o = WithEtaBoundsForRewards(given, rewards_with_range(1e-7));
  EXPECT_NEAR(o.eta_min, given.eta_min * 1e-4, 1e-12 * given.eta_min * 1e-4);
  EXPECT_EQ(o.eta_max, given.eta_max);
  o = WithEtaBoundsForRewards(given, rewards_with_range(1e12));
  EXPECT_EQ(o.eta_min, given.eta_min);
  EXPECT_NEAR(o.eta_max, given.eta_max * 1e9, 1e-12 * given.eta_max * 1e9);
  // Clamped at the extremes, and equal rewards (no range) keep the given bounds.
  EXPECT_EQ(WithEtaBoundsForRewards(given, rewards_with_range(1e299)).eta_max, 1e300);
  EXPECT_EQ(WithEtaBoundsForRewards(given, rewards_with_range(1e-299)).eta_min, 1e-300);
  o = WithEtaBoundsForRewards(given, Eigen::VectorXd::Constant(4, 3.0));
  EXPECT_EQ(o.eta_min, given.eta_min);
  EXPECT_EQ(o.eta_max, given.eta_max);
}

// Rewards equal but for rounding have no unit to follow: the given bounds stay, and the weights
// stay uniform instead of being fitted to the last bits (a review found the first version of
// the widening giving KL 0.5 and ESS 100 of 200 on such rewards, infeasible with a design).
TEST(DualTest, RewardsEqualButForRoundingKeepUniformWeights) {
  Eigen::VectorXd r(200);
  for (Eigen::Index i = 0; i < r.size(); ++i) r(i) = -1.0 + static_cast<double>(i % 3) * 1e-16;
  ASSERT_GT(r.maxCoeff() - r.minCoeff(), 0.0);
  const DualSolverOptions given;
  const DualSolverOptions o = WithEtaBoundsForRewards(given, r);
  EXPECT_EQ(o.eta_min, given.eta_min);
  EXPECT_EQ(o.eta_max, given.eta_max);
  const DualSolution sol = MinimizeDual(r, Eigen::MatrixXd(200, 0), 0.5, 0.0, given);
  ASSERT_TRUE(sol.feasible) << sol.message;
  EXPECT_LT(sol.kl, 1e-6);
  EXPECT_GT(sol.ess, 199.0);
  // Rewards near zero whose differences are their whole size do have a unit (here 1e-12).
  Eigen::VectorXd small(3);
  small << 0.0, 1e-12, 2e-12;
  EXPECT_LT(WithEtaBoundsForRewards(given, small).eta_min, given.eta_min);
}

TEST(DualTest, ConstantRewardsGiveUniformWeights) {
  // With no design and equal rewards every eta is optimal, the weights stay uniform (KL 0).
  const Eigen::VectorXd r = Eigen::VectorXd::Constant(30, -2.0);
  const DualSolution sol = MinimizeDual(r, Eigen::MatrixXd(30, 0), 0.5, 0.0, DualSolverOptions{});
  EXPECT_TRUE(sol.feasible) << sol.message;
  EXPECT_NEAR(sol.kl, 0.0, 1e-12);
  EXPECT_NEAR(sol.ess, 30.0, 1e-9);
}

TEST(DualTest, OptionsValidateNamesTheField) {
  DualSolverOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.eta_min = 10;
  o.eta_max = 1;
  EXPECT_THAT(std::string(o.Validate().message()), ::testing::HasSubstr("dual.eta_min"));
  o = DualSolverOptions{};
  o.kl_tolerance = 0;
  EXPECT_THAT(std::string(o.Validate().message()), ::testing::HasSubstr("dual.kl_tolerance"));
}

}  // namespace
}  // namespace reps
