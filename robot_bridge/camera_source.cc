#include "robot_bridge/camera_source.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace reps {
namespace {

SourceKind ResolveKind(const OpenCvCameraOptions& o) {
  if (o.kind != SourceKind::kAuto) return o.kind;
  if (std::all_of(o.source.begin(), o.source.end(),
                  [](unsigned char c) { return std::isdigit(c) != 0; })) {
    return SourceKind::kDevice;
  }
  if (absl::StrContains(o.source, "://")) return SourceKind::kStream;
  return SourceKind::kFile;
}

const char* KindName(SourceKind k) {
  switch (k) {
    case SourceKind::kAuto: return "auto";
    case SourceKind::kDevice: return "device";
    case SourceKind::kFile: return "file";
    case SourceKind::kStream: return "stream";
  }
  return "?";
}

int Millis(absl::Duration d) {
  return static_cast<int>(std::min<int64_t>(absl::ToInt64Milliseconds(d), 1 << 30));
}

class OpenCvCaptureBackend : public CaptureBackend {
 public:
  bool Open(const std::string& source, SourceKind kind, int api,
            const std::vector<int>& params) override {
    const bool ok = kind == SourceKind::kDevice ? capture_.open(std::stoi(source), api, params)
                                                : capture_.open(source, api, params);
    return ok && capture_.isOpened();
  }
  bool Read(cv::Mat* image) override { return capture_.read(*image); }
  double Get(int property) override { return capture_.get(property); }
  bool Set(int property, double value) override { return capture_.set(property, value); }
  void Release() override { capture_.release(); }

 private:
  cv::VideoCapture capture_;
};

}  // namespace

std::unique_ptr<CaptureBackend> MakeOpenCvCaptureBackend() {
  return std::make_unique<OpenCvCaptureBackend>();
}

const char* CameraStateName(CameraState s) {
  switch (s) {
    case CameraState::kStreaming: return "streaming";
    case CameraState::kReconnecting: return "reconnecting";
    case CameraState::kEnded: return "ended";
    case CameraState::kFailed: return "failed";
    case CameraState::kStopped: return "stopped";
  }
  return "?";
}

absl::Status OpenCvCameraOptions::Validate() const {
  if (source.empty()) {
    return absl::InvalidArgumentError(
        "OpenCvCameraOptions.source is empty; give a device index, a video file or a URL");
  }
  if (kind == SourceKind::kDevice &&
      !std::all_of(source.begin(), source.end(),
                   [](unsigned char c) { return std::isdigit(c) != 0; })) {
    return absl::InvalidArgumentError(absl::StrCat("OpenCvCameraOptions.source is '", source,
                                                   "'; a device source must be an index"));
  }
  if (expected_width < 0 || expected_height < 0 ||
      (expected_width == 0) != (expected_height == 0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "OpenCvCameraOptions.expected_width x expected_height is ", expected_width, " x ",
        expected_height, "; both must be > 0, or both 0 to accept the first frame's size"));
  }
  if (!std::isfinite(fps) || !(fps > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("OpenCvCameraOptions.fps is ", fps, "; it must be finite and > 0"));
  }
  for (auto [name, d] : {std::pair<const char*, absl::Duration>{"open_timeout", open_timeout},
                         {"read_timeout", read_timeout},
                         {"no_frame_timeout", no_frame_timeout},
                         {"initial_backoff", initial_backoff},
                         {"max_backoff", max_backoff}}) {
    if (!(d > absl::ZeroDuration()) || d == absl::InfiniteDuration()) {
      return absl::InvalidArgumentError(absl::StrCat("OpenCvCameraOptions.", name, " is ",
                                                     absl::FormatDuration(d),
                                                     "; it must be finite and > 0"));
    }
  }
  if (initial_backoff > max_backoff) {
    return absl::InvalidArgumentError(absl::StrCat(
        "OpenCvCameraOptions.initial_backoff (", absl::FormatDuration(initial_backoff),
        ") exceeds max_backoff (", absl::FormatDuration(max_backoff), ")"));
  }
  if (!std::isfinite(backoff_multiplier) || backoff_multiplier < 1.0) {
    return absl::InvalidArgumentError(absl::StrCat("OpenCvCameraOptions.backoff_multiplier is ",
                                                   backoff_multiplier, "; it must be >= 1"));
  }
  if (max_reconnect_attempts < -1) {
    return absl::InvalidArgumentError(
        absl::StrCat("OpenCvCameraOptions.max_reconnect_attempts is ", max_reconnect_attempts,
                     "; it must be >= 0, or -1 for no limit"));
  }
  return absl::OkStatus();
}

