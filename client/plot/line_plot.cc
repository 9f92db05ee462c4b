#include "client/plot/line_plot.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/plot/canvas.h"
#include "client/plot/colormap.h"

namespace reps {
namespace plot {
namespace {

constexpr int kLegendPad = 8;      // legend box border to content
constexpr int kSwatchLength = 32;  // legend line length
constexpr int kMaxMarkerPoints = 100;
constexpr double kBandAlpha = 0.22;

std::string SeriesName(int index, const Series& s) {
  return s.label.empty() ? absl::StrCat("series ", index)
                         : absl::StrCat("series ", index, " ('", s.label, "')");
}

absl::Status CheckValues(const std::vector<double>& v, const char* field, int index,
                         const Series& s) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(SeriesName(index, s), ": ", field, "[", i, "] must be finite, got ", v[i]));
    }
  }
  return absl::OkStatus();
}

// Data points of the lines and bands, sampled densely in pixels, to score legend positions.
std::vector<cv::Point2d> InkSamples(const std::vector<Series>& series, const Axes& axes) {
  std::vector<cv::Point2d> ink;
  auto add_path = [&](const std::vector<cv::Point2d>& path) {
    for (size_t i = 0; i < path.size(); ++i) {
      ink.push_back(path[i]);
      if (i + 1 == path.size()) break;
      const cv::Point2d d = path[i + 1] - path[i];
      const int steps = static_cast<int>(std::min(2000.0, std::hypot(d.x, d.y) / 4.0));
      for (int k = 1; k < steps; ++k) ink.push_back(path[i] + d * (static_cast<double>(k) / steps));
    }
  };
  for (const Series& s : series) {
    std::vector<cv::Point2d> mid, lo, hi;
    for (size_t i = 0; i < s.x.size(); ++i) {
      mid.push_back(axes.ToPixel(s.x[i], s.y[i]));
      if (!s.band.empty()) {
        lo.push_back(axes.ToPixel(s.x[i], s.y[i] - s.band[i]));
        hi.push_back(axes.ToPixel(s.x[i], s.y[i] + s.band[i]));
      }
    }
    add_path(mid);
    add_path(lo);
    add_path(hi);
  }
  return ink;
}

}  // namespace

absl::Status LinePlotOptions::Validate() const {
  if (absl::Status s = ValidateFigureSize(width, height, "line plot"); !s.ok()) return s;
  if (absl::Status s = x.Validate("x axis"); !s.ok()) return s;
  if (absl::Status s = y.Validate("y axis"); !s.ok()) return s;
  if (line_thickness < 1 || line_thickness > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("line_thickness must be in 1..10, got ", line_thickness));
  }
  return absl::OkStatus();
}

