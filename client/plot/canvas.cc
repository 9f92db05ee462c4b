#include "client/plot/canvas.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdint>
#include <cstring>

#include "absl/status/statusor.h"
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

std::string AsciiText(absl::string_view text) {
  // The few non-ASCII signs this project's labels use, spelled as its ASCII text spells them.
  static const std::pair<const char*, const char*> kSpelled[] = {
      {"\u03b5", "eps"},  {"\u03b7", "eta"},   {"\u03b8", "theta"},  {"\u03c3", "sigma"},
      {"\u03c0", "pi"},   {"\u03b3", "gamma"}, {"\u03bb", "lambda"}, {"\u03bc", "u"},
      {"\u00b5", "u"},    {"\u00b1", "+-"},    {"\u2212", "-"},      {"\u2013", "-"},
      {"\u2014", "-"},    {"\u00d7", "x"},     {"\u00b7", "*"},      {"\u2264", "<="},
      {"\u2265", ">="},   {"\u2192", "->"},    {"\u2190", "<-"},     {"\u00b2", "^2"},
      {"\u00b0", " deg"}, {"\u2026", "..."},   {"\u2248", "~"},      {"\u0394", "delta "},
      {"\u221e", "inf"},  {"\u2019", "'"},     {"\u201c", "\""},     {"\u201d", "\""}};
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c < 0x80) {
      out.push_back(static_cast<char>(c));
      ++i;
      continue;
    }
    bool spelled = false;
    for (const auto& [sign, ascii] : kSpelled) {
      if (absl::StartsWith(text.substr(i), sign)) {
        out += ascii;
        i += std::strlen(sign);
        spelled = true;
        break;
      }
    }
    if (spelled) continue;
    // Any other sign: one '?' for the whole UTF-8 sequence (a lead byte and its continuation
    // bytes), not one per byte.
    out.push_back('?');
    ++i;
    while (i < text.size() && (static_cast<unsigned char>(text[i]) & 0xC0) == 0x80) ++i;
  }
  return out;
}

cv::Size TextSize(const std::string& text, const TextStyle& style) {
  int baseline = 0;
  cv::Size size =
      cv::getTextSize(AsciiText(text), style.font, style.scale, style.thickness, &baseline);
  return cv::Size(size.width, size.height + baseline);
}

std::string Ellipsize(const std::string& text, const TextStyle& style, int max_width) {
  std::string cut = AsciiText(text);
  if (TextSize(cut, style).width <= max_width) return cut;
  while (!cut.empty() && TextSize(cut + "...", style).width > max_width) cut.pop_back();
  return cut + "...";
}

std::pair<std::string, TextStyle> FitText(const std::string& text, const TextStyle& style,
                                          int max_width) {
  const std::string ascii = AsciiText(text);
  const int width = TextSize(ascii, style).width;
  if (width <= max_width || ascii.empty()) return {ascii, style};
  // Text width is not exactly proportional to the scale (rounding, the stroke's thickness):
  // step down from the proportional guess until it fits or reaches 60 %.
  TextStyle fitted = style;
  const double floor = 0.6 * style.scale;
  fitted.scale = std::max(floor, style.scale * max_width / width);
  while (TextSize(ascii, fitted).width > max_width && fitted.scale > floor) {
    fitted.scale = std::max(floor, fitted.scale * 0.97);
  }
  return {Ellipsize(ascii, fitted, max_width), fitted};
}

