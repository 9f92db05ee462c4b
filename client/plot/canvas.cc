#include "client/plot/canvas.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"

namespace reps {
namespace plot {
namespace {

// Sub-pixel precision of the drawing calls: coordinates carry kShift fractional bits.
constexpr int kShift = 4;
constexpr double kScale = 1 << kShift;

cv::Point Fixed(cv::Point2d p) {
  return cv::Point(static_cast<int>(std::lround(p.x * kScale)),
                   static_cast<int>(std::lround(p.y * kScale)));
}

}  // namespace

cv::Size TextSize(const std::string& text, const TextStyle& style) {
  int baseline = 0;
  cv::Size size = cv::getTextSize(text, style.font, style.scale, style.thickness, &baseline);
  return cv::Size(size.width, size.height + baseline);
}

std::pair<std::string, TextStyle> FitText(const std::string& text, const TextStyle& style,
                                          int max_width) {
  const int width = TextSize(text, style).width;
  if (width <= max_width || text.empty()) return {text, style};
  // Text width is not exactly proportional to the scale (rounding, the stroke's thickness):
  // step down from the proportional guess until it fits or reaches 60 %.
  TextStyle fitted = style;
  const double floor = 0.6 * style.scale;
  fitted.scale = std::max(floor, style.scale * max_width / width);
  while (TextSize(text, fitted).width > max_width && fitted.scale > floor) {
    fitted.scale = std::max(floor, fitted.scale * 0.97);
  }
  if (TextSize(text, fitted).width <= max_width) return {text, fitted};
  std::string cut = text;
  while (!cut.empty() && TextSize(cut + "...", fitted).width > max_width) cut.pop_back();
  return {cut + "...", fitted};
}

void DrawText(cv::Mat& image, const std::string& text, cv::Point anchor, HAlign h, VAlign v,
              const TextStyle& style) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, style.font, style.scale, style.thickness, &baseline);
  const int total = size.height + baseline;
  int x = anchor.x;
  if (h == HAlign::kCenter) x -= size.width / 2;
  if (h == HAlign::kRight) x -= size.width;
  int top = anchor.y;
  if (v == VAlign::kMiddle) top -= total / 2;
  if (v == VAlign::kBottom) top -= total;
  cv::putText(image, text, cv::Point(x, top + size.height), style.font, style.scale, style.color,
              style.thickness, cv::LINE_AA);
}

void DrawVerticalText(cv::Mat& image, const std::string& text, cv::Point center,
                      const TextStyle& style, const cv::Scalar& background) {
  const cv::Size size = TextSize(text, style);
  cv::Mat box(size.height + 2, size.width + 2, image.type(), background);
  DrawText(box, text, cv::Point(1, 1), HAlign::kLeft, VAlign::kTop, style);
  cv::Mat rotated;
  cv::rotate(box, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect target(center.x - rotated.cols / 2, center.y - rotated.rows / 2, rotated.cols,
                  rotated.rows);
  const cv::Rect clipped = target & cv::Rect(0, 0, image.cols, image.rows);
  if (clipped.empty()) return;
  rotated(cv::Rect(clipped.x - target.x, clipped.y - target.y, clipped.width, clipped.height))
      .copyTo(image(clipped));
}

void DrawLine(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& color,
              int thickness) {
  cv::line(image, Fixed(a), Fixed(b), color, thickness, cv::LINE_AA, kShift);
}

void DrawPolyline(cv::Mat& image, const std::vector<cv::Point2d>& points, const cv::Scalar& color,
                  int thickness) {
  if (points.size() < 2) return;
  std::vector<cv::Point> fixed;
  fixed.reserve(points.size());
  for (const cv::Point2d& p : points) fixed.push_back(Fixed(p));
  cv::polylines(image, std::vector<std::vector<cv::Point>>{fixed}, false, color, thickness,
                cv::LINE_AA, kShift);
}

void FillPolygonBlended(cv::Mat& image, const std::vector<cv::Point2d>& polygon,
                        const cv::Scalar& color, double alpha) {
  if (polygon.size() < 3) return;
  std::vector<cv::Point> fixed;
  fixed.reserve(polygon.size());
  for (const cv::Point2d& p : polygon) fixed.push_back(Fixed(p));
  // Blend only inside the polygon: draw it into a mask, then mix the masked pixels.
  cv::Mat mask(image.size(), CV_8UC1, cv::Scalar(0));
  cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{fixed}, cv::Scalar(255), cv::LINE_8,
               kShift);
  cv::Mat fill(image.size(), image.type(), color);
  cv::Mat blended;
  cv::addWeighted(fill, alpha, image, 1.0 - alpha, 0.0, blended);
  blended.copyTo(image, mask);
}