OpenCvCamera::OpenCvCamera(const OpenCvCameraOptions& options, SourceKind kind, Clock* clock,
                           std::unique_ptr<CaptureBackend> backend)
    : options_(options),
      kind_(kind),
      clock_(clock),
      period_(absl::Seconds(1.0 / options.fps)),
      capture_(std::move(backend)),
      width_(options.expected_width),
      height_(options.expected_height) {}

absl::StatusOr<std::unique_ptr<OpenCvCamera>> OpenCvCamera::Open(
    const OpenCvCameraOptions& options, Clock* clock, std::unique_ptr<CaptureBackend> backend) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (clock == nullptr) return absl::InvalidArgumentError("OpenCvCamera::Open: clock is null");
  if (backend == nullptr) backend = MakeOpenCvCaptureBackend();
  std::unique_ptr<OpenCvCamera> cam(
      new OpenCvCamera(options, ResolveKind(options), clock, std::move(backend)));
  if (absl::Status s = cam->OpenCapture(); !s.ok()) return s;
  if (cam->kind_ == SourceKind::kFile) {
    // Fixed before the grabber starts (frame_period() is read by other threads unlocked).
    const double fps = cam->capture_->Get(cv::CAP_PROP_FPS);
    if (std::isfinite(fps) && fps > 0.0 && fps < 10000.0) cam->period_ = absl::Seconds(1.0 / fps);
    // A video's frame size is known now (before, a file of another size opened, every frame
    // was refused, and the bridge held until the file ended, then stopped as if the camera had
    // been lost).
    const double w = cam->capture_->Get(cv::CAP_PROP_FRAME_WIDTH);
    const double h = cam->capture_->Get(cv::CAP_PROP_FRAME_HEIGHT);
    if (w > 0 && h > 0 && options.expected_width > 0 && options.expected_height > 0 &&
        (static_cast<int>(w) != options.expected_width ||
         static_cast<int>(h) != options.expected_height)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "the video '", options.source, "' is ", static_cast<int>(w), "x", static_cast<int>(h),
          "; expected ", options.expected_width, "x", options.expected_height, " frames"));
    }
  }
  cam->grabber_ = std::thread([c = cam.get()] { c->GrabLoop(); });
  return cam;
}

OpenCvCamera::~OpenCvCamera() { Stop(); }

void OpenCvCamera::Stop() {
  {
    absl::MutexLock lock(&mu_);
    stop_ = true;
    stats_.state = CameraState::kStopped;
  }
  if (grabber_.joinable()) grabber_.join();
  capture_->Release();
}

CameraStats OpenCvCamera::stats() const {
  absl::MutexLock lock(&mu_);
  return stats_;
}

bool OpenCvCamera::stop_requested() const {
  absl::MutexLock lock(&mu_);
  return stop_;
}

void OpenCvCamera::SetError(const std::string& error) {
  absl::MutexLock lock(&mu_);
  stats_.last_error = error;
}

