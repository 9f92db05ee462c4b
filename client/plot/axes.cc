#include "client/plot/axes.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace reps {
namespace plot {
namespace {

constexpr int kTickLength = 5;
constexpr int kOuterPad = 12;  // figure edge to the outermost text
constexpr int kGap = 8;        // between tick numbers and axis labels

bool Finite(double v) { return std::isfinite(v); }

int MaxTextWidth(const std::vector<std::string>& texts, const TextStyle& style) {
  int w = 0;
  for (const std::string& t : texts) w = std::max(w, TextSize(t, style).width);
  return w;
}

// Ticks and their labels for one axis, keeping only ticks inside the limits.
void MakeTicks(const AxisSpec& spec, std::pair<double, double> lim, int target,
               std::vector<double>* ticks, std::vector<std::string>* labels) {
  ticks->clear();
  labels->clear();
  const double slack = 1e-9 * (lim.second - lim.first);
  if (!spec.ticks.empty()) {
    for (size_t i = 0; i < spec.ticks.size(); ++i) {
      const double t = spec.ticks[i];
      if (t < lim.first - slack || t > lim.second + slack) continue;
      ticks->push_back(t);
      labels->push_back(spec.tick_labels.empty() ? FormatTicks({t})[0] : spec.tick_labels[i]);
    }
    return;
  }
  *ticks = NiceTicks(lim.first, lim.second, target, spec.integer_ticks);
  *labels = FormatTicks(*ticks);
}

}  // namespace

absl::Status AxisSpec::Validate(const std::string& field) const {
  if (min && !Finite(*min)) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".min must be finite, got ", *min));
  }
  if (max && !Finite(*max)) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".max must be finite, got ", *max));
  }
  if (min && max && !(*min < *max)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": min ", *min, " must be below max ", *max));
  }
  for (size_t i = 0; i < ticks.size(); ++i) {
    if (!Finite(ticks[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".ticks[", i, "] must be finite, got ", ticks[i]));
    }
  }
  if (!tick_labels.empty() && tick_labels.size() != ticks.size()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": ", tick_labels.size(),
                                                   " tick_labels for ", ticks.size(),
                                                   " ticks (need one per tick, or none)"));
  }
  return absl::OkStatus();
}

std::vector<double> NiceTicks(double lo, double hi, int target, bool integers) {
  std::vector<double> ticks;
  if (!(Finite(lo) && Finite(hi)) || !(hi > lo)) return ticks;
  target = std::max(target, 2);
  const double rough = (hi - lo) / (target - 1);
  const double magnitude = std::pow(10.0, std::floor(std::log10(rough)));
  double step = 10.0 * magnitude;
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    const double candidate = m * magnitude;
    if (integers && candidate != std::round(candidate)) continue;
    if (candidate >= rough * 0.999) {
      step = m * magnitude;
      break;
    }
  }
  if (integers) step = std::max(std::round(step), 1.0);
  const double first = std::ceil(lo / step - 1e-9);
  const double last = std::floor(hi / step + 1e-9);
  for (double k = first; k <= last; k += 1.0) {
    double t = k * step;
    if (std::fabs(t) < step * 1e-9) t = 0.0;
    ticks.push_back(t);
  }
  // A range narrower than a step: fall back to the ends (an integer axis keeps its one integer).
  if (ticks.size() < 2 && !(integers && ticks.size() == 1)) {
    ticks = {lo, hi};
  }
  return ticks;
}

std::vector<std::string> FormatTicks(const std::vector<double>& ticks) {
  std::vector<std::string> out;
  double largest = 0.0;
  for (double t : ticks) largest = std::max(largest, std::fabs(t));
  if (largest >= 1e6 || (largest > 0 && largest < 1e-4)) {
    // Three significant digits, more where they would repeat a label (before, ticks over a
    // narrow range of large values, around -1.23e8, were all labelled "-1.23e+08").
    for (int digits = 3; digits <= 17; ++digits) {
      out.clear();
      for (double t : ticks) out.push_back(absl::StrFormat("%.*g", digits, t));
      if (std::adjacent_find(out.begin(), out.end()) == out.end()) break;
    }
    return out;
  }
  int decimals = 6;
  for (int d = 0; d <= 6; ++d) {
    bool exact = true;
    for (double t : ticks) {
      const double scaled = t * std::pow(10.0, d);
      if (std::fabs(scaled - std::round(scaled)) > 1e-6 * std::max(1.0, std::fabs(scaled))) {
        exact = false;
        break;
      }
    }
    if (exact) {
      decimals = d;
      break;
    }
  }
  for (double t : ticks) {
    std::string s = absl::StrFormat("%.*f", decimals, t);
    if (s.find_first_not_of("-0.") == std::string::npos && s[0] == '-') s = s.substr(1);
    out.push_back(s);
  }
  return out;
}

