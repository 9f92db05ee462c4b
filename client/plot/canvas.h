// Drawing primitives shared by the plots in client/plot: text placed by alignment (Hershey fonts,
// which draw ASCII; UTF-8 text is spelled in ASCII first, AsciiText), vertical text, anti-aliased
// sub-pixel lines and polylines, the figure size check, and PNG output. Pure OpenCV (no gRPC), so
// every tool can link it. Functions are stateless and thread-safe on distinct images. Colours are
// BGR cv::Scalar, images CV_8UC3.
#ifndef REPS_CLIENT_PLOT_CANVAS_H_
#define REPS_CLIENT_PLOT_CANVAS_H_

#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace plot {

enum class HAlign { kLeft, kCenter, kRight };
enum class VAlign { kTop, kMiddle, kBottom };

struct TextStyle {
  double scale = 0.5;  // Hershey font scale; 0.5 is about 10 px cap height
  int thickness = 1;
  cv::Scalar color = cv::Scalar(0, 0, 0);
  int font = cv::FONT_HERSHEY_SIMPLEX;
};

// `text` (UTF-8) as the ASCII that OpenCV's Hershey fonts draw (they draw one '?' per byte of
// anything else): the Greek letters and signs this project's labels use are spelled out (e.g.
// eps, eta, theta, +-, <=, ->, deg), any other sign becomes one '?'. Every text function below
// applies it, so labels and titles may be given in UTF-8.
std::string AsciiText(absl::string_view text);
// Size of the text's box (cap height plus descender) in pixels.
cv::Size TextSize(const std::string& text, const TextStyle& style);
// AsciiText(text), cut at the end with "..." appended when it is wider than `max_width` pixels.
std::string Ellipsize(const std::string& text, const TextStyle& style, int max_width);
// `text` and `style` made to fit in `max_width` pixels: unchanged if they do; else the font
// shrunk to fit, down to 60% of its scale; else, at that scale, the text cut at the end and
// "..." appended. (Long titles, e.g. a robot experiment's list of start angles.)
std::pair<std::string, TextStyle> FitText(const std::string& text, const TextStyle& style,
                                          int max_width);
// Draws `text` so that `anchor` is at the given horizontal/vertical position of its box.
void DrawText(cv::Mat& image, const std::string& text, cv::Point anchor, HAlign h, VAlign v,
              const TextStyle& style);
// Draws `text` rotated 90 degrees counter-clockwise (reading bottom to top), centred on `center`.
// The box behind the text takes the colour `background` (the figure's background).
void DrawVerticalText(cv::Mat& image, const std::string& text, cv::Point center,
                      const TextStyle& style, const cv::Scalar& background);

// Anti-aliased line between points given with sub-pixel precision.
void DrawLine(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& color, int thickness);
// Anti-aliased open polyline through sub-pixel points.
void DrawPolyline(cv::Mat& image, const std::vector<cv::Point2d>& points, const cv::Scalar& color,
                  int thickness);
// Filled polygon blended over the image with opacity `alpha` in [0, 1].
void FillPolygonBlended(cv::Mat& image, const std::vector<cv::Point2d>& polygon,
                        const cv::Scalar& color, double alpha);
// Filled anti-aliased disc.
void DrawDisc(cv::Mat& image, cv::Point2d center, double radius, const cv::Scalar& color);

// InvalidArgument naming `field` unless 200 <= width <= 8000 and 150 <= height <= 8000.
absl::Status ValidateFigureSize(int width, int height, const char* field);

// Encodes `image` (non-empty, CV_8UC3 or CV_8UC1) as PNG and writes it to `path` through a
// temporary file renamed into place, so a reader never sees a half-written file. The path must
// end in ".png". InvalidArgument for a bad path or image; Internal when encoding fails;
// WriteFileAtomically's errors when writing does (the message names the path and the reason).
absl::Status WritePng(const cv::Mat& image, const std::string& path);
// Writes `bytes` to `path` through a temporary of its own beside it and a rename, so a reader
// sees the old file or the whole new one, never a partial write; the temporary is removed on
// failure. A symbolic link is followed: the file it names is replaced (or created), the link
// stays. FailedPrecondition "cannot write '<path>': <reason> (...)" when the directory is
// missing or not writable, or when `path` (or what its links name) is a directory, not a
// regular file (a device, a pipe, a socket) or an open file descriptor (/dev/stdout).
absl::Status WriteFileAtomically(const std::string& path, absl::string_view bytes);
// Whether a file can be created beside `path` as WriteFileAtomically(path, ...) creates its
// temporary: the same error ("cannot write '<path>': <reason>"), at once. For programs that
// write their output after a long run, so a typo in an output path fails before the run
// instead of after it. Probes with a name of its own and leaves nothing behind (an existing
// `path` and its temporary are untouched).
absl::Status CheckWritable(const std::string& path);
// CheckWritable for WritePng: also its InvalidArgument for a path not ending in ".png".
absl::Status CheckWritablePng(const std::string& path);

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_CANVAS_H_
