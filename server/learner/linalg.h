// Small dense linear-algebra building blocks shared by the learner: a pivoted (incomplete)
// Cholesky factorisation that reveals numerical rank, and the eigen-decomposition of a PSD
// Gram matrix restricted to its numerical range built on it. Factorise-and-solve throughout;
// no explicit inverses. Pure functions; thread-compatible.
#ifndef REPS_SERVER_LEARNER_LINALG_H_
#define REPS_SERVER_LEARNER_LINALG_H_

#include <vector>

#include "Eigen/Core"

namespace reps {

// Greedy pivoted Cholesky of a symmetric PSD matrix G (m x m): G ~ F F^T with F (m x k),
// stopping when the largest remaining diagonal entry is <= rel_tol x the largest diagonal of G
// (or k = max_rank when max_rank > 0). Cost O(m k^2). `pivots` (optional) receives the chosen
// indices in order.
Eigen::MatrixXd PivotedCholesky(const Eigen::MatrixXd& gram, double rel_tol, int max_rank = 0,
                                std::vector<int>* pivots = nullptr);

struct RangeEigen {
  Eigen::MatrixXd vectors;      // m x k, orthonormal columns
  Eigen::VectorXd eigenvalues;  // k, descending
};

// Eigen-decomposition of a PSD Gram matrix on its numerical range: G ~ V diag(lambda) V^T with
// the k eigenvalues lambda_j > rel_tol x lambda_max. Uses the pivoted Cholesky factor, so the
// cost is O(m k^2 + k^3) rather than O(m^3) when the numerical rank k is small. max_keep > 0
// keeps at most the max_keep leading eigenpairs of those.
RangeEigen RangeEigenDecomposition(const Eigen::MatrixXd& gram, double rel_tol, int max_keep = 0);

// G = X^T X (both triangles).
Eigen::MatrixXd GramOfColumns(const Eigen::MatrixXd& x);
// G = X^T diag(w) X (w >= 0). `scratch`, when given, holds diag(sqrt w) X: repeated calls on
// matrices of one shape (the dual's Newton steps) then reuse one n x k buffer instead of
// allocating, and faulting in, a fresh one each time.
Eigen::MatrixXd WeightedGramOfColumns(const Eigen::MatrixXd& x, const Eigen::VectorXd& w,
                                      Eigen::MatrixXd* scratch = nullptr);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_LINALG_H_
