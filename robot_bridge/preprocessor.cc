#include "robot_bridge/preprocessor.h"

#include <cmath>
#include <cstdint>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace {

// Kernel size covering +/- 4 sigma (OpenCV's own choice for floating-point images), odd.
cv::Size KernelFor(double sigma) {
  const int half = static_cast<int>(std::ceil(4.0 * sigma));
  return cv::Size(2 * half + 1, 2 * half + 1);
}

void Blur(cv::Mat* img, double sigma) {
  if (sigma <= 0.0) return;
  cv::GaussianBlur(*img, *img, KernelFor(sigma), sigma, sigma, cv::BORDER_REPLICATE);
}

// Redness of every pixel at full resolution: (2R - G - B) / 3 * scale, CV_64F.
cv::Mat RednessFull(const cv::Mat& bgr, double scale) {
  cv::Mat out(bgr.rows, bgr.cols, CV_64F);
  const double k = scale / 3.0;
  for (int y = 0; y < bgr.rows; ++y) {
    const uint8_t* p = bgr.ptr<uint8_t>(y);
    double* q = out.ptr<double>(y);
    for (int x = 0; x < bgr.cols; ++x, p += 3) {
      q[x] = k * (2.0 * p[2] - p[1] - p[0]);
    }
  }
  return out;
}

// Area down-sampling of the redness when the frame is an integer multiple of the feature size:
// integer block sums of (2R - G - B), exact, and a single pass over the frame (the hot path).
cv::Mat RednessBlocks(const cv::Mat& bgr, int rows, int cols, double scale) {
  const int bh = bgr.rows / rows, bw = bgr.cols / cols;
  cv::Mat out(rows, cols, CV_64F);
  std::vector<int64_t> acc(cols);
  const double k = scale / (3.0 * bh * bw);
  for (int r = 0; r < rows; ++r) {
    std::fill(acc.begin(), acc.end(), 0);
    for (int y = r * bh; y < (r + 1) * bh; ++y) {
      const uint8_t* p = bgr.ptr<uint8_t>(y);
      for (int c = 0; c < cols; ++c) {
        int32_t s = 0;  // bw <= 4096 pixels of at most 510 each: fits
        for (int x = 0; x < bw; ++x, p += 3) s += 2 * p[2] - p[1] - p[0];
        acc[c] += s;
      }
    }
    double* q = out.ptr<double>(r);
    for (int c = 0; c < cols; ++c) q[c] = k * static_cast<double>(acc[c]);
  }
  return out;
}

}  // namespace

absl::Status PreprocessorOptions::Validate() const {
  if (rows < 1 || rows > 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("PreprocessorOptions.rows is ", rows, "; it must be in [1, 4096]"));
  }
  if (cols < 1 || cols > 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("PreprocessorOptions.cols is ", cols, "; it must be in [1, 4096]"));
  }
  if (!std::isfinite(blur_sigma_fraction) || blur_sigma_fraction < 0.0 ||
      blur_sigma_fraction > 1.0) {
    return absl::InvalidArgumentError(absl::StrCat("PreprocessorOptions.blur_sigma_fraction is ",
                                                   blur_sigma_fraction,
                                                   "; it must be in [0, 1]"));
  }
  if (!std::isfinite(intensity_scale) || !(intensity_scale > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("PreprocessorOptions.intensity_scale is ",
                                                   intensity_scale,
                                                   "; it must be finite and > 0"));
  }
  return absl::OkStatus();
}

int PreprocessorOptions::feature_dim() const {
  return rows * cols * (include_difference ? 2 : 1) + (include_torque ? 1 : 0);
}

absl::StatusOr<Preprocessor> Preprocessor::Create(const PreprocessorOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  return Preprocessor(options);
}

absl::StatusOr<cv::Mat> Preprocessor::FeatureImage(const cv::Mat& bgr) const {
  const PreprocessorOptions& o = options_;
  if (bgr.empty()) return absl::InvalidArgumentError("frame is empty");
  if (bgr.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "frame has OpenCV type ", bgr.type(), "; expected 8-bit BGR (CV_8UC3 = ", CV_8UC3, ")"));
  }
  if (bgr.rows < o.rows || bgr.cols < o.cols) {
    return absl::InvalidArgumentError(absl::StrCat("frame is ", bgr.cols, "x", bgr.rows,
                                                   "; it must be at least the feature size ",
                                                   o.cols, "x", o.rows));
  }
  cv::Mat small;
  if (o.blur_order == BlurOrder::kBeforeDownsample) {
    cv::Mat full = RednessFull(bgr, o.intensity_scale);
    Blur(&full, o.blur_sigma_fraction * bgr.cols);
    cv::resize(full, small, cv::Size(o.cols, o.rows), 0, 0, cv::INTER_AREA);
    return small;
  }
  if (bgr.rows % o.rows == 0 && bgr.cols % o.cols == 0) {
    small = RednessBlocks(bgr, o.rows, o.cols, o.intensity_scale);
  } else {
    // General ratio: OpenCV's area interpolation on the (linear) redness at full resolution.
    cv::resize(RednessFull(bgr, o.intensity_scale), small, cv::Size(o.cols, o.rows), 0, 0,
               cv::INTER_AREA);
  }
  Blur(&small, o.blur_sigma_fraction * o.cols);
  return small;
}

absl::Status Preprocessor::Process(const cv::Mat& bgr, double tau_prev, Eigen::VectorXd* out) {
  absl::StatusOr<cv::Mat> img = FeatureImage(bgr);
  if (!img.ok()) return img.status();
  const PreprocessorOptions& o = options_;
  const int n = o.rows * o.cols;
  out->resize(o.feature_dim());
  for (int r = 0; r < o.rows; ++r) {
    const double* cur = img->ptr<double>(r);
    const double* prev = has_previous_ ? previous_.ptr<double>(r) : cur;
    for (int c = 0; c < o.cols; ++c) {
      const int i = r * o.cols + c;
      (*out)(i) = cur[c];
      if (o.include_difference) (*out)(n + i) = cur[c] - prev[c];
    }
  }
  if (o.include_torque) (*out)(o.feature_dim() - 1) = tau_prev;
  previous_ = *std::move(img);
  has_previous_ = true;
  return absl::OkStatus();
}

}  // namespace reps
