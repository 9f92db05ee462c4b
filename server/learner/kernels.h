// Exact kernels (paper Sec. 2.2, 2.7, 3.4): the Gaussian (ARD) kernel on transformed inputs,
// k(x, y) = variance * exp(-|x~ - y~|^2 / 2), with periodic dims mapped to (cos, sin) and every
// dim divided by its bandwidth. For a periodic dim this is exp(-2 sin^2((x - y)/2) / sigma^2),
// the periodic kernel of Sec. 2.7, so the exact path and the random Fourier features of
// client/runtime/feature_map.h approximate the same kernel. Products k_s k_a are Hadamard
// products of Gram matrices. Linear and indicator kernels exist for the Eq. 13 special case.
#ifndef REPS_SERVER_LEARNER_KERNELS_H_
#define REPS_SERVER_LEARNER_KERNELS_H_

#include <vector>

#include "Eigen/Core"

namespace reps {

struct KernelSpec {
  std::vector<bool> periodic;      // per input dim
  std::vector<double> bandwidths;  // per input dim, > 0
  double variance = 1.0;           // signal variance (amplitude), > 0
};

// Transformed, bandwidth-scaled inputs: rows are samples (n x input dims -> n x transformed).
Eigen::MatrixXd ScaledInputs(const KernelSpec& spec, const Eigen::Ref<const Eigen::MatrixXd>& x);

// k(x, y) for one pair, written out directly (the slow reference).
double GaussianKernel(const KernelSpec& spec, const Eigen::Ref<const Eigen::VectorXd>& x,
                      const Eigen::Ref<const Eigen::VectorXd>& y);

// Gram matrix K_ij = k(x_i, y_j) for rows x_i of x and y_j of y.
Eigen::MatrixXd GaussianGram(const KernelSpec& spec, const Eigen::Ref<const Eigen::MatrixXd>& x,
                             const Eigen::Ref<const Eigen::MatrixXd>& y);

// K_ij = x_i^T y_j.
Eigen::MatrixXd LinearGram(const Eigen::Ref<const Eigen::MatrixXd>& x,
                           const Eigen::Ref<const Eigen::MatrixXd>& y);
// K_ij = 1 if rows x_i and y_j are equal, else 0.
Eigen::MatrixXd IndicatorGram(const Eigen::Ref<const Eigen::MatrixXd>& x,
                              const Eigen::Ref<const Eigen::MatrixXd>& y);

// Median heuristic for one bandwidth group: the median pairwise distance between the rows of x
// (a deterministic subsample) over the group's dims, periodic dims measured on (cos, sin). When
// that median is 0 (most pairs equal: a discrete dim), the median over the pairs that differ;
// 1 for constant data. (Before 2026-12-25 every median of 1e-12 or less gave 1: a 0/1000 flag
// got the scale 1, and a dim whose spread is below 1e-12 in its unit was ignored.)
double MedianBandwidth(const Eigen::Ref<const Eigen::MatrixXd>& x, const std::vector<int>& dims,
                       const std::vector<bool>& periodic);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_KERNELS_H_