absl::Status LinePlot::AddSeries(Series s) {
  const int index = num_series();
  if (s.x.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(SeriesName(index, s), ": no points"));
  }
  if (s.y.size() != s.x.size()) {
    return absl::InvalidArgumentError(absl::StrCat(SeriesName(index, s), ": y has ", s.y.size(),
                                                   " values but x has ", s.x.size()));
  }
  if (!s.band.empty() && s.band.size() != s.x.size()) {
    return absl::InvalidArgumentError(absl::StrCat(SeriesName(index, s), ": band has ",
                                                   s.band.size(), " values but x has ", s.x.size(),
                                                   " (give one per point, or none)"));
  }
  if (absl::Status st = CheckValues(s.x, "x", index, s); !st.ok()) return st;
  if (absl::Status st = CheckValues(s.y, "y", index, s); !st.ok()) return st;
  if (absl::Status st = CheckValues(s.band, "band", index, s); !st.ok()) return st;
  for (size_t i = 0; i < s.band.size(); ++i) {
    if (s.band[i] < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(SeriesName(index, s), ": band[", i, "] must be >= 0, got ", s.band[i]));
    }
  }
  if (!s.color) s.color = SeriesColor(index);
  series_.push_back(std::move(s));
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> LinePlot::Render(LinePlotLayout* layout) const {
  if (absl::Status s = options_.Validate(); !s.ok()) return s;
  if (series_.empty()) return absl::InvalidArgumentError("line plot: no series to plot");

  double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo;
  double y_lo = x_lo, y_hi = -x_lo;
  for (const Series& s : series_) {
    for (size_t i = 0; i < s.x.size(); ++i) {
      const double b = s.band.empty() ? 0.0 : s.band[i];
      x_lo = std::min(x_lo, s.x[i]);
      x_hi = std::max(x_hi, s.x[i]);
      y_lo = std::min(y_lo, s.y[i] - b);
      y_hi = std::max(y_hi, s.y[i] + b);
    }
  }
  const auto x_lim = AxisLimits(options_.x, x_lo, x_hi, 0.03);
  const auto y_lim = AxisLimits(options_.y, y_lo, y_hi, 0.06);
  absl::StatusOr<Axes> axes_or = Axes::Create(options_.width, options_.height, 0, options_.title,
                                              options_.x, x_lim, options_.y, y_lim, options_.style);
  if (!axes_or.ok()) return axes_or.status();
  const Axes& axes = *axes_or;
  cv::Mat image = axes.NewImage();
  axes.DrawGrid(image);

  // Bands first (under every line), then lines and markers.
  for (const Series& s : series_) {
    if (s.band.empty()) continue;
    if (options_.band_style == BandStyle::kShaded) {
      std::vector<cv::Point2d> polygon;
      for (size_t i = 0; i < s.x.size(); ++i)
        polygon.push_back(axes.ToPixel(s.x[i], s.y[i] + s.band[i]));
      for (size_t i = s.x.size(); i-- > 0;)
        polygon.push_back(axes.ToPixel(s.x[i], s.y[i] - s.band[i]));
      FillPolygonBlended(image, polygon, *s.color, kBandAlpha);
    } else {
      for (size_t i = 0; i < s.x.size(); ++i) {
        const cv::Point2d lo = axes.ToPixel(s.x[i], s.y[i] - s.band[i]);
        const cv::Point2d hi = axes.ToPixel(s.x[i], s.y[i] + s.band[i]);
        DrawLine(image, lo, hi, *s.color, 1);
        DrawLine(image, lo - cv::Point2d(4, 0), lo + cv::Point2d(4, 0), *s.color, 1);
        DrawLine(image, hi - cv::Point2d(4, 0), hi + cv::Point2d(4, 0), *s.color, 1);
      }
    }
  }
  for (const Series& s : series_) {
    std::vector<cv::Point2d> path;
    for (size_t i = 0; i < s.x.size(); ++i) path.push_back(axes.ToPixel(s.x[i], s.y[i]));
    DrawPolyline(image, path, *s.color, options_.line_thickness);
    if (s.markers && path.size() <= kMaxMarkerPoints) {
      for (const cv::Point2d& p : path) DrawDisc(image, p, options_.line_thickness + 1.5, *s.color);
    }
  }
  axes.DrawFrame(image);

  LinePlotLayout out;
  out.area = axes.area();
  out.legend_swatch.assign(series_.size(), cv::Point(-1, -1));
  bool any_label = false;
  for (const Series& s : series_) any_label |= !s.label.empty();
  if (options_.legend != LegendPlacement::kNone && any_label) {
    const cv::Rect a = axes.area();
    // The labels get at most 55 % of the area's width (before, a long label, such as a CSV's
    // file name, made the box wider than the plot, over the y axis and off the image): the
    // widest shrinks the font (FitText, to 60 % at most) and what is still too wide is cut.
    const int overhead = 2 * kLegendPad + kSwatchLength + 8;
    const int max_text = std::max(40, static_cast<int>(0.55 * a.width) - overhead);
    std::string widest;
    for (const Series& s : series_) {
      if (TextSize(s.label, axes.TickStyle()).width > TextSize(widest, axes.TickStyle()).width) {
        widest = s.label;
      }
    }
    const TextStyle text = FitText(widest, axes.TickStyle(), max_text).second;
    const int row_h = std::max(TextSize("Ag", text).height, 10) + 6;
    std::vector<std::string> labels(series_.size());
    int text_w = 0, rows = 0;
    for (size_t i = 0; i < series_.size(); ++i) {
      if (series_[i].label.empty()) continue;
      labels[i] = Ellipsize(series_[i].label, text, max_text);
      text_w = std::max(text_w, TextSize(labels[i], text).width);
      ++rows;
    }
    const cv::Size box(overhead + text_w, 2 * kLegendPad + rows * row_h);
    const int m = 10;
    const cv::Point ul(a.x + m, a.y + m), ur(a.br().x - m - box.width, a.y + m);
    const cv::Point ll(a.x + m, a.br().y - m - box.height);
    const cv::Point lr(a.br().x - m - box.width, a.br().y - m - box.height);
    // Halfway up the left and right edges: for curves that cover all four corners (one
    // flat at the top, one at the bottom).
    const int mid_y = a.y + (a.height - box.height) / 2;
    const cv::Point ml(a.x + m, mid_y), mr(a.br().x - m - box.width, mid_y);
    cv::Point corner = lr;
    switch (options_.legend) {
      case LegendPlacement::kUpperLeft:
        corner = ul;
        break;
      case LegendPlacement::kUpperRight:
        corner = ur;
        break;
      case LegendPlacement::kLowerLeft:
        corner = ll;
        break;
      case LegendPlacement::kLowerRight:
        corner = lr;
        break;
      default: {
        const std::vector<cv::Point2d> ink = InkSamples(series_, axes);
        int best = std::numeric_limits<int>::max();
        // Ties go to the first: learning curves leave lr empty; the corners before the edges.
        for (const cv::Point& c : {lr, ul, ur, ll, mr, ml}) {
          const cv::Rect r(c.x - 4, c.y - 4, box.width + 8, box.height + 8);
          int hits = 0;
          for (const cv::Point2d& p : ink)
            hits += r.contains(cv::Point(static_cast<int>(p.x), static_cast<int>(p.y)));
          if (hits < best) {
            best = hits;
            corner = c;
          }
        }
      }
    }
    out.legend = cv::Rect(corner, box);
    cv::rectangle(image, out.legend, axes.style().background, cv::FILLED);
    cv::rectangle(image, out.legend, cv::Scalar(150, 150, 150), 1);
    int row = 0;
    for (size_t i = 0; i < series_.size(); ++i) {
      const Series& s = series_[i];
      if (s.label.empty()) continue;
      const int cy = corner.y + kLegendPad + row * row_h + row_h / 2;
      const int x0 = corner.x + kLegendPad;
      if (!s.band.empty() && options_.band_style == BandStyle::kShaded) {
        const double h = row_h / 2.0 - 1;
        FillPolygonBlended(image,
                           {cv::Point2d(x0, cy - h), cv::Point2d(x0 + kSwatchLength, cy - h),
                            cv::Point2d(x0 + kSwatchLength, cy + h), cv::Point2d(x0, cy + h)},
                           *s.color, kBandAlpha);
      }
      DrawLine(image, cv::Point2d(x0, cy), cv::Point2d(x0 + kSwatchLength, cy), *s.color,
               options_.line_thickness);
      if (s.markers && s.x.size() <= kMaxMarkerPoints)  // as its line: no markers past that
        DrawDisc(image, cv::Point2d(x0 + kSwatchLength / 2.0, cy), options_.line_thickness + 1.5,
                 *s.color);
      out.legend_swatch[i] = cv::Point(x0 + kSwatchLength / 2, cy);
      DrawText(image, labels[i], cv::Point(x0 + kSwatchLength + 8, cy), HAlign::kLeft,
               VAlign::kMiddle, text);
      ++row;
    }
  }
  if (layout != nullptr) *layout = out;
  return image;
}

absl::Status LinePlot::WritePng(const std::string& path) const {
  absl::StatusOr<cv::Mat> image = Render();
  if (!image.ok()) return image.status();
  return plot::WritePng(*image, path);
}

}  // namespace plot
}  // namespace reps
