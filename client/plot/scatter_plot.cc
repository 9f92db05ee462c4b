#include "client/plot/scatter_plot.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/plot/canvas.h"
#include "client/plot/heat_map.h"

namespace reps {
namespace plot {

absl::Status ScatterPlotOptions::Validate() const {
  if (absl::Status s = ValidateFigureSize(width, height, "scatter plot"); !s.ok()) return s;
  if (absl::Status s = x.Validate("x axis"); !s.ok()) return s;
  if (absl::Status s = y.Validate("y axis"); !s.ok()) return s;
  if ((value_min && !std::isfinite(*value_min)) || (value_max && !std::isfinite(*value_max)) ||
      (value_min && value_max && !(*value_min < *value_max))) {
    return absl::InvalidArgumentError(
        "scatter plot value_min/value_max must be finite with min < max");
  }
  return absl::OkStatus();
}

absl::Status ScatterPlot::AddPoints(ColoredPoints p) {
  const std::string field = absl::StrCat("point group ", groups_.size());
  if (absl::Status s = ValidatePoints(p.x, p.y, field); !s.ok()) return s;
  if (p.value.size() != p.x.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": value has ", p.value.size(), " entries but x has ", p.x.size()));
  }
  for (size_t i = 0; i < p.value.size(); ++i) {
    if (!std::isfinite(p.value[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": value[", i, "] must be finite, got ", p.value[i]));
    }
  }
  if (!(p.marker_radius >= 0) || p.thickness < 1 || p.thickness > 10) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": marker_radius ", p.marker_radius,
                                                   " must be >= 0 and thickness ", p.thickness,
                                                   " in 1..10"));
  }
  groups_.push_back(std::move(p));
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> ScatterPlot::Render(cv::Rect* area) const {
  if (absl::Status s = options_.Validate(); !s.ok()) return s;
  if (groups_.empty()) return absl::InvalidArgumentError("scatter plot: no points to plot");
  double x_lo = HUGE_VAL, x_hi = -HUGE_VAL, y_lo = HUGE_VAL, y_hi = -HUGE_VAL;
  double v_lo = HUGE_VAL, v_hi = -HUGE_VAL;
  for (const ColoredPoints& g : groups_) {
    for (size_t i = 0; i < g.x.size(); ++i) {
      x_lo = std::min(x_lo, g.x[i]);
      x_hi = std::max(x_hi, g.x[i]);
      y_lo = std::min(y_lo, g.y[i]);
      y_hi = std::max(y_hi, g.y[i]);
      v_lo = std::min(v_lo, g.value[i]);
      v_hi = std::max(v_hi, g.value[i]);
    }
  }
  absl::StatusOr<ColorBarSpec> bar_or = MakeColorBar(
      options_.colorbar_label, options_.colormap, options_.value_min, options_.value_max, v_lo,
      v_hi);
  if (!bar_or.ok()) return bar_or.status();
  const ColorBarSpec& bar = *bar_or;
  const auto x_lim = AxisLimits(options_.x, x_lo, x_hi, 0.03);
  const auto y_lim = AxisLimits(options_.y, y_lo, y_hi, 0.05);
  absl::StatusOr<Axes> axes_or =
      Axes::Create(options_.width, options_.height, ColorBarPanelWidth(bar, options_.style),
                   options_.title, options_.x, x_lim, options_.y, y_lim, options_.style);
  if (!axes_or.ok()) return axes_or.status();
  const Axes& axes = *axes_or;
  cv::Mat image = axes.NewImage();
  axes.DrawGrid(image);
  auto color = [&](double v) { return MapColor(bar.map, (v - bar.min) / (bar.max - bar.min)); };
  for (const ColoredPoints& g : groups_) {
    if (g.connect) {
      for (size_t i = 0; i + 1 < g.x.size(); ++i) {
        if (std::fabs(g.x[i + 1] - g.x[i]) > g.break_jump ||
            std::fabs(g.y[i + 1] - g.y[i]) > g.y_break_jump) {
          continue;
        }
        DrawLine(image, axes.ToPixel(g.x[i], g.y[i]), axes.ToPixel(g.x[i + 1], g.y[i + 1]),
                 color(g.value[i]), g.thickness);
      }
    }
    if (g.marker_radius > 0) {
      for (size_t i = 0; i < g.x.size(); ++i) {
        DrawDisc(image, axes.ToPixel(g.x[i], g.y[i]), g.marker_radius, color(g.value[i]));
      }
    }
  }
  axes.DrawFrame(image);
  DrawColorBar(image, axes.area().br().x, axes.area(), bar, options_.style);
  if (area != nullptr) *area = axes.area();
  return image;
}

absl::Status ScatterPlot::WritePng(const std::string& path) const {
  absl::StatusOr<cv::Mat> image = Render();
  if (!image.ok()) return image.status();
  return plot::WritePng(*image, path);
}

}  // namespace plot
}  // namespace reps
