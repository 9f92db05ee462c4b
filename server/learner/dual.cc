#include "server/learner/dual.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/learner/linalg.h"

namespace reps {
namespace {

// Log-sum-exp pieces of the dual at fixed delta and eta, max-shifted.
struct SoftmaxStats {
  Eigen::VectorXd weights;  // normalised softmax(delta / eta)
  double log_mean_exp = 0;  // log(1/n sum exp(delta / eta))   (not multiplied by eta)
  double mean_delta = 0;    // sum_i w_i delta_i
  double var_delta = 0;     // sum_i w_i (delta_i - mean)^2
  double kl = 0;            // sum_i w_i log(n w_i)
};

SoftmaxStats Stats(const Eigen::VectorXd& delta, double eta) {
  SoftmaxStats s;
  const double n = static_cast<double>(delta.size());
  const double m = delta.maxCoeff();
  const Eigen::ArrayXd x = (delta.array() - m) / eta;  // <= 0, the shifted exponents
  s.weights = x.exp().matrix();
  const double z = s.weights.sum();  // >= 1
  s.weights /= z;
  s.log_mean_exp = m / eta + std::log(z / n);
  s.mean_delta = s.weights.dot(delta);
  s.var_delta = s.weights.dot((delta.array() - s.mean_delta).square().matrix());
  // KL = sum w (delta / eta) - log mean exp(delta / eta), from the shifted exponents so that
  // a tiny eta does not amplify the rounding of sum w delta.
  s.kl = std::max(0.0, s.weights.dot(x.matrix()) - std::log(z / n));
  return s;
}

// g at Bellman errors delta (= r + B beta), eta and |beta|^2: eta eps + eta log mean
// exp(delta / eta) + l2 |beta|^2 (the reduction preserves |alpha| = |beta|).
double ValueAt(const Eigen::VectorXd& delta, double beta_squared_norm, double eta,
               double epsilon, double l2) {
  const double m = delta.maxCoeff();
  const double z = ((delta.array() - m) / eta).exp().sum();
  return eta * epsilon + m + eta * std::log(z / static_cast<double>(delta.size())) +
         l2 * beta_squared_norm;
}

// The 1-D minimisation over eta > 0 at fixed delta: g is convex in eta with derivative
// eps - KL(eta), and KL decreases monotonically in eta, so the minimiser is the root of
// KL(eta) = eps on [eta_min, eta_max] (or a bound if there is none). Safeguarded Newton on
// u = log eta with a bisection bracket.
double SolveEta(const Eigen::VectorXd& delta, double epsilon, double eta_min, double eta_max,
                double guess) {
  const double lo0 = std::log(eta_min), hi0 = std::log(eta_max);
  auto f = [&](double u, double* deriv) {
    const double eta = std::exp(u);
    const SoftmaxStats s = Stats(delta, eta);
    // d KL / d u = eta d KL / d eta = -Var_w(delta) / eta^2.
    if (deriv != nullptr) *deriv = -s.var_delta / (eta * eta);
    return s.kl - epsilon;
  };
  if (f(lo0, nullptr) <= 0.0) return eta_min;  // even the greediest weights are within eps
  if (f(hi0, nullptr) >= 0.0) return eta_max;
  double lo = lo0, hi = hi0;  // f(lo) > 0 > f(hi)
  double u = (guess > 0.0 && std::isfinite(guess)) ? std::clamp(std::log(guess), lo, hi)
                                                    : 0.5 * (lo + hi);
  for (int it = 0; it < 200; ++it) {
    double d = 0.0;
    const double fu = f(u, &d);
    if (std::abs(fu) <= 1e-10 * epsilon) break;
    if (fu > 0.0) lo = u; else hi = u;
    double next = (d < 0.0) ? u - fu / d : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (hi - lo < 1e-14) break;
    u = next;
  }
  return std::exp(u);
}

}  // namespace

DualProblem::DualProblem(const Eigen::VectorXd& rewards, const Eigen::MatrixXd& design,
                         double epsilon, double l2)
    : rewards_(rewards), design_(design), epsilon_(epsilon), l2_(l2) {}

Eigen::VectorXd DualProblem::BellmanErrors(const Eigen::VectorXd& alpha) const {
  Eigen::VectorXd delta = rewards_;
  delta.noalias() += design_ * alpha;
  return delta;
}

double DualProblem::Value(double eta, const Eigen::VectorXd& alpha) const {
  const SoftmaxStats s = Stats(BellmanErrors(alpha), eta);
  return eta * epsilon_ + eta * s.log_mean_exp + l2_ * alpha.squaredNorm();
}

void DualProblem::Derivatives(double eta, const Eigen::VectorXd& alpha, double* value,
                              Eigen::VectorXd* gradient, Eigen::MatrixXd* hessian) const {
  const Eigen::VectorXd delta = BellmanErrors(alpha);
  const SoftmaxStats s = Stats(delta, eta);
  const int m = dimension();
  if (value != nullptr) {
    *value = eta * epsilon_ + eta * s.log_mean_exp + l2_ * alpha.squaredNorm();
  }
  const Eigen::VectorXd mean_row = design_.transpose() * s.weights;  // sum_i w_i D_i
  if (gradient != nullptr) {
    gradient->resize(1 + m);
    (*gradient)(0) = epsilon_ - s.kl;  // d g / d eta
    gradient->tail(m) = mean_row + 2.0 * l2_ * alpha;
  }
  if (hessian != nullptr) {
    // App. A: H = (1/eta) sum_i w_i (u_i - u_bar)(u_i - u_bar)^T with u_i = [-delta_i/eta, D_i].
    // (The paper prints -delta_i in the first entry; the 1/eta there is what the derivative of
    // its gradient gives, and what the finite-difference test checks.)
    hessian->resize(1 + m, 1 + m);
    const Eigen::VectorXd centred = delta.array() - s.mean_delta;
    (*hessian)(0, 0) = s.var_delta / (eta * eta * eta);
    const Eigen::VectorXd cross =
        -(design_.transpose() * (s.weights.cwiseProduct(centred))) / (eta * eta);
    hessian->block(1, 0, m, 1) = cross;
    hessian->block(0, 1, 1, m) = cross.transpose();
    Eigen::MatrixXd haa = WeightedGramOfColumns(design_, s.weights);
    haa.noalias() -= mean_row * mean_row.transpose();
    haa /= eta;
    haa.diagonal().array() += 2.0 * l2_;
    hessian->block(1, 1, m, m) = haa;
  }
}

Eigen::VectorXd SoftmaxWeights(const Eigen::VectorXd& delta, double eta) {
  return Stats(delta, eta).weights;
}

double WeightsKl(const Eigen::VectorXd& w) {
  const double n = static_cast<double>(w.size());
  double kl = 0.0;
  for (Eigen::Index i = 0; i < w.size(); ++i) {
    if (w(i) > 0.0) kl += w(i) * std::log(n * w(i));
  }
  return std::max(0.0, kl);
}

double EffectiveSampleSize(const Eigen::VectorXd& w) { return 1.0 / w.squaredNorm(); }

absl::Status DualSolverOptions::Validate() const {
  auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  if (!positive(kl_tolerance) || kl_tolerance >= 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("dual.kl_tolerance must be in (0, 1), got ", kl_tolerance));
  }
  if (!positive(gradient_tolerance)) {
    return absl::InvalidArgumentError(
        absl::StrCat("dual.gradient_tolerance must be positive, got ", gradient_tolerance));
  }
  if (!(usable_gradient_tolerance >= gradient_tolerance) ||
      !std::isfinite(usable_gradient_tolerance)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dual.usable_gradient_tolerance must be >= gradient_tolerance, got ",
        usable_gradient_tolerance));
  }
  if (max_outer_iterations < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dual.max_outer_iterations must be >= 1, got ", max_outer_iterations));
  }
  if (max_profiled_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("dual.max_profiled_steps must be >= 0, got ", max_profiled_steps));
  }
  if (newton_steps_per_round < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dual.newton_steps_per_round must be >= 1, got ", newton_steps_per_round));
  }
  if (!positive(eta_min) || !positive(eta_max) || !(eta_min < eta_max)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dual.eta_min and dual.eta_max must satisfy 0 < eta_min < eta_max, got ", eta_min,
        " and ", eta_max));
  }
  if (!(rank_tolerance >= 0.0) || rank_tolerance >= 1e-2) {
    return absl::InvalidArgumentError(
        absl::StrCat("dual.rank_tolerance must be in [0, 0.01), got ", rank_tolerance));
  }
  for (double t : fallback_rank_tolerances) {
    if (!(t > 0.0) || t >= 1.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("dual.fallback_rank_tolerances entries must be in (0, 1), got ", t));
    }
  }
  return absl::OkStatus();
}

