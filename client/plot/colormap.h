// Colours for the plots in client/plot: a palette of distinct series colours, continuous colour
// maps (viridis for magnitudes, a blue-white-red diverging map for signed values such as a
// torque), and the colour bar that explains a map. Stateless and thread-safe.
#ifndef REPS_CLIENT_PLOT_COLORMAP_H_
#define REPS_CLIENT_PLOT_COLORMAP_H_

#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/plot/axes.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {

enum class ColorMap {
  kViridis,    // dark blue to yellow, perceptually ordered (OpenCV's COLORMAP_VIRIDIS)
  kDiverging,  // blue (low) through light grey (middle) to red (high)
};

// The index-th colour of a ten-colour categorical palette (blue, orange, green, red, purple,
// brown, pink, grey, olive, cyan), cycling; BGR.
cv::Scalar SeriesColor(int index);
// The colour of `t` in [0, 1] (clamped) under `map`; NaN gives mid grey. BGR.
cv::Scalar MapColor(ColorMap map, double t);

struct ColorBarSpec {
  std::string label;
  double min = 0.0;  // value at the bottom of the bar
  double max = 1.0;  // value at the top, > min
  ColorMap map = ColorMap::kViridis;

  absl::Status Validate() const;  // finite limits with min < max
};

// The bar of a plot whose coloured values span [data_min, data_max]: the given limits where set,
// the data's otherwise, widened by 0.5 on each side when they coincide (constant data), then
// validated.
absl::StatusOr<ColorBarSpec> MakeColorBar(std::string label, ColorMap map,
                                          std::optional<double> min, std::optional<double> max,
                                          double data_min, double data_max);

// Width in pixels of the right-hand panel a colour bar with its numbers and label needs.
int ColorBarPanelWidth(const ColorBarSpec& spec, const FigureStyle& style);
// Draws the bar in the panel that starts at x = `panel_left`, spanning the rows of `rows`
// (normally the plot area's), with ticks, numbers and the rotated label.
void DrawColorBar(cv::Mat& image, int panel_left, const cv::Rect& rows, const ColorBarSpec& spec,
                  const FigureStyle& style);

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_COLORMAP_H_
