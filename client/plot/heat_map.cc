#include "client/plot/heat_map.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/plot/canvas.h"

namespace reps {
namespace plot {

absl::Status ValidatePoints(const std::vector<double>& x, const std::vector<double>& y,
                            const std::string& field) {
  if (x.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": no points"));
  if (x.size() != y.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": y has ", y.size(), " values but x has ", x.size()));
  }
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": point ", i, " (", x[i], ", ", y[i], ") must be finite"));
    }
  }
  return absl::OkStatus();
}

void DrawPath(cv::Mat& image, const Axes& axes, const Path& path) {
  std::vector<cv::Point2d> piece;
  for (size_t i = 0; i < path.x.size(); ++i) {
    if (i > 0 && std::fabs(path.x[i] - path.x[i - 1]) > path.break_jump) {
      DrawPolyline(image, piece, path.color, path.thickness);
      piece.clear();
    }
    piece.push_back(axes.ToPixel(path.x[i], path.y[i]));
  }
  DrawPolyline(image, piece, path.color, path.thickness);
  if (path.mark_start) {
    const cv::Point2d p = axes.ToPixel(path.x[0], path.y[0]);
    DrawDisc(image, p, path.thickness + 3.5, path.color);
    DrawDisc(image, p, path.thickness + 1.0, cv::Scalar(255, 255, 255));
  }
}

absl::Status HeatMapOptions::Validate() const {
  if (absl::Status s = ValidateFigureSize(width, height, "heat map"); !s.ok()) return s;
  if (absl::Status s = x.Validate("x axis"); !s.ok()) return s;
  if (absl::Status s = y.Validate("y axis"); !s.ok()) return s;
  if ((value_min && !std::isfinite(*value_min)) || (value_max && !std::isfinite(*value_max)) ||
      (value_min && value_max && !(*value_min < *value_max))) {
    return absl::InvalidArgumentError(
        absl::StrCat("heat map value_min/value_max must be finite with min < max, got ",
                     value_min ? *value_min : 0.0, " and ", value_max ? *value_max : 0.0));
  }
  return absl::OkStatus();
}

absl::Status HeatMap::SetValues(const Eigen::MatrixXd& values, double x_min, double x_max,
                                double y_min, double y_max) {
  if (values.size() == 0) return absl::InvalidArgumentError("heat map values: empty grid");
  for (Eigen::Index i = 0; i < values.rows(); ++i) {
    for (Eigen::Index j = 0; j < values.cols(); ++j) {
      if (!std::isfinite(values(i, j))) {
        return absl::InvalidArgumentError(
            absl::StrCat("heat map values(", i, ", ", j, ") must be finite, got ", values(i, j)));
      }
    }
  }
  if (!(std::isfinite(x_min) && std::isfinite(x_max) && x_min < x_max && std::isfinite(y_min) &&
        std::isfinite(y_max) && y_min < y_max)) {
    return absl::InvalidArgumentError(absl::StrCat("heat map rectangle [", x_min, ", ", x_max,
                                                   "] x [", y_min, ", ", y_max,
                                                   "] must be finite and increasing"));
  }
  values_ = values;
  x_min_ = x_min;
  x_max_ = x_max;
  y_min_ = y_min;
  y_max_ = y_max;
  return absl::OkStatus();
}

absl::Status HeatMap::AddPath(Path path) {
  if (absl::Status s = ValidatePoints(path.x, path.y, absl::StrCat("path ", paths_.size()));
      !s.ok()) {
    return s;
  }
  paths_.push_back(std::move(path));
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> HeatMap::Render(cv::Rect* area) const {
  if (absl::Status s = options_.Validate(); !s.ok()) return s;
  if (values_.size() == 0) return absl::InvalidArgumentError("heat map: no values set");
  absl::StatusOr<ColorBarSpec> bar_or =
      MakeColorBar(options_.colorbar_label, options_.colormap, options_.value_min,
                   options_.value_max, values_.minCoeff(), values_.maxCoeff());
  if (!bar_or.ok()) return bar_or.status();
  const ColorBarSpec& bar = *bar_or;
  const auto x_lim = AxisLimits(options_.x, x_min_, x_max_, 0.0);
  const auto y_lim = AxisLimits(options_.y, y_min_, y_max_, 0.0);
  absl::StatusOr<Axes> axes_or =
      Axes::Create(options_.width, options_.height, ColorBarPanelWidth(bar, options_.style),
                   options_.title, options_.x, x_lim, options_.y, y_lim, options_.style);
  if (!axes_or.ok()) return axes_or.status();
  const Axes& axes = *axes_or;
  cv::Mat image = axes.NewImage();

  // Cells: colour each plot-area pixel by the cell under its centre (nearest cell, no
  // smoothing, so what is drawn is what was computed).
  const cv::Rect a = axes.area();
  const double rows = static_cast<double>(values_.rows()),
               cols = static_cast<double>(values_.cols());
  for (int py = 0; py < a.height; ++py) {
    const double y = y_lim.second - (py + 0.5) / a.height * (y_lim.second - y_lim.first);
    const int i = static_cast<int>(std::floor((y - y_min_) / (y_max_ - y_min_) * rows));
    for (int px = 0; px < a.width; ++px) {
      const double x = x_lim.first + (px + 0.5) / a.width * (x_lim.second - x_lim.first);
      const int j = static_cast<int>(std::floor((x - x_min_) / (x_max_ - x_min_) * cols));
      if (i < 0 || i >= values_.rows() || j < 0 || j >= values_.cols()) continue;
      const cv::Scalar c = MapColor(bar.map, (values_(i, j) - bar.min) / (bar.max - bar.min));
      image.at<cv::Vec3b>(a.y + py, a.x + px) =
          cv::Vec3b(static_cast<uchar>(c[0]), static_cast<uchar>(c[1]), static_cast<uchar>(c[2]));
    }
  }
  for (const Path& p : paths_) DrawPath(image, axes, p);
  axes.DrawFrame(image);
  DrawColorBar(image, a.br().x, a, bar, options_.style);
  if (area != nullptr) *area = a;
  return image;
}

absl::Status HeatMap::WritePng(const std::string& path) const {
  absl::StatusOr<cv::Mat> image = Render();
  if (!image.ok()) return image.status();
  return plot::WritePng(*image, path);
}

}  // namespace plot
}  // namespace reps