absl::Status OpenCvCamera::OpenCapture() {
  capture_->Release();
  const int api = options_.api_preference;
  std::vector<int> params;
  if (kind_ != SourceKind::kDevice && (api == cv::CAP_ANY || api == cv::CAP_FFMPEG)) {
    // Only FFmpeg honours these; other backends refuse to open when given them.
    params = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, Millis(options_.open_timeout),
              cv::CAP_PROP_READ_TIMEOUT_MSEC, Millis(options_.read_timeout)};
  }
  bool ok = false;
  std::string exception;
  try {
    ok = capture_->Open(options_.source, kind_, api, params);
  } catch (const cv::Exception& e) {
    ok = false;
    exception = absl::StrCat(": ", e.what());
  } catch (const std::exception& e) {
    ok = false;
    exception = absl::StrCat(": ", e.what());
  }
  if (!ok) {
    capture_->Release();
    const std::string error = absl::StrCat("could not open camera source '", options_.source,
                                           "' (", KindName(kind_), ", OpenCV api ", api, ")",
                                           exception);
    absl::MutexLock lock(&mu_);
    ++stats_.failed_opens;
    stats_.last_error = error;
    return absl::UnavailableError(error);
  }
  if (kind_ == SourceKind::kDevice) {
    if (width_ > 0) {
      capture_->Set(cv::CAP_PROP_FRAME_WIDTH, width_);
      capture_->Set(cv::CAP_PROP_FRAME_HEIGHT, height_);
    }
    capture_->Set(cv::CAP_PROP_FPS, options_.fps);
  }
  absl::MutexLock lock(&mu_);
  ++stats_.opens;
  return absl::OkStatus();
}

bool OpenCvCamera::SleepUntilOrStop(absl::Time t) {
  if (clock_->is_real_time()) {
    absl::MutexLock lock(&mu_);
    while (!stop_) {
      const absl::Duration left = t - clock_->Now();
      if (left <= absl::ZeroDuration()) break;
      mu_.AwaitWithTimeout(absl::Condition(&stop_), left);
    }
    return !stop_;
  }
  clock_->SleepUntil(t);
  return !stop_requested();
}

absl::Status OpenCvCamera::CheckFrame(const cv::Mat& img) {
  absl::MutexLock lock(&mu_);
  if (img.empty()) {
    ++stats_.rejected_empty;
    return absl::FailedPreconditionError(
        absl::StrCat("camera '", options_.source, "' returned an empty frame"));
  }
  if (img.type() != CV_8UC3) {
    ++stats_.rejected_format;
    return absl::FailedPreconditionError(absl::StrCat("camera '", options_.source,
                                                      "' returned OpenCV type ", img.type(),
                                                      "; expected 8-bit BGR"));
  }
  if (width_ == 0) {
    width_ = img.cols;
    height_ = img.rows;
  }
  if (img.cols != width_ || img.rows != height_) {
    ++stats_.rejected_size;
    return absl::FailedPreconditionError(absl::StrCat("camera '", options_.source,
                                                      "' returned a ", img.cols, "x", img.rows,
                                                      " frame; expected ", width_, "x",
                                                      height_));
  }
  return absl::OkStatus();
}

bool OpenCvCamera::Reconnect() {
  {
    absl::MutexLock lock(&mu_);
    ++stats_.reconnects;
    stats_.state = CameraState::kReconnecting;
  }
  capture_->Release();
  absl::Duration backoff = options_.initial_backoff;
  for (int failures = 0;;) {
    {
      absl::MutexLock lock(&mu_);
      stats_.last_backoff = backoff;
    }
    if (!SleepUntilOrStop(clock_->Now() + backoff)) return false;
    const absl::Status s = OpenCapture();
    if (s.ok()) {
      absl::MutexLock lock(&mu_);
      if (!stop_) stats_.state = CameraState::kStreaming;
      return true;
    }
    ++failures;
    if (options_.max_reconnect_attempts >= 0 && failures >= options_.max_reconnect_attempts) {
      absl::MutexLock lock(&mu_);
      if (!stop_) stats_.state = CameraState::kFailed;
      stats_.last_error = absl::StrCat("gave up after ", failures, " failed reconnects; last: ",
                                       s.message());
      return false;
    }
    backoff = std::min(backoff * options_.backoff_multiplier, options_.max_backoff);
  }
}

