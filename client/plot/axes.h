// Cartesian axes for the plots in client/plot: axis specifications (label, fixed or automatic
// limits, automatic "nice" ticks or custom ticks with labels), the layout that places the plot
// area inside a figure with room for tick numbers, axis labels, the title and a right-hand
// panel (legend or colour bar), the data-to-pixel map, and drawing of grid, frame, ticks,
// numbers and labels. Immutable after Create(); thread-safe on distinct images.
#ifndef REPS_CLIENT_PLOT_AXES_H_
#define REPS_CLIENT_PLOT_AXES_H_

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/plot/canvas.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {

struct AxisSpec {
  std::string label;          // UTF-8, drawn as plot::AsciiText spells it
  std::optional<double> min;  // fixed limits; unset: from the data, padded
  std::optional<double> max;
  std::vector<double> ticks;             // custom tick positions; empty: automatic
  std::vector<std::string> tick_labels;  // labels of the custom ticks; empty: numbers
  bool integer_ticks = false;  // automatic ticks at integers only (iterations, counts)

  // Finite limits with min < max when both are set, finite ticks, and tick_labels empty or one
  // per tick; the message names `field`.
  absl::Status Validate(const std::string& field) const;
};

// Tick positions at a "nice" step (1, 2, 2.5 or 5 times a power of ten) inside [lo, hi],
// about `target` of them (at least two when lo < hi). With `integers`, only integer steps (so
// integer ticks): at least 1, never 2.5.
std::vector<double> NiceTicks(double lo, double hi, int target, bool integers = false);
// Numbers with the fewest decimals (at most 6) that keep distinct ticks distinct; no "-0".
std::vector<std::string> FormatTicks(const std::vector<double>& ticks);
// The limits of an axis: the spec's fixed ones where set, else the data range widened by
// `pad` times its width on each side; an empty or degenerate range is widened to a unit one.
std::pair<double, double> AxisLimits(const AxisSpec& spec, double data_lo, double data_hi,
                                     double pad);

struct FigureStyle {
  cv::Scalar background = cv::Scalar(255, 255, 255);
  cv::Scalar foreground = cv::Scalar(0, 0, 0);  // frame, ticks, text
  cv::Scalar grid = cv::Scalar(225, 225, 225);
  double font_scale = 1.0;  // multiplies every text size
};

class Axes {
 public:
  // Lays out a width x height figure with `right_panel` pixels reserved right of the plot
  // area, for the given axes and data limits. InvalidArgument for a bad spec, non-finite or
  // empty limits, or a figure too small to leave a plot area of 50 x 50 pixels.
  static absl::StatusOr<Axes> Create(int width, int height, int right_panel,
                                     const std::string& title, const AxisSpec& x,
                                     std::pair<double, double> x_limits, const AxisSpec& y,
                                     std::pair<double, double> y_limits,
                                     const FigureStyle& style = {});

  // Data coordinates to pixel coordinates (sub-pixel; y grows downwards in the image).
  cv::Point2d ToPixel(double x, double y) const;
  // Whether a data point lies within the limits.
  bool Contains(double x, double y) const;
  const cv::Rect& area() const { return area_; }
  double x_min() const { return x_lim_.first; }
  double x_max() const { return x_lim_.second; }
  double y_min() const { return y_lim_.first; }
  double y_max() const { return y_lim_.second; }
  const std::vector<double>& x_ticks() const { return x_ticks_; }
  const std::vector<double>& y_ticks() const { return y_ticks_; }
  const FigureStyle& style() const { return style_; }

  // A new figure image filled with the background colour.
  cv::Mat NewImage() const;
  // Grid lines at the ticks (draw before the data).
  void DrawGrid(cv::Mat& image) const;
  // Frame, ticks, tick numbers, axis labels and title (draw after the data, before any legend
  // or colour bar outside the area). First repaints every margin with the background, so data
  // drawn past the area is cut at the frame.
  void DrawFrame(cv::Mat& image) const;

  TextStyle TickStyle() const;
  TextStyle LabelStyle() const;
  TextStyle TitleStyle() const;

 private:
  Axes() = default;

  int width_ = 0, height_ = 0;
  cv::Rect area_;
  std::string title_;
  std::string x_label_, y_label_;
  std::pair<double, double> x_lim_, y_lim_;
  std::vector<double> x_ticks_, y_ticks_;
  std::vector<std::string> x_tick_labels_, y_tick_labels_;
  FigureStyle style_;
};

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_AXES_H_