std::pair<double, double> AxisLimits(const AxisSpec& spec, double data_lo, double data_hi,
                                     double pad) {
  double lo = data_lo, hi = data_hi;
  if (!(Finite(lo) && Finite(hi)) || lo > hi) {
    lo = 0.0;
    hi = 1.0;
  }
  if (hi - lo <= 1e-12 * std::max(1.0, std::fabs(lo))) {
    const double half = std::max(0.5, 0.1 * std::fabs(lo));
    lo -= half;
    hi += half;
  } else {
    const double w = hi - lo;
    lo -= pad * w;
    hi += pad * w;
  }
  if (spec.min) lo = *spec.min;
  if (spec.max) hi = *spec.max;
  if (!(hi > lo)) {  // only one side fixed, beyond the data
    if (spec.min)
      hi = lo + std::max(1.0, std::fabs(lo));
    else
      lo = hi - std::max(1.0, std::fabs(hi));
  }
  return {lo, hi};
}

absl::StatusOr<Axes> Axes::Create(int width, int height, int right_panel, const std::string& title,
                                  const AxisSpec& x, std::pair<double, double> x_limits,
                                  const AxisSpec& y, std::pair<double, double> y_limits,
                                  const FigureStyle& style) {
  if (absl::Status s = ValidateFigureSize(width, height, "figure"); !s.ok()) return s;
  if (absl::Status s = x.Validate("x axis"); !s.ok()) return s;
  if (absl::Status s = y.Validate("y axis"); !s.ok()) return s;
  for (auto [lim, name] : {std::pair{x_limits, "x"}, std::pair{y_limits, "y"}}) {
    if (!(Finite(lim.first) && Finite(lim.second) && lim.first < lim.second)) {
      return absl::InvalidArgumentError(absl::StrCat(name, " limits [", lim.first, ", ", lim.second,
                                                     "] must be finite with min < max"));
    }
  }
  if (!(style.font_scale > 0.2 && style.font_scale < 10)) {
    return absl::InvalidArgumentError(
        absl::StrCat("style.font_scale must be in (0.2, 10), got ", style.font_scale));
  }
  Axes a;
  a.width_ = width;
  a.height_ = height;
  a.title_ = title;
  a.x_label_ = x.label;
  a.y_label_ = y.label;
  a.x_lim_ = x_limits;
  a.y_lim_ = y_limits;
  a.style_ = style;
  MakeTicks(x, x_limits, std::max(3, width / 120), &a.x_ticks_, &a.x_tick_labels_);
  MakeTicks(y, y_limits, std::max(3, height / 75), &a.y_ticks_, &a.y_tick_labels_);

  const TextStyle tick = a.TickStyle(), label = a.LabelStyle(), head = a.TitleStyle();
  const int tick_h = TextSize("0", tick).height;
  const int label_h = TextSize("Ag", label).height;
  const int title_h = title.empty() ? 0 : TextSize("Ag", head).height + kGap;
  const int left = kOuterPad + (y.label.empty() ? 0 : label_h + kGap) +
                   MaxTextWidth(a.y_tick_labels_, tick) + kTickLength + 4;
  const int bottom = kOuterPad + (x.label.empty() ? 0 : label_h + kGap) + tick_h + kTickLength + 4;
  const int top = kOuterPad + title_h + tick_h / 2;
  // Half the widest x tick number may stick out right of the area.
  const int right =
      std::max(kOuterPad + right_panel, MaxTextWidth(a.x_tick_labels_, tick) / 2 + kOuterPad);
  a.area_ = cv::Rect(left, top, width - left - right, height - top - bottom);
  if (a.area_.width < 50 || a.area_.height < 50) {
    return absl::InvalidArgumentError(
        absl::StrCat("figure ", width, " x ", height, " leaves a plot area of only ", a.area_.width,
                     " x ", a.area_.height, " pixels after the margins; make it larger"));
  }
  return a;
}

