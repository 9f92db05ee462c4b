// The vision state of Sec. 3.8 / Fig. 7: a BGR camera frame becomes a small single-channel
// feature image, and a control step's observation is
//   [feature image (rows*cols, row-major), feature image - the one at the previous control
//    step (rows*cols), previously applied torque]  -> 15*20 + 15*20 + 1 = 601 numbers.
// Feature image: area down-sampling to rows x cols, channel = red - mean brightness per pixel,
// (2R - G - B) / 3 * intensity_scale (a grey or white background is 0, the red rod positive),
// then a Gaussian blur with sigma = blur_sigma_fraction * image width, replicated borders.
// The blur runs after down-sampling by default (sigma = 0.06 * 20 = 1.2 feature pixels), as the
// paper's text orders it; kBeforeDownsample (sigma = 0.06 * frame width at full resolution) is
// the slow reference and gives nearly the same image (a test checks), because area averaging and
// Gaussian blurring commute up to the kernel's discretisation.
// Not thread-safe: Process() keeps the previous control step's image. FeatureImage() is const.
#ifndef REPS_ROBOT_BRIDGE_PREPROCESSOR_H_
#define REPS_ROBOT_BRIDGE_PREPROCESSOR_H_

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace reps {

enum class BlurOrder { kAfterDownsample, kBeforeDownsample };

struct PreprocessorOptions {
  int rows = 15;                      // feature image height
  int cols = 20;                      // feature image width
  double blur_sigma_fraction = 0.06;  // Gaussian sigma / image width; 0 disables the blur
  BlurOrder blur_order = BlurOrder::kAfterDownsample;
  double intensity_scale = 1.0 / 255.0;  // feature units per 8-bit intensity level
  bool include_difference = true;        // the difference image (velocity information)
  bool include_torque = true;            // the previously applied torque, last element

  // rows, cols in [1, 4096]; blur_sigma_fraction finite in [0, 1]; intensity_scale finite > 0.
  absl::Status Validate() const;
  // rows*cols*(1 + include_difference) + include_torque; 601 by default.
  int feature_dim() const;
};

class Preprocessor {
 public:
  static absl::StatusOr<Preprocessor> Create(const PreprocessorOptions& options);

  // The rows x cols CV_64F feature image of one frame. The frame must be non-empty 8-bit BGR
  // (CV_8UC3) and at least rows x cols pixels.
  absl::StatusOr<cv::Mat> FeatureImage(const cv::Mat& bgr) const;

  // A control step's observation (feature_dim() values) into *out. The difference image is
  // zero on the first call after Reset() (the roll-out starts at rest). On error *out and the
  // remembered image are unchanged.
  absl::Status Process(const cv::Mat& bgr, double tau_prev, Eigen::VectorXd* out);

  // Forgets the previous control step's image (start of a roll-out).
  void Reset() { has_previous_ = false; }

  int feature_dim() const { return options_.feature_dim(); }
  const PreprocessorOptions& options() const { return options_; }

 private:
  explicit Preprocessor(const PreprocessorOptions& options) : options_(options) {}

  PreprocessorOptions options_;
  cv::Mat previous_;  // CV_64F rows x cols
  bool has_previous_ = false;
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_PREPROCESSOR_H_
