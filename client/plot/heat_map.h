// A heat map written to PNG: values on a regular grid over a rectangle of the plane, coloured
// through a colour map with a colour bar, with optional paths drawn on top (the paper's Fig. 3:
// the policy mean over (theta, theta') with trajectories superimposed). Paths are polylines in
// data coordinates; a path is broken where it jumps by more than break_jump in x (an angle
// wrapping from 3pi/2 to -pi/2) and is cut at the frame. Not thread-safe while adding paths;
// Render() is const.
#ifndef REPS_CLIENT_PLOT_HEAT_MAP_H_
#define REPS_CLIENT_PLOT_HEAT_MAP_H_

#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/plot/axes.h"
#include "client/plot/colormap.h"
#include "opencv2/core.hpp"

namespace reps {
namespace plot {

struct Path {
  std::vector<double> x;
  std::vector<double> y;  // one per x
  cv::Scalar color = cv::Scalar(0, 0, 0);
  int thickness = 2;
  // Consecutive points further apart than this in x are not joined (a wrapped angle).
  double break_jump = std::numeric_limits<double>::infinity();
  bool mark_start = true;  // a ring at the first point
};

struct HeatMapOptions {
  int width = 900;
  int height = 650;
  std::string title;
  AxisSpec x;  // limits default to the grid's rectangle
  AxisSpec y;
  std::string colorbar_label;
  ColorMap colormap = ColorMap::kDiverging;
  std::optional<double> value_min;  // colour limits; unset: the grid's minimum / maximum
  std::optional<double> value_max;
  FigureStyle style;

  absl::Status Validate() const;
};

class HeatMap {
 public:
  explicit HeatMap(HeatMapOptions options) : options_(std::move(options)) {}

  // values(i, j): the value of the cell in row i (y increasing with i, row 0 at y_min) and
  // column j (x increasing with j); the grid covers [x_min, x_max] x [y_min, y_max].
  // InvalidArgument for an empty grid, NaN/Inf values or limits that are not increasing.
  absl::Status SetValues(const Eigen::MatrixXd& values, double x_min, double x_max, double y_min,
                         double y_max);
  // InvalidArgument for an empty path, x/y sizes that differ, or non-finite points.
  absl::Status AddPath(Path path);

  // InvalidArgument when no grid was set or the options are invalid.
  absl::StatusOr<cv::Mat> Render(cv::Rect* area = nullptr) const;
  absl::Status WritePng(const std::string& path) const;

 private:
  HeatMapOptions options_;
  Eigen::MatrixXd values_;
  double x_min_ = 0, x_max_ = 1, y_min_ = 0, y_max_ = 1;
  std::vector<Path> paths_;
};

// Draws `path` on `image` through `axes`, breaking it at jumps (shared with scatter_plot).
void DrawPath(cv::Mat& image, const Axes& axes, const Path& path);
// InvalidArgument unless x and y are non-empty, of equal size and finite; names `field`.
absl::Status ValidatePoints(const std::vector<double>& x, const std::vector<double>& y,
                            const std::string& field);

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_HEAT_MAP_H_