namespace {

// The reduced problem, delta = r + B beta with |alpha| = |beta|, by the coordinate descent of
// Sec. 2.2 in two phases.
//
// 1. Up to max_profiled_steps rounds of Newton's method on the profiled dual
//    g(beta) = min_eta G(eta, beta): each round minimises eta exactly (SolveEta, warm-started)
//    and takes one damped Newton step on beta. By the envelope theorem g's gradient is G_beta
//    at eta*(beta); its Hessian is the Schur complement G_bb - G_be G_eb / G_ee of App. A's
//    blocks (at a bound of [eta_min, eta_max] eta does not respond, and G_bb alone is used).
//    The line search re-minimises eta at every trial point. Plain alternation zig-zags when
//    eta and beta are coupled, as they usually are: on the pendulum benchmark (n = 1514, 207
//    directions) it took 20 Newton steps where this takes 7, to the same tolerance.
// 2. If that has not converged, the plain alternation from where it stopped: an exact eta step,
//    then up to newton_steps_per_round Newton steps on beta at that fixed eta. This is the
//    phase that finishes when the KL bound does not bind (a large epsilon, e.g. 5 on the
//    pendulum): the minimum is then at eta -> 0, where g is nearly piecewise linear and the
//    profiled steps crawl while eta hovers just above eta_min; at eta = eta_min exactly the
//    fixed-eta problem is smooth at that scale and Newton converges.
struct ReducedRun {
  double eta = 0;
  Eigen::VectorXd beta;
  double grad_rel = std::numeric_limits<double>::infinity();
  bool finite = true;
  int iterations = 0;
  int newton_steps = 0;
  int profiled_steps = 0;  // of newton_steps, in phase 1
};

// p = -(H + mu I)^{-1} grad with the smallest Levenberg damping mu (from 1e-10 of H's mean
// diagonal, times 100 per attempt) for which the Cholesky succeeds: H is only positive
// semi-definite where the weighted samples do not span all directions (and a Schur complement
// may round to slightly indefinite). Empty if no damping works.
Eigen::VectorXd DampedNewtonStep(const Eigen::MatrixXd& h, const Eigen::VectorXd& grad) {
  const Eigen::Index k = h.rows();
  double mu = 1e-10 * std::max(h.trace() / static_cast<double>(k), 1e-300);
  for (int attempt = 0; attempt < 20; ++attempt) {
    Eigen::MatrixXd hd = h;
    hd.diagonal().array() += mu;
    Eigen::LLT<Eigen::MatrixXd> llt(hd);
    if (llt.info() == Eigen::Success) {
      Eigen::VectorXd p = -llt.solve(grad);
      if (p.allFinite()) return p;
    }
    mu *= 100.0;
  }
  return Eigen::VectorXd();
}

class ReducedSolver {
 public:
  ReducedSolver(const Eigen::VectorXd& rewards, const Eigen::MatrixXd& basis_design,
                double epsilon, double l2, const DualSolverOptions& options)
      : rewards_(rewards), b_(basis_design), epsilon_(epsilon), l2_(l2), options_(options),
        k_(basis_design.cols()),
        row_scale_(k_ > 0 ? std::sqrt(basis_design.rowwise().squaredNorm().mean()) : 1.0) {}

