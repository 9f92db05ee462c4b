// A line plot written to PNG: several series, each a line through (x, y) points with an
// optional +-band (shaded or as error bars), axes with ticks and numbers, axis labels, a title
// and a legend placed where it covers the least data. Used for the learning curves (mean with
// twice the standard error, as the paper's Figures 2, 4, 5). Not thread-safe while adding
// series; Render() is const.
#ifndef REPS_CLIENT_PLOT_LINE_PLOT_H_
#define REPS_CLIENT_PLOT_LINE_PLOT_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/plot/axes.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {

struct Series {
  std::string label;  // legend text (UTF-8, drawn as AsciiText spells it); empty: no entry
  std::vector<double> x;
  std::vector<double> y;            // one per x
  std::vector<double> band;         // half-width of the band around y (>= 0); empty: none
  std::optional<cv::Scalar> color;  // BGR; unset: the palette colour of the series' index
  bool markers = true;              // a dot at every point (drawn when <= 100 points)
};

enum class BandStyle { kShaded, kErrorBars };
enum class LegendPlacement { kAuto, kUpperLeft, kUpperRight, kLowerLeft, kLowerRight, kNone };

struct LinePlotOptions {
  int width = 900;
  int height = 600;
  std::string title;
  AxisSpec x;
  AxisSpec y;
  BandStyle band_style = BandStyle::kShaded;
  // kAuto: of the four corners and the middles of the left and right edges, the place that
  // covers least data (ties: lower right, the corners first).
  LegendPlacement legend = LegendPlacement::kAuto;
  int line_thickness = 2;                           // 1..10 pixels
  FigureStyle style;

  absl::Status Validate() const;
};

// Where things were drawn (for tests and callers that annotate).
struct LinePlotLayout {
  cv::Rect area;                         // the plot area inside the frame
  cv::Rect legend;                       // empty when there is no legend
  std::vector<cv::Point> legend_swatch;  // per series: centre of its legend line (or -1, -1)
};

class LinePlot {
 public:
  explicit LinePlot(LinePlotOptions options) : options_(std::move(options)) {}

  // InvalidArgument naming the series (index and label) for no points, sizes that differ,
  // NaN/Inf, or a negative band.
  absl::Status AddSeries(Series series);
  int num_series() const { return static_cast<int>(series_.size()); }

  // The figure (CV_8UC3, width x height). InvalidArgument for invalid options or no series.
  absl::StatusOr<cv::Mat> Render(LinePlotLayout* layout = nullptr) const;
  // Render() then WritePng (canvas.h).
  absl::Status WritePng(const std::string& path) const;

 private:
  LinePlotOptions options_;
  std::vector<Series> series_;
};

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_LINE_PLOT_H_