TextStyle Axes::TickStyle() const {
  TextStyle t;
  t.scale = 0.5 * style_.font_scale;
  t.color = style_.foreground;
  return t;
}
TextStyle Axes::LabelStyle() const {
  TextStyle t;
  t.scale = 0.6 * style_.font_scale;
  t.color = style_.foreground;
  return t;
}
TextStyle Axes::TitleStyle() const {
  TextStyle t;
  t.scale = 0.7 * style_.font_scale;
  t.thickness = 2;
  t.color = style_.foreground;
  return t;
}

cv::Point2d Axes::ToPixel(double x, double y) const {
  const double fx = (x - x_lim_.first) / (x_lim_.second - x_lim_.first);
  const double fy = (y - y_lim_.first) / (y_lim_.second - y_lim_.first);
  return cv::Point2d(area_.x + fx * area_.width, area_.y + (1.0 - fy) * area_.height);
}

bool Axes::Contains(double x, double y) const {
  return x >= x_lim_.first && x <= x_lim_.second && y >= y_lim_.first && y <= y_lim_.second;
}

cv::Mat Axes::NewImage() const { return cv::Mat(height_, width_, CV_8UC3, style_.background); }

void Axes::DrawGrid(cv::Mat& image) const {
  for (double t : x_ticks_) {
    const double px = ToPixel(t, y_lim_.first).x;
    DrawLine(image, {px, static_cast<double>(area_.y)}, {px, static_cast<double>(area_.br().y)},
             style_.grid, 1);
  }
  for (double t : y_ticks_) {
    const double py = ToPixel(x_lim_.first, t).y;
    DrawLine(image, {static_cast<double>(area_.x), py}, {static_cast<double>(area_.br().x), py},
             style_.grid, 1);
  }
}

void Axes::DrawFrame(cv::Mat& image) const {
  // Cut whatever was drawn past the area (lines leaving the limits) by repainting every
  // margin; legends and colour bars outside the area are drawn after this.
  const cv::Scalar bg = style_.background;
  const int l = area_.x, t = area_.y, r = area_.br().x, b = area_.br().y;
  cv::rectangle(image, cv::Rect(0, 0, width_, t), bg, cv::FILLED);
  cv::rectangle(image, cv::Rect(0, b, width_, height_ - b), bg, cv::FILLED);
  cv::rectangle(image, cv::Rect(0, 0, l, height_), bg, cv::FILLED);
  cv::rectangle(image, cv::Rect(r, 0, width_ - r, height_), bg, cv::FILLED);

  const TextStyle tick = TickStyle();
  cv::rectangle(image, cv::Rect(l, t, area_.width + 1, area_.height + 1), style_.foreground, 1);
  for (size_t i = 0; i < x_ticks_.size(); ++i) {
    const double px = ToPixel(x_ticks_[i], y_lim_.first).x;
    DrawLine(image, {px, static_cast<double>(b)}, {px, static_cast<double>(b + kTickLength)},
             style_.foreground, 1);
    DrawText(image, x_tick_labels_[i],
             cv::Point(static_cast<int>(std::lround(px)), b + kTickLength + 4), HAlign::kCenter,
             VAlign::kTop, tick);
  }
  for (size_t i = 0; i < y_ticks_.size(); ++i) {
    const double py = ToPixel(x_lim_.first, y_ticks_[i]).y;
    DrawLine(image, {static_cast<double>(l - kTickLength), py}, {static_cast<double>(l), py},
             style_.foreground, 1);
    DrawText(image, y_tick_labels_[i],
             cv::Point(l - kTickLength - 4, static_cast<int>(std::lround(py))), HAlign::kRight,
             VAlign::kMiddle, tick);
  }
  const TextStyle label = LabelStyle();
  if (!x_label_.empty()) {
    DrawText(image, x_label_, cv::Point(l + area_.width / 2, height_ - kOuterPad), HAlign::kCenter,
             VAlign::kBottom, label);
  }
  if (!y_label_.empty()) {
    const int h = TextSize(y_label_, label).height;
    DrawVerticalText(image, y_label_, cv::Point(kOuterPad + h / 2, t + area_.height / 2), label,
                     bg);
  }
  if (!title_.empty()) {
    const auto [text, style] = FitText(title_, TitleStyle(), width_ - 2 * kOuterPad);
    DrawText(image, text, cv::Point(width_ / 2, kOuterPad / 2 + 2), HAlign::kCenter, VAlign::kTop,
             style);
  }
}

}  // namespace plot
}  // namespace reps