  ReducedRun Run(double eta0, Eigen::VectorXd beta) {
    run_ = ReducedRun{};
    beta_ = std::move(beta);
    delta_ = Deltas(beta_);
    eta_ = eta0;
    bool done = false;
    for (int step = 0; step < options_.max_profiled_steps && !done; ++step) {
      if (step == 0) eta_ = Eta(delta_, eta_);
      if (Check()) {
        done = true;
      } else if (!NewtonStep(/*profiled=*/true)) {
        break;  // no descent along the profiled step: phase 2 takes over
      }
    }
    for (int round = 0; round < options_.max_outer_iterations && !done; ++round) {
      eta_ = Eta(delta_, eta_);
      if (Check()) break;
      for (int step = 0; step < options_.newton_steps_per_round; ++step) {
        if (!NewtonStep(/*profiled=*/false)) break;
        Refresh();
        if (GradRel() <= 0.1 * options_.gradient_tolerance) break;
      }
    }
    run_.eta = eta_;
    run_.beta = std::move(beta_);
    return run_;
  }

 private:
  Eigen::VectorXd Deltas(const Eigen::VectorXd& beta) const {
    Eigen::VectorXd d = rewards_;
    if (k_ > 0) d.noalias() += b_ * beta;
    return d;
  }
  double Eta(const Eigen::VectorXd& delta, double guess) const {
    return SolveEta(delta, epsilon_, options_.eta_min, options_.eta_max, guess);
  }
  // The softmax statistics and sum_i w_i B_i at the current (delta, eta). Check() and the
  // steps' callers refresh them whenever beta or eta has moved; each step starts from them.
  void Refresh() {
    s_ = Stats(delta_, eta_);
    mean_row_.noalias() = b_.transpose() * s_.weights;
  }
  Eigen::VectorXd Gradient() const { return mean_row_ + 2.0 * l2_ * beta_; }
  double GradRel() const { return k_ > 0 ? Gradient().norm() / row_scale_ : 0.0; }
  // A new round at (beta, eta): true when it should stop (converged, non-finite, or the
  // unbounded dual's signature).
  bool Check() {
    ++run_.iterations;
    Refresh();
    run_.grad_rel = GradRel();
    if (!std::isfinite(run_.grad_rel) || !std::isfinite(eta_)) {
      run_.finite = false;
      return true;
    }
    if (run_.grad_rel <= options_.gradient_tolerance) return true;
    // An unbounded dual (primal infeasible) shows as eta pinned at its upper bound while the
    // weights stay concentrated: the Bellman errors have grown without bound.
    return eta_ >= options_.eta_max && s_.kl > epsilon_ * (1.0 + options_.kl_tolerance);
  }
  // Armijo backtracking from (beta, delta, eta) along p; `profiled` re-minimises eta at each
  // trial point, otherwise eta stays fixed. Moves and returns true on sufficient decrease.
  bool LineSearch(const Eigen::VectorXd& p, const Eigen::VectorXd& grad, bool profiled) {
    const double slope = grad.dot(p);
    if (!(slope < 0.0)) return false;
    const Eigen::VectorXd bp = b_ * p;
    const double g0 = ValueAt(delta_, beta_.squaredNorm(), eta_, epsilon_, l2_);
    double t = 1.0;
    for (int ls = 0; ls < 40; ++ls, t *= 0.5) {
      const Eigen::VectorXd trial_delta = delta_ + t * bp;
      const Eigen::VectorXd trial_beta = beta_ + t * p;
      const double trial_eta = profiled ? Eta(trial_delta, eta_) : eta_;
      const double gt = ValueAt(trial_delta, trial_beta.squaredNorm(), trial_eta, epsilon_, l2_);
      if (std::isfinite(gt) && gt <= g0 + 1e-4 * t * slope) {
        beta_ = trial_beta;
        eta_ = trial_eta;
        delta_ = Deltas(beta_);  // exact, not accumulated along the steps
        return true;
      }
    }
    return false;
  }
  // One damped Newton step on beta from the refreshed statistics. `profiled`: on g with eta
  // minimised out, whose Hessian is G_bb - G_be G_eb / G_ee (App. A's blocks; G_bb alone at a
  // bound of eta's interval, where eta does not respond), eta re-minimised along the line
  // search; otherwise at fixed eta, Hessian G_bb.
  bool NewtonStep(bool profiled) {
    const Eigen::VectorXd grad = Gradient();
    // G_bb without the l2 term: (B^T W B - m m^T) / eta.
    Eigen::MatrixXd h = WeightedGramOfColumns(b_, s_.weights, &weighted_rows_);
    h.noalias() -= mean_row_ * mean_row_.transpose();
    h /= eta_;
    if (profiled && eta_ > options_.eta_min && eta_ < options_.eta_max && s_.var_delta > 0.0) {
      // G_be = -B^T (w o (delta - mean)) / eta^2, G_ee = Var_w(delta) / eta^3.
      const Eigen::VectorXd g_be =
          (b_.transpose() * s_.weights.cwiseProduct((delta_.array() - s_.mean_delta).matrix())) /
          (-eta_ * eta_);
      const double g_ee = s_.var_delta / (eta_ * eta_ * eta_);
      h.noalias() -= g_be * (g_be.transpose() / g_ee);
    }
    h.diagonal().array() += 2.0 * l2_;
    const Eigen::VectorXd p = DampedNewtonStep(h, grad);
    if (p.size() != k_) return false;
    ++run_.newton_steps;
    if (profiled) ++run_.profiled_steps;
    return LineSearch(p, grad, profiled);
  }