void OpenCvCamera::GrabLoop() {
  const bool pace = kind_ == SourceKind::kFile && options_.pace_file;
  absl::Time next_due = clock_->Now();
  absl::Time last_good = clock_->Now();
  while (!stop_requested()) {
    if (pace) {
      if (!SleepUntilOrStop(next_due)) break;
      // Absolute schedule; after a stall skip the missed slots instead of bursting through them.
      next_due += period_;
      const absl::Time now = clock_->Now();
      if (now > next_due) next_due = now;
    }
    cv::Mat img;
    bool ok = false;
    try {
      ok = capture_->Read(&img);
    } catch (const cv::Exception& e) {
      ok = false;
      SetError(absl::StrCat("camera '", options_.source, "' read failed: ", e.what()));
    }
    const absl::Time now = clock_->Now();
    if (!ok) {
      if (kind_ == SourceKind::kFile) {
        bool looped = false;
        if (options_.loop_file && stats().frames > 0) looped = OpenCapture().ok();
        if (looped) {
          if (pace) next_due -= period_;  // the slot the failed read used goes to frame 1
          continue;
        }
        absl::MutexLock lock(&mu_);
        if (!stop_) stats_.state = CameraState::kEnded;
        break;
      }
      {
        absl::MutexLock lock(&mu_);
        ++stats_.read_failures;
      }
      if (now - last_good >= options_.no_frame_timeout) {
        if (!Reconnect()) break;
        last_good = clock_->Now();
      } else if (!SleepUntilOrStop(now + period_ / 2)) {  // no busy spin on a dead device
        break;
      }
      continue;
    }
    if (absl::Status s = CheckFrame(img); !s.ok()) {
      SetError(std::string(s.message()));
      if (kind_ == SourceKind::kFile) continue;
      if (now - last_good >= options_.no_frame_timeout) {
        if (!Reconnect()) break;
        last_good = clock_->Now();
      } else if (!SleepUntilOrStop(now + period_ / 2)) {
        break;
      }
      continue;
    }
    if (img.u == nullptr) img = img.clone();  // never publish a view of the backend's buffer
    last_good = now;
    absl::MutexLock lock(&mu_);
    latest_ = Frame{std::move(img), now, latest_.sequence + 1};
    ++stats_.frames;
    if (!stop_) stats_.state = CameraState::kStreaming;
  }
}

absl::StatusOr<Frame> OpenCvCamera::WaitForFrame(int64_t after_sequence, absl::Time deadline) {
  absl::MutexLock lock(&mu_);
  auto ready = [this, after_sequence]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return stop_ || latest_.sequence > after_sequence || stats_.state == CameraState::kEnded ||
           stats_.state == CameraState::kFailed;
  };
  if (!ready()) {
    // A real-time bound even on a ManualClock: the grabber is a real thread.
    const absl::Duration timeout = deadline - clock_->Now();
    if (timeout > absl::ZeroDuration()) mu_.AwaitWithTimeout(absl::Condition(&ready), timeout);
  }
  if (stop_) {
    return absl::CancelledError(absl::StrCat("camera '", options_.source, "' is stopped"));
  }
  if (latest_.sequence > after_sequence) return latest_;
  const std::string detail =
      stats_.last_error.empty() ? "" : absl::StrCat("; last error: ", stats_.last_error);
  if (stats_.state == CameraState::kFailed) {
    return absl::UnavailableError(
        absl::StrCat("camera '", options_.source, "' has failed", detail));
  }
  if (stats_.state == CameraState::kEnded) {
    return absl::OutOfRangeError(absl::StrCat("video '", options_.source, "' ended after ",
                                              stats_.frames, " good frames", detail));
  }
  return absl::DeadlineExceededError(absl::StrCat(
      "no frame after #", after_sequence, " from camera '", options_.source, "' by the deadline (",
      CameraStateName(stats_.state), ")", detail));
}

}  // namespace reps
