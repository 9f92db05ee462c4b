// A scatter / line plot whose colour encodes a third value, with a colour bar, written to PNG:
// e.g. phase-space trajectories (theta, theta') coloured by the applied torque (the paper's
// Fig. 8a). Each group of points can be joined in order by line segments, each segment in the
// colour of its first point, and broken where x jumps by more than break_jump or y by more than
// y_break_jump (wrapped angles).
// Not thread-safe while adding points; Render() is const.
#ifndef REPS_CLIENT_PLOT_SCATTER_PLOT_H_
#define REPS_CLIENT_PLOT_SCATTER_PLOT_H_

#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/plot/axes.h"
#include "client/plot/colormap.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {

struct ColoredPoints {
  std::vector<double> x;
  std::vector<double> y;
  std::vector<double> value;   // one per point: mapped to colour
  bool connect = true;         // join consecutive points
  double marker_radius = 2.5;  // 0: no markers (then connect should be true)
  int thickness = 2;
  double break_jump = std::numeric_limits<double>::infinity();    // in x
  double y_break_jump = std::numeric_limits<double>::infinity();  // in y
};

struct ScatterPlotOptions {
  int width = 900;
  int height = 650;
  std::string title;
  AxisSpec x;
  AxisSpec y;
  std::string colorbar_label;
  ColorMap colormap = ColorMap::kDiverging;
  std::optional<double> value_min;  // colour limits; unset: the data's minimum / maximum
  std::optional<double> value_max;
  FigureStyle style;

  absl::Status Validate() const;
};

class ScatterPlot {
 public:
  explicit ScatterPlot(ScatterPlotOptions options) : options_(std::move(options)) {}

  // InvalidArgument naming the group and the point for no points, sizes that differ, NaN/Inf,
  // a negative marker radius or a thickness outside 1..10.
  absl::Status AddPoints(ColoredPoints points);

  // InvalidArgument when there are no points or the options are invalid.
  absl::StatusOr<cv::Mat> Render(cv::Rect* area = nullptr) const;
  absl::Status WritePng(const std::string& path) const;

 private:
  ScatterPlotOptions options_;
  std::vector<ColoredPoints> groups_;
};

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_SCATTER_PLOT_H_