  const Eigen::VectorXd& rewards_;
  const Eigen::MatrixXd& b_;
  const double epsilon_, l2_;
  const DualSolverOptions& options_;
  const Eigen::Index k_;
  const double row_scale_;
  ReducedRun run_;
  Eigen::VectorXd beta_, delta_;
  double eta_ = 0.0;
  SoftmaxStats s_;            // at (delta_, eta_) after Refresh()
  Eigen::VectorXd mean_row_;  // B^T s_.weights
  Eigen::MatrixXd weighted_rows_;  // WeightedGramOfColumns' scratch, n x k, reused every step
};

}  // namespace

DualSolverOptions WithEtaBoundsForRewards(const DualSolverOptions& options,
                                          const Eigen::VectorXd& rewards) {
  DualSolverOptions widened = options;
  if (rewards.size() == 0) return widened;
  const double range = rewards.maxCoeff() - rewards.minCoeff();
  // Equal rewards, or equal but for rounding: no unit to follow (widening there would fit eta
  // to the last bits and throw half the samples away).
  if (!(range > 1e-12 * rewards.cwiseAbs().maxCoeff())) return widened;
  constexpr double kLowRange = 1e-3, kHighRange = 1e3;
  if (range < kLowRange) {
    widened.eta_min = std::max(options.eta_min * (range / kLowRange), 1e-300);
  } else if (range > kHighRange) {
    widened.eta_max = std::min(options.eta_max * (range / kHighRange), 1e300);
  }
  return widened;
}

