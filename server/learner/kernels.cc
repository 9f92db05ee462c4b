#include "server/learner/kernels.h"

#include <algorithm>
#include <cmath>

#include "client/runtime/feature_map.h"

namespace reps {

Eigen::MatrixXd ScaledInputs(const KernelSpec& spec, const Eigen::Ref<const Eigen::MatrixXd>& x) {
  Eigen::MatrixXd u(x.rows(), TransformedDim(spec.periodic));
  int j = 0;
  for (std::size_t d = 0; d < spec.periodic.size(); ++d) {
    const double inv = 1.0 / spec.bandwidths[d];
    if (spec.periodic[d]) {
      u.col(j++) = x.col(d).array().cos() * inv;
      u.col(j++) = x.col(d).array().sin() * inv;
    } else {
      u.col(j++) = x.col(d) * inv;
    }
  }
  return u;
}

double GaussianKernel(const KernelSpec& spec, const Eigen::Ref<const Eigen::VectorXd>& x,
                      const Eigen::Ref<const Eigen::VectorXd>& y) {
  double d2 = 0.0;
  for (std::size_t d = 0; d < spec.periodic.size(); ++d) {
    if (spec.periodic[d]) {
      // |(cos x, sin x) - (cos y, sin y)|^2 = 4 sin^2((x - y) / 2).
      const double s = std::sin(0.5 * (x(d) - y(d))) / spec.bandwidths[d];
      d2 += 4.0 * s * s;
    } else {
      const double z = (x(d) - y(d)) / spec.bandwidths[d];
      d2 += z * z;
    }
  }
  return spec.variance * std::exp(-0.5 * d2);
}

Eigen::MatrixXd GaussianGram(const KernelSpec& spec, const Eigen::Ref<const Eigen::MatrixXd>& x,
                             const Eigen::Ref<const Eigen::MatrixXd>& y) {
  const Eigen::MatrixXd ux = ScaledInputs(spec, x);
  const Eigen::MatrixXd uy = ScaledInputs(spec, y);
  Eigen::MatrixXd k = -2.0 * (ux * uy.transpose());
  k.colwise() += ux.rowwise().squaredNorm();
  k.rowwise() += uy.rowwise().squaredNorm().transpose();
  return spec.variance * (-0.5 * k.array().max(0.0)).exp().matrix();
}

Eigen::MatrixXd LinearGram(const Eigen::Ref<const Eigen::MatrixXd>& x,
                           const Eigen::Ref<const Eigen::MatrixXd>& y) {
  return x * y.transpose();
}

Eigen::MatrixXd IndicatorGram(const Eigen::Ref<const Eigen::MatrixXd>& x,
                              const Eigen::Ref<const Eigen::MatrixXd>& y) {
  Eigen::MatrixXd k(x.rows(), y.rows());
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    for (Eigen::Index j = 0; j < y.rows(); ++j) k(i, j) = (x.row(i) == y.row(j)) ? 1.0 : 0.0;
  }
  return k;
}

double MedianBandwidth(const Eigen::Ref<const Eigen::MatrixXd>& x, const std::vector<int>& dims,
                       const std::vector<bool>& periodic) {
  const Eigen::Index n = x.rows();
  if (n < 2 || dims.empty()) return 1.0;
  // Deterministic subsample of at most 200 rows, evenly spaced.
  const Eigen::Index take = std::min<Eigen::Index>(n, 200);
  std::vector<Eigen::Index> rows(take);
  for (Eigen::Index i = 0; i < take; ++i) rows[i] = (i * n) / take;
  std::vector<double> d2s;
  d2s.reserve(take * (take - 1) / 2);
  for (Eigen::Index a = 0; a < take; ++a) {
    for (Eigen::Index b = a + 1; b < take; ++b) {
      double d2 = 0.0;
      for (int d : dims) {
        const double xa = x(rows[a], d), xb = x(rows[b], d);
        if (periodic[d]) {
          const double s = std::sin(0.5 * (xa - xb));
          d2 += 4.0 * s * s;
        } else {
          d2 += (xa - xb) * (xa - xb);
        }
      }
      d2s.push_back(d2);
    }
  }
  const auto median_distance = [](std::vector<double>& squared) {
    std::nth_element(squared.begin(), squared.begin() + squared.size() / 2, squared.end());
    return std::sqrt(squared[squared.size() / 2]);
  };
  double bw = median_distance(d2s);
  if (bw == 0.0) {
    // Most pairs equal (a discrete dim, or actions mostly at one bound): the median of the pairs
    // that differ, so a 0/1000 flag gets about 1000 rather than 1. Only constant data falls
    // back to 1 (any bandwidth is as good there).
    d2s.erase(std::remove(d2s.begin(), d2s.end(), 0.0), d2s.end());
    if (!d2s.empty()) bw = median_distance(d2s);
  }
  return (bw > 0.0 && std::isfinite(bw)) ? bw : 1.0;
}

}  // namespace reps
