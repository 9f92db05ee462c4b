#include "client/plot/colormap.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/plot/canvas.h"

namespace reps {
namespace plot {
namespace {

constexpr int kBarWidth = 18;
constexpr int kPanelGap = 16;  // plot area to bar

// 256 BGR entries of OpenCV's viridis map, computed once.
const std::array<cv::Vec3b, 256>& ViridisTable() {
  static const std::array<cv::Vec3b, 256> table = [] {
    cv::Mat ramp(1, 256, CV_8UC1);
    for (int i = 0; i < 256; ++i) ramp.at<uchar>(0, i) = static_cast<uchar>(i);
    cv::Mat colored;
    cv::applyColorMap(ramp, colored, cv::COLORMAP_VIRIDIS);
    std::array<cv::Vec3b, 256> t;
    for (int i = 0; i < 256; ++i) t[i] = colored.at<cv::Vec3b>(0, i);
    return t;
  }();
  return table;
}

cv::Scalar Mix(const cv::Scalar& a, const cv::Scalar& b, double f) { return a * (1.0 - f) + b * f; }

}  // namespace

cv::Scalar SeriesColor(int index) {
  static const cv::Scalar kPalette[10] = {
      {180, 119, 31}, {14, 127, 255},  {44, 160, 44},   {40, 39, 214},  {189, 103, 148},
      {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};
  const int n = 10;
  return kPalette[((index % n) + n) % n];
}

cv::Scalar MapColor(ColorMap map, double t) {
  if (std::isnan(t)) return cv::Scalar(128, 128, 128);
  t = std::clamp(t, 0.0, 1.0);
  if (map == ColorMap::kViridis) {
    const cv::Vec3b c = ViridisTable()[static_cast<int>(std::lround(t * 255.0))];
    return cv::Scalar(c[0], c[1], c[2]);
  }
  // Diverging: blue -> light grey -> red, linear in each half (BGR).
  const cv::Scalar low(192, 76, 59), mid(235, 235, 235), high(38, 4, 180);
  return t < 0.5 ? Mix(low, mid, t / 0.5) : Mix(mid, high, (t - 0.5) / 0.5);
}

absl::Status ColorBarSpec::Validate() const {
  if (!(std::isfinite(min) && std::isfinite(max) && min < max)) {
    return absl::InvalidArgumentError(
        absl::StrCat("colour bar limits [", min, ", ", max, "] must be finite with min < max"));
  }
  return absl::OkStatus();
}

absl::StatusOr<ColorBarSpec> MakeColorBar(std::string label, ColorMap map,
                                          std::optional<double> min, std::optional<double> max,
                                          double data_min, double data_max) {
  ColorBarSpec bar;
  bar.label = std::move(label);
  bar.map = map;
  bar.min = min.value_or(data_min);
  bar.max = max.value_or(data_max);
  if (!(bar.max > bar.min)) {  // constant data
    bar.min -= 0.5;
    bar.max += 0.5;
  }
  if (absl::Status s = bar.Validate(); !s.ok()) return s;
  return bar;
}

int ColorBarPanelWidth(const ColorBarSpec& spec, const FigureStyle& style) {
  TextStyle tick;
  tick.scale = 0.5 * style.font_scale;
  TextStyle label;
  label.scale = 0.6 * style.font_scale;
  int numbers = 0;
  for (const std::string& s : FormatTicks(NiceTicks(spec.min, spec.max, 6))) {
    numbers = std::max(numbers, TextSize(s, tick).width);
  }
  const int label_w = spec.label.empty() ? 0 : TextSize("Ag", label).height + 10;
  return kPanelGap + kBarWidth + 8 + numbers + 8 + label_w + 8;
}

void DrawColorBar(cv::Mat& image, int panel_left, const cv::Rect& rows, const ColorBarSpec& spec,
                  const FigureStyle& style) {
  const int x0 = panel_left + kPanelGap;
  const int h = rows.height;
  for (int r = 0; r < h; ++r) {
    const double t = 1.0 - (r + 0.5) / h;
    cv::line(image, cv::Point(x0, rows.y + r), cv::Point(x0 + kBarWidth - 1, rows.y + r),
             MapColor(spec.map, t), 1);
  }
  cv::rectangle(image, cv::Rect(x0, rows.y, kBarWidth, h + 1), style.foreground, 1);
  TextStyle tick;
  tick.scale = 0.5 * style.font_scale;
  tick.color = style.foreground;
  const std::vector<double> ticks = NiceTicks(spec.min, spec.max, 6);
  const std::vector<std::string> labels = FormatTicks(ticks);
  int numbers = 0;
  for (size_t i = 0; i < ticks.size(); ++i) {
    const double f = (ticks[i] - spec.min) / (spec.max - spec.min);
    const int y = rows.y + static_cast<int>(std::lround((1.0 - f) * h));
    cv::line(image, cv::Point(x0 + kBarWidth, y), cv::Point(x0 + kBarWidth + 4, y),
             style.foreground, 1, cv::LINE_AA);
    DrawText(image, labels[i], cv::Point(x0 + kBarWidth + 8, y), HAlign::kLeft, VAlign::kMiddle,
             tick);
    numbers = std::max(numbers, TextSize(labels[i], tick).width);
  }
  if (!spec.label.empty()) {
    TextStyle label;
    label.scale = 0.6 * style.font_scale;
    label.color = style.foreground;
    const int lh = TextSize("Ag", label).height;
    DrawVerticalText(image, spec.label,
                     cv::Point(x0 + kBarWidth + 8 + numbers + 10 + lh / 2, rows.y + h / 2), label,
                     style.background);
  }
}

}  // namespace plot
}  // namespace reps
