// The NP-REPS dual (Eq. 11-12, App. A) and its minimisation by the paper's coordinate descent
// (Sec. 2.2; first with alpha steps that account for eta's response, see dual.cc):
// g(eta, alpha) = eta eps + eta log(1/n sum_i exp(delta_i / eta)) + l2 |alpha|^2,
// with Bellman errors delta = r + D alpha for a design matrix D (n x m) built by either path
// (features: D = gamma Z'_pred + (1 - gamma) 1 mu_1^T - Z; kernels: Eq. 12/14 in kernel form).
// Log-sum-exp is max-shifted everywhere. Pure functions of their inputs; thread-compatible.
#ifndef REPS_SERVER_LEARNER_DUAL_H_
#define REPS_SERVER_LEARNER_DUAL_H_

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"

namespace reps {

class DualProblem {
 public:
  // rewards: n; design: n x m; epsilon > 0; l2 >= 0. Referenced, not copied: the arguments
  // must outlive the problem.
  DualProblem(const Eigen::VectorXd& rewards, const Eigen::MatrixXd& design, double epsilon,
              double l2);

  int num_samples() const { return static_cast<int>(rewards_.size()); }
  int dimension() const { return static_cast<int>(design_.cols()); }

  // delta = r + D alpha.
  Eigen::VectorXd BellmanErrors(const Eigen::VectorXd& alpha) const;
  double Value(double eta, const Eigen::VectorXd& alpha) const;
  // Value, gradient and Hessian with respect to (eta, alpha) in that order (size 1 + m),
  // analytic as in App. A (with u_i = [-delta_i / eta, D_i], see dual.cc).
  void Derivatives(double eta, const Eigen::VectorXd& alpha, double* value,
                   Eigen::VectorXd* gradient, Eigen::MatrixXd* hessian) const;

 private:
  const Eigen::VectorXd& rewards_;
  const Eigen::MatrixXd& design_;
  double epsilon_;
  double l2_;
};

// Normalised weights w_i = exp(delta_i / eta) / sum_j exp(delta_j / eta) (max-shifted).
Eigen::VectorXd SoftmaxWeights(const Eigen::VectorXd& delta, double eta);
// KL(w || uniform) = sum_i w_i log(n w_i) for normalised weights w.
double WeightsKl(const Eigen::VectorXd& normalized_weights);
// Kish effective sample size 1 / sum_i w_i^2 for normalised weights (between 1 and n).
double EffectiveSampleSize(const Eigen::VectorXd& normalized_weights);

struct DualSolverOptions {
  double kl_tolerance = 0.01;         // success needs |KL - eps| <= kl_tolerance * eps
  double gradient_tolerance = 1e-6;   // |grad_alpha| <= tol x RMS row norm of the design
  double usable_gradient_tolerance = 1e-3;  // looser bound for a not fully converged solution
  // Phase 1 (dual.cc): Newton steps on the dual with eta minimised out, one per round.
  int max_profiled_steps = 15;
  // Phase 2, if phase 1 has not converged: rounds of an eta step and up to
  // newton_steps_per_round Newton steps on alpha at that fixed eta.
  int max_outer_iterations = 100;
  int newton_steps_per_round = 4;
  // Bounds of the 1-D minimisation on log eta, for rewards whose range (max - min) is within
  // [1e-3, 1e3]; MinimizeDual moves them with a range outside it (WithEtaBoundsForRewards).
  double eta_min = 1e-8;
  double eta_max = 1e8;
  // Directions of alpha along which the squared singular value of the design is below
  // rank_tolerance x the largest do not change delta (to double precision) and are dropped.
  double rank_tolerance = 1e-10;
  // When the constraints cannot be met (the dual is unbounded), the weakest constraint
  // directions are the usual culprit (Sec. 3.8 drops them by PCA for the same reason): retry
  // with these larger eigenvalue-ratio cut-offs in turn, reporting the one used. Empty: no retry.
  std::vector<double> fallback_rank_tolerances = {1e-8, 1e-6, 1e-4};

  absl::Status Validate() const;
};

struct DualSolution {
  bool feasible = false;   // a finite solution whose weights meet the KL bound: usable
  bool converged = false;  // feasible and the alpha gradient below gradient_tolerance
  std::string message;     // why not, when not
  double eta = 0;
  Eigen::VectorXd alpha;   // in the design's coordinates (m)
  Eigen::VectorXd delta;   // Bellman errors at the solution (n)
  double value = 0;        // g(eta, alpha)
  double kl = 0;           // achieved KL of the normalised weights
  double ess = 0;          // effective sample size of the weights
  double gradient_norm = 0;  // relative |grad_alpha| at the solution
  int iterations = 0;      // coordinate-descent rounds used
  int newton_steps = 0;    // Newton steps on alpha in total
  int profiled_steps = 0;  // of those, steps with eta minimised out (phase 1)
  int reduced_dimension = 0;  // dimension actually optimised after the rank reduction
  double rank_tolerance_used = 0;  // the eigenvalue-ratio cut-off of that reduction
};

// REPS is equivariant in the rewards' unit: rewards c r give eta c eta, alpha c alpha and the
// same weights (with l2 / c). Fixed bounds on eta are not: rewards whose range was 1e-9 pinned
// eta at eta_min with the KL far below epsilon (an update that hardly moves, reported as
// feasible), and a range of 1e10 needed an eta above eta_max (reported as unmeetable
// constraints). So the bounds move with the rewards' range R = max - min where it leaves
// [1e-3, 1e3]: below it eta_min becomes eta_min R / 1e-3, above it eta_max becomes
// eta_max R / 1e3 (kept within [1e-300, 1e300]). Ranges inside keep the given bounds exactly,
// so every experiment of ordinary units solves bit for bit as before; so does a range at
// rounding level (at most 1e-12 of the largest |reward|: rewards equal but for their last
// bits). Tested for units 1e-12 ... 1e60 with alpha_l2 = 0 (with an l2 term the problem itself
// changes with the unit unless l2 is scaled by 1 / unit); at units near 1e-300 the solver's
// second derivatives underflow.
DualSolverOptions WithEtaBoundsForRewards(const DualSolverOptions& options,
                                          const Eigen::VectorXd& rewards);

// Minimises g over eta in [eta_min, eta_max] (widened by WithEtaBoundsForRewards) and alpha in
// R^m. eta0 > 0 and alpha0 (size m) are warm starts (eta0 <= 0 or an empty alpha0: start from
// the reward-only solution).
DualSolution MinimizeDual(const Eigen::VectorXd& rewards, const Eigen::MatrixXd& design,
                          double epsilon, double l2, const DualSolverOptions& options,
                          double eta0 = 0.0, const Eigen::VectorXd& alpha0 = Eigen::VectorXd());

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_DUAL_H_
