// Helpers for the client/plot tests: pixel comparisons and a scratch directory for PNGs.
#ifndef REPS_TESTS_CLIENT_PLOT_TEST_UTIL_H_
#define REPS_TESTS_CLIENT_PLOT_TEST_UTIL_H_

#include <cmath>
#include <cstdlib>
#include <string>

#include "gtest/gtest.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {
namespace testing_plot {

// Largest per-channel difference between a pixel and a colour.
inline double ColorDistance(const cv::Mat& image, cv::Point p, const cv::Scalar& c) {
  const cv::Vec3b v = image.at<cv::Vec3b>(p);
  double d = 0;
  for (int k = 0; k < 3; ++k) d = std::max(d, std::fabs(v[k] - c[k]));
  return d;
}

// Number of pixels that differ from `background`.
inline int InkPixels(const cv::Mat& image,
                     const cv::Scalar& background = cv::Scalar(255, 255, 255)) {
  int n = 0;
  for (int r = 0; r < image.rows; ++r) {
    for (int c = 0; c < image.cols; ++c) n += ColorDistance(image, {c, r}, background) > 0;
  }
  return n;
}

// Where PNGs of the tests go: $REPS_PLOT_TEST_DIR when set (to look at them), else the
// GoogleTest temporary directory.
inline std::string OutputPath(const std::string& name) {
  const char* dir = std::getenv("REPS_PLOT_TEST_DIR");
  std::string d = dir != nullptr ? dir : ::testing::TempDir();
  if (!d.empty() && d.back() != '/') d += '/';
  return d + name;
}

}  // namespace testing_plot
}  // namespace plot
}  // namespace reps

#endif  // REPS_TESTS_CLIENT_PLOT_TEST_UTIL_H_