DualSolution MinimizeDual(const Eigen::VectorXd& rewards, const Eigen::MatrixXd& design,
                          double epsilon, double l2, const DualSolverOptions& given_options,
                          double eta0, const Eigen::VectorXd& alpha0) {
  const DualSolverOptions options = WithEtaBoundsForRewards(given_options, rewards);
  DualSolution sol;
  const Eigen::Index n = rewards.size();
  const Eigen::Index m = design.cols();

  // Reduction to the numerical row space of D, keeping |alpha| = |beta| and delta unchanged:
  // m <= n: D^T D = V L V^T, B = D V, alpha = V beta;
  // m  > n: D D^T = U L U^T, B = U L^{1/2}, alpha = D^T U L^{-1/2} beta.
  // Columns are ordered by decreasing eigenvalue, so a larger cut-off keeps a prefix.
  Eigen::MatrixXd basis_design;  // B, n x K
  Eigen::MatrixXd to_alpha;      // m x K: alpha = to_alpha * beta
  Eigen::VectorXd eigenvalues;   // K, descending
  if (m > 0) {
    if (m <= n) {
      RangeEigen re = RangeEigenDecomposition(GramOfColumns(design), options.rank_tolerance);
      to_alpha = std::move(re.vectors);
      eigenvalues = std::move(re.eigenvalues);
      basis_design.noalias() = design * to_alpha;
    } else {
      RangeEigen re =
          RangeEigenDecomposition(GramOfColumns(design.transpose()), options.rank_tolerance);
      to_alpha.noalias() = design.transpose() *
                           (re.vectors * re.eigenvalues.cwiseSqrt().cwiseInverse().asDiagonal());
      // B = D to_alpha (~ U L^{1/2}), formed explicitly so that delta = r + D alpha holds for
      // the reported alpha to rounding, not only to the accuracy of the eigenvectors.
      basis_design.noalias() = design * to_alpha;
      eigenvalues = std::move(re.eigenvalues);
    }
  } else {
    basis_design.resize(n, 0);
    to_alpha.resize(0, 0);
  }
  Eigen::VectorXd beta0 = Eigen::VectorXd::Zero(basis_design.cols());
  if (alpha0.size() == m && m > 0 && alpha0.allFinite()) {
    beta0 = to_alpha.transpose() * alpha0;  // to_alpha has orthonormal columns
  }

  std::vector<double> tolerances = {options.rank_tolerance};
  for (double t : options.fallback_rank_tolerances) {
    if (t > tolerances.back()) tolerances.push_back(t);
  }
  const double lambda_max = eigenvalues.size() > 0 ? eigenvalues(0) : 0.0;
  Eigen::Index previous_k = -1;
  for (std::size_t attempt = 0; attempt < tolerances.size(); ++attempt) {
    Eigen::Index k = 0;
    while (k < eigenvalues.size() && eigenvalues(k) > tolerances[attempt] * lambda_max) ++k;
    if (k == previous_k) continue;  // same subspace as the last attempt
    previous_k = k;
    const Eigen::MatrixXd truncated =
        k < basis_design.cols() ? Eigen::MatrixXd(basis_design.leftCols(k)) : Eigen::MatrixXd();
    ReducedSolver solver(rewards, k < basis_design.cols() ? truncated : basis_design, epsilon, l2,
                         options);
    const ReducedRun run =
        solver.Run(eta0, attempt == 0 ? Eigen::VectorXd(beta0.head(k)) : Eigen::VectorXd::Zero(k));
    sol = DualSolution{};
    sol.reduced_dimension = static_cast<int>(k);
    sol.rank_tolerance_used = tolerances[attempt];
    sol.iterations = run.iterations;
    sol.newton_steps = run.newton_steps;
    sol.profiled_steps = run.profiled_steps;
    sol.eta = run.eta;
    sol.alpha = m > 0 ? Eigen::VectorXd(to_alpha.leftCols(k) * run.beta) : Eigen::VectorXd();
    sol.delta = rewards;
    if (k > 0) sol.delta.noalias() += basis_design.leftCols(k) * run.beta;
    const SoftmaxStats s = Stats(sol.delta, run.eta);
    sol.kl = s.kl;
    sol.ess = EffectiveSampleSize(s.weights);
    sol.value = run.eta * epsilon + run.eta * s.log_mean_exp + l2 * run.beta.squaredNorm();
    sol.gradient_norm = run.grad_rel;
    const bool finite = run.finite && std::isfinite(sol.value) && sol.alpha.allFinite() &&
                        std::isfinite(sol.kl);
    const bool kl_ok = sol.kl <= epsilon * (1.0 + options.kl_tolerance) &&
                       (sol.kl >= epsilon * (1.0 - options.kl_tolerance) ||
                        run.eta <= options.eta_min);
    if (!finite) {
      sol.message = "dual minimisation produced non-finite values";
    } else if (run.grad_rel > options.usable_gradient_tolerance) {
      // At the smallest eta the KL bound no longer binds: a larger epsilon cannot help, and one
      // above log N, the largest KL N weights can have, never binds at all (before, the advice
      // was "try a larger epsilon" whatever the case).
      const bool at_eta_min = run.eta <= options.eta_min * (1.0 + 1e-9);
      const double max_kl = std::log(static_cast<double>(rewards.size()));
      const std::string advice =
          !at_eta_min ? std::string("try a larger epsilon, fewer value features, the PCA "
                                    "projection or an l2 term")
          : epsilon >= max_kl
              ? absl::StrFormat("epsilon %.3g is above log N = %.3g, the largest KL the "
                                "weights of these N = %d transitions can have, so it never "
                                "binds: use a smaller epsilon; or fewer value features, the "
                                "PCA projection or an l2 term",
                                epsilon, max_kl, static_cast<int>(rewards.size()))
              : std::string("at the smallest eta the KL bound does not bind, so a larger "
                            "epsilon cannot help: try fewer value features, the PCA "
                            "projection or an l2 term");
      sol.message = absl::StrFormat(
          "no feasible solution: after %d rounds the relative gradient in alpha is %.3g and "
          "the weights have KL %.3g at eta %.3g (the feature constraints cannot be met within "
          "KL %.3g, even keeping only the %d strongest constraint directions; %s)",
          sol.iterations, run.grad_rel, sol.kl, run.eta, epsilon, sol.reduced_dimension, advice);
    } else if (!kl_ok) {
      sol.message = absl::StrFormat(
          "achieved KL %.4g is not within %.2g%% of epsilon %.4g (eta %.3g)", sol.kl,
          100 * options.kl_tolerance, epsilon, run.eta);
    } else {
      sol.feasible = true;
      sol.converged = run.grad_rel <= options.gradient_tolerance;
      if (attempt > 0) {
        sol.message = absl::StrFormat(
            "constraints infeasible with all %d directions; solved keeping the %d directions "
            "with eigenvalue ratio > %.0e",
            static_cast<int>(eigenvalues.size()), sol.reduced_dimension, tolerances[attempt]);
      }
      if (!sol.converged) {
        if (!sol.message.empty()) sol.message += "; ";
        sol.message += absl::StrFormat(
            "stopped after %d rounds with relative gradient %.3g (usable; tolerance %.3g)",
            sol.iterations, run.grad_rel, options.gradient_tolerance);
      }
      break;
    }
  }
  return sol;
}

}  // namespace reps
