#include "server/learner/linalg.h"

#include <algorithm>
#include <cmath>

#include "Eigen/Cholesky"
#include "Eigen/Eigenvalues"

namespace reps {

Eigen::MatrixXd PivotedCholesky(const Eigen::MatrixXd& gram, double rel_tol, int max_rank,
                                std::vector<int>* pivots) {
  const Eigen::Index m = gram.rows();
  const Eigen::Index limit = max_rank > 0 ? std::min<Eigen::Index>(max_rank, m) : m;
  Eigen::VectorXd residual = gram.diagonal();
  const double scale = m > 0 ? residual.maxCoeff() : 0.0;
  Eigen::MatrixXd f(m, std::min<Eigen::Index>(limit, 64));
  Eigen::Index k = 0;
  if (pivots != nullptr) pivots->clear();
  while (k < limit && scale > 0.0) {
    Eigen::Index p;
    const double d = residual.maxCoeff(&p);
    if (!(d > rel_tol * scale)) break;
    if (k == f.cols()) f.conservativeResize(Eigen::NoChange, std::min<Eigen::Index>(limit, 2 * k));
    // Column k of F: (G(:, p) - F(:, :k) F(p, :k)^T) / sqrt(d).
    Eigen::VectorXd col = gram.col(p);
    if (k > 0) col.noalias() -= f.leftCols(k) * f.row(p).head(k).transpose();
    col /= std::sqrt(d);
    f.col(k) = col;
    residual -= col.cwiseAbs2();
    residual(p) = 0.0;  // exactly explained; guards against round-off re-selecting it
    if (pivots != nullptr) pivots->push_back(static_cast<int>(p));
    ++k;
  }
  f.conservativeResize(Eigen::NoChange, k);
  return f;
}

RangeEigen RangeEigenDecomposition(const Eigen::MatrixXd& gram, double rel_tol, int max_keep) {
  // G ~ F F^T. With F = Q R (thin), the nonzero eigenpairs of G are those of R R^T lifted by
  // Q; equivalently, from F^T F = U S U^T: eigenvectors F U S^{-1/2}, eigenvalues S.
  // The factor must be accurate well below the eigenvalue threshold, whatever the threshold.
  const Eigen::MatrixXd f = PivotedCholesky(gram, std::min(rel_tol, 1e-10) * 1e-2);
  RangeEigen out;
  if (f.cols() == 0) {
    out.vectors.resize(gram.rows(), 0);
    return out;
  }
  const Eigen::MatrixXd small = GramOfColumns(f);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(small);
  const Eigen::VectorXd& lambda = es.eigenvalues();  // ascending
  const double lambda_max = lambda(lambda.size() - 1);
  int keep = 0;
  for (Eigen::Index j = lambda.size() - 1; j >= 0; --j) {
    if (lambda(j) > rel_tol * lambda_max && lambda(j) > 0.0) ++keep;
  }
  if (max_keep > 0) keep = std::min(keep, max_keep);
  out.eigenvalues.resize(keep);
  Eigen::MatrixXd u(f.cols(), keep);
  for (int j = 0; j < keep; ++j) {
    const Eigen::Index src = lambda.size() - 1 - j;
    out.eigenvalues(j) = lambda(src);
    u.col(j) = es.eigenvectors().col(src) / std::sqrt(lambda(src));
  }
  out.vectors.noalias() = f * u;
  return out;
}

Eigen::MatrixXd GramOfColumns(const Eigen::MatrixXd& x) {
  // Symmetric rank update: half the flops of the full product.
  Eigen::MatrixXd g = Eigen::MatrixXd::Zero(x.cols(), x.cols());
  g.selfadjointView<Eigen::Lower>().rankUpdate(x.transpose());
  g.triangularView<Eigen::StrictlyUpper>() = g.transpose();
  return g;
}

Eigen::MatrixXd WeightedGramOfColumns(const Eigen::MatrixXd& x, const Eigen::VectorXd& w,
                                      Eigen::MatrixXd* scratch) {
  Eigen::MatrixXd local;
  Eigen::MatrixXd& xw = scratch != nullptr ? *scratch : local;
  xw.resize(x.rows(), x.cols());  // keeps the buffer when the shape is unchanged
  const Eigen::VectorXd sw = w.cwiseSqrt();
  for (Eigen::Index j = 0; j < x.cols(); ++j) xw.col(j) = x.col(j).cwiseProduct(sw);
  return GramOfColumns(xw);
}

}  // namespace reps