void DrawDisc(cv::Mat& image, cv::Point2d center, double radius, const cv::Scalar& color) {
  cv::circle(image, Fixed(center), static_cast<int>(std::lround(radius * kScale)), color,
             cv::FILLED, cv::LINE_AA, kShift);
}

absl::Status ValidateFigureSize(int width, int height, const char* field) {
  if (width < 200 || width > 8000 || height < 150 || height > 8000) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": figure size ", width, " x ", height,
                                                   " is outside 200..8000 x 150..8000 pixels"));
  }
  return absl::OkStatus();
}

namespace {

absl::Status CheckPngPath(const std::string& path) {
  if (path.empty() || !absl::EndsWithIgnoreCase(path, ".png")) {
    return absl::InvalidArgumentError(absl::StrCat("png path '", path, "' must end in .png"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status WritePng(const cv::Mat& image, const std::string& path) {
  if (absl::Status s = CheckPngPath(path); !s.ok()) return s;
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 3 && image.channels() != 1)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "png image for '", path, "' must be a non-empty 8-bit 1- or 3-channel image, got ",
        image.cols, " x ", image.rows, " type ", image.type()));
  }
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", image, bytes)) {
      return absl::InternalError(absl::StrCat("PNG encoding failed for '", path, "'"));
    }
  } catch (const cv::Exception& e) {  // OpenCV reports some failures by exception
    return absl::InternalError(absl::StrCat("PNG encoding failed for '", path, "': ", e.what()));
  }
  return WriteFileAtomically(
      path, absl::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

absl::Status CheckWritable(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) {  // rename() would refuse it
    return absl::FailedPreconditionError(
        absl::StrCat("cannot write '", path, "': Is a directory"));
  }
  // A name of its own (O_EXCL), so that a writer's "<path>.tmp" in the same place is left alone.
  const std::string probe = absl::StrCat(path, ".", getpid(), ".check");
  const int fd = open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) {
    if (errno == EEXIST) return absl::OkStatus();  // a leftover probe: the directory is writable
    return absl::FailedPreconditionError(
        absl::StrCat("cannot write '", path, "': ", std::strerror(errno)));
  }
  close(fd);
  unlink(probe.c_str());
  return absl::OkStatus();
}

absl::Status CheckWritablePng(const std::string& path) {
  if (absl::Status s = CheckPngPath(path); !s.ok()) return s;
  return CheckWritable(path);
}

absl::Status WriteFileAtomically(const std::string& path, absl::string_view bytes) {
  const std::string tmp = absl::StrCat(path, ".tmp");
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) {
      return absl::FailedPreconditionError(
          absl::StrCat("cannot write '", path, "': ", std::strerror(errno)));
    }
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) {
      std::remove(tmp.c_str());
      return absl::InternalError(
          absl::StrCat("cannot write '", path, "': writing '", tmp, "' failed (disk full?)"));
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    std::remove(tmp.c_str());
    return absl::FailedPreconditionError(absl::StrCat("cannot write '", path, "': ", reason,
                                                      " (renaming '", tmp, "' onto it)"));
  }
  return absl::OkStatus();
}

}  // namespace plot
}  // namespace reps