void DrawText(cv::Mat& image, const std::string& utf8, cv::Point anchor, HAlign h, VAlign v,
              const TextStyle& style) {
  const std::string text = AsciiText(utf8);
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

namespace {

// The device of /proc's file system (or an impossible one if there is none).
dev_t ProcDevice() {
  static const dev_t device = [] {
    struct stat st;
    return stat("/proc/self", &st) == 0 ? st.st_dev : static_cast<dev_t>(-1);
  }();
  return device;
}

// `name` in `target`'s folder (`name` itself when `target` has none): where a link's relative
// target lies, and where this writer's files of its own go, short names so that a target whose
// name is near the file system's limit can still be written (before, "<target>.<pid>.<n>.tmp").
std::string BesideTarget(const std::string& target, absl::string_view name) {
  const std::size_t slash = target.find_last_of('/');
  return slash == std::string::npos ? std::string(name)
                                    : absl::StrCat(target.substr(0, slash + 1), name);
}

// What a write to `path` replaces: `path` itself, or, through its symbolic links (before, the
// rename replaced the link itself and the file it named kept its old content), the file they
// name, which need not exist yet. FailedPrecondition "cannot write '<path>': ..." for a
// directory, something that is not a regular file (a device, a pipe: before, the rename
// replaced /dev/full or a FIFO with an ordinary file), a link to an open file descriptor
// (/dev/stdout, /proc/self/fd/N: renaming onto what it names would cut a shell's redirection
// off its file), or a loop of links.
absl::StatusOr<std::string> OutputTarget(const std::string& path) {
  const auto refuse = [&path](const std::string& hop, absl::string_view what) {
    return absl::FailedPreconditionError(absl::StrCat(
        "cannot write '", path, "': ", hop == path ? "" : absl::StrCat("it links to '", hop, "', "),
        what));
  };
  std::string p = path;
  for (int hop = 0; hop < 40; ++hop) {
    struct stat st;
    if (lstat(p.c_str(), &st) != 0) return p;  // nothing there yet: the write creates it
    if (S_ISREG(st.st_mode) && st.st_dev != ProcDevice()) return p;
    if (S_ISDIR(st.st_mode)) return refuse(p, "Is a directory");
    if (!S_ISLNK(st.st_mode)) {
      const char* kind = S_ISREG(st.st_mode)    ? "a file of /proc"
                         : S_ISCHR(st.st_mode)  ? "a character device"
                         : S_ISBLK(st.st_mode)  ? "a block device"
                         : S_ISFIFO(st.st_mode) ? "a named pipe"
                         : S_ISSOCK(st.st_mode) ? "a socket"
                                                : "not a file";
      return refuse(p, absl::StrCat(kind, ", not a regular file; give a file's path"));
    }
    // A link on /proc's file system (/proc/self/fd/N, and /dev/stdout or /dev/fd/N, whose path
    // leads there) names an open descriptor: judged by the device, not the name (before, by the
    // prefix "/proc/", which /dev/fd/3 passed).
    if (st.st_dev == ProcDevice()) {
      return refuse(p, "an open file descriptor, not a file; give a file's path");
    }
    char buf[4096];
    const ssize_t n = readlink(p.c_str(), buf, sizeof buf);
    if (n < 0) return refuse(p, absl::StrCat("cannot read the link: ", std::strerror(errno)));
    if (n == static_cast<ssize_t>(sizeof buf)) return refuse(p, "the link's target is too long");
    const std::string target(buf, static_cast<std::size_t>(n));
    // A relative target is relative to the link's folder.
    p = !target.empty() && target[0] == '/' ? target : BesideTarget(p, target);
  }
  return refuse(path, "Too many levels of symbolic links");
}

}  // namespace

absl::Status CheckWritable(const std::string& path) {
  absl::StatusOr<std::string> target = OutputTarget(path);
  if (!target.ok()) return target.status();
  // A name of its own (O_EXCL), so that a writer's temporary in the same place is left alone.
  const std::string probe = BesideTarget(*target, absl::StrCat(".reps-check-", getpid()));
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
  absl::StatusOr<std::string> target = OutputTarget(path);
  if (!target.ok()) return target.status();
  // A temporary of this process's own (O_EXCL; before, every writer used "<path>.tmp", so two
  // runs writing one path overwrote each other's temporary), created as a new file would be
  // (0666 less the umask), or with the mode of the file it replaces.
  static std::atomic<uint64_t> serial{0};
  const std::string tmp =
      BesideTarget(*target, absl::StrCat(".reps-", getpid(), "-", serial++, ".tmp"));
  const int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("cannot write '", path, "': ", std::strerror(errno)));
  }
  struct stat old;
  if (stat(target->c_str(), &old) == 0) fchmod(fd, old.st_mode & 07777);
  const char* p = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string reason = n < 0 ? std::strerror(errno) : "nothing written";
      close(fd);
      unlink(tmp.c_str());
      return absl::InternalError(
          absl::StrCat("cannot write '", path, "': writing '", tmp, "' failed: ", reason));
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  if (close(fd) != 0) {
    const std::string reason = std::strerror(errno);
    unlink(tmp.c_str());
    return absl::InternalError(
        absl::StrCat("cannot write '", path, "': writing '", tmp, "' failed: ", reason));
  }
  if (std::rename(tmp.c_str(), target->c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    unlink(tmp.c_str());
    return absl::FailedPreconditionError(absl::StrCat("cannot write '", path, "': ", reason,
                                                      " (renaming '", tmp, "' onto it)"));
  }
  return absl::OkStatus();
}

}  // namespace plot
}  // namespace reps
