// Camera frames for the bridge. CameraSource is the interface the control loop reads: the newest
// frame with its arrival time (on the source's steady Clock) and a sequence number that grows by
// one per frame the source produced, so the reader sees both staleness (timestamp) and frames it
// never got to (sequence gaps). OpenCvCamera reads a device index, a video file or a stream URL
// through cv::VideoCapture on its own grabber thread, which keeps only the newest frame, checks
// every frame (VideoCapture::read() can report success with an empty image on an unplugged
// camera), reconnects with exponential backoff, and can replay a file at the file's frame rate.
// Implementations are thread-safe: WaitForFrame may be called from any thread.
#ifndef REPS_ROBOT_BRIDGE_CAMERA_SOURCE_H_
#define REPS_ROBOT_BRIDGE_CAMERA_SOURCE_H_

#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "opencv2/core.hpp"
#include "opencv2/videoio.hpp"
#include "robot_bridge/clock.h"

namespace reps {

struct Frame {
  cv::Mat image;         // 8-bit BGR (CV_8UC3). Shared by reference: readers must not write to it.
  absl::Time timestamp;  // arrival time on the source's clock (steady)
  int64_t sequence = 0;  // 1, 2, 3, ... per frame produced by the source
};

class CameraSource {
 public:
  virtual ~CameraSource() = default;

  // The newest frame whose sequence is > after_sequence, waiting until `deadline` (on the
  // source's clock) for one. Errors: DeadlineExceeded if none came in time; OutOfRange once a
  // finite source (a file) has ended and no newer frame is left; Unavailable if the source has
  // failed for good; Cancelled after Stop(). Messages name the source.
  virtual absl::StatusOr<Frame> WaitForFrame(int64_t after_sequence, absl::Time deadline) = 0;

  // The nominal time between frames (1 / fps): the basis of staleness checks and deadlines.
  virtual absl::Duration frame_period() const = 0;
};

enum class SourceKind {
  kAuto,    // digits only: a device index; contains "://": a stream URL; otherwise a file path
  kDevice,  // open(index)
  kFile,    // finite: ends (or loops); not reconnected
  kStream,  // live: a failing read or open is retried with backoff
};

// The slice of cv::VideoCapture the grabber uses: the production backend wraps one; tests script
// failures (an unplugged camera, a stream that drops) through a fake. Used by one thread.
class CaptureBackend {
 public:
  virtual ~CaptureBackend() = default;
  // kind is never kAuto; params are cv::VideoCapture open parameters (may be empty).
  virtual bool Open(const std::string& source, SourceKind kind, int api,
                    const std::vector<int>& params) = 0;
  virtual bool Read(cv::Mat* image) = 0;
  virtual double Get(int property) = 0;
  virtual bool Set(int property, double value) = 0;
  virtual void Release() = 0;
};
std::unique_ptr<CaptureBackend> MakeOpenCvCaptureBackend();

struct OpenCvCameraOptions {
  std::string source;               // "0", "/path/video.avi", "rtsp://host/stream"
  SourceKind kind = SourceKind::kAuto;
  int api_preference = cv::CAP_ANY;  // cv::VideoCaptureAPIs
  // Every frame must have this size; 0 x 0 accepts the size of the first good frame.
  int expected_width = 640;
  int expected_height = 480;
  // Frame rate requested from a device, used for a file that reports none, and the nominal
  // rate (frame_period()) of devices and streams. Files use their own reported rate.
  double fps = 30.0;
  // Handed to FFmpeg (the only backend that honours them) for files and streams; for other
  // backends the watchdog below and the reader's staleness check bound the wait instead.
  absl::Duration open_timeout = absl::Seconds(5);
  absl::Duration read_timeout = absl::Seconds(1);
  // Watchdog: a live source that gives no good frame for this long is reopened.
  absl::Duration no_frame_timeout = absl::Seconds(1);
  absl::Duration initial_backoff = absl::Milliseconds(100);
  absl::Duration max_backoff = absl::Seconds(5);
  double backoff_multiplier = 2.0;
  int max_reconnect_attempts = -1;  // consecutive failed opens before giving up; -1: never give up
  bool pace_file = true;            // replay a file at its frame rate (absolute schedule)
  bool loop_file = false;           // start a file again when it ends

  // Non-empty source; sizes >= 0 and both or neither zero; fps finite > 0; timeouts > 0;
  // initial_backoff <= max_backoff; backoff_multiplier >= 1; max_reconnect_attempts >= -1.
  absl::Status Validate() const;
};

enum class CameraState { kStreaming, kReconnecting, kEnded, kFailed, kStopped };
const char* CameraStateName(CameraState s);

struct CameraStats {
  CameraState state = CameraState::kStreaming;
  int64_t frames = 0;             // good frames published
  int64_t read_failures = 0;      // read() returned false
  int64_t rejected_empty = 0;     // read() said success but the image was empty
  int64_t rejected_format = 0;    // not 8-bit BGR
  int64_t rejected_size = 0;      // not the expected size
  int64_t opens = 0;              // successful opens (the first included)
  int64_t failed_opens = 0;       // all failed open attempts
  int64_t reconnects = 0;         // times a live source was released to be reopened
  absl::Duration last_backoff = absl::ZeroDuration();
  std::string last_error;
};

class OpenCvCamera : public CameraSource {
 public:
  // Validates, opens the source once (an error names it if that fails), then starts the grabber.
  // `clock` must outlive the camera; a ManualClock makes pacing and backoff instantaneous (tests)
  // while WaitForFrame still bounds its wait in real time by deadline - clock->Now().
  // `backend` defaults to cv::VideoCapture.
  static absl::StatusOr<std::unique_ptr<OpenCvCamera>> Open(
      const OpenCvCameraOptions& options, Clock* clock = RealClock(),
      std::unique_ptr<CaptureBackend> backend = nullptr);
  ~OpenCvCamera() override;  // Stop()

  absl::StatusOr<Frame> WaitForFrame(int64_t after_sequence, absl::Time deadline) override;
  absl::Duration frame_period() const override { return period_; }

  // Ends the grabber thread (it may take up to one blocked read to notice). Idempotent.
  void Stop();
  CameraStats stats() const;

 private:
  OpenCvCamera(const OpenCvCameraOptions& options, SourceKind kind, Clock* clock,
               std::unique_ptr<CaptureBackend> backend);

  absl::Status OpenCapture();  // grabber thread (or Open() before it starts)
  void GrabLoop();
  // Reopens a live source with backoff; false when giving up or stopping.
  bool Reconnect();
  // Sleeps on the clock until t or Stop(); false if stopped.
  bool SleepUntilOrStop(absl::Time t);
  absl::Status CheckFrame(const cv::Mat& img);  // updates the rejection counters
  void SetError(const std::string& error) ABSL_LOCKS_EXCLUDED(mu_);
  bool stop_requested() const ABSL_LOCKS_EXCLUDED(mu_);

  const OpenCvCameraOptions options_;
  const SourceKind kind_;
  Clock* const clock_;
  absl::Duration period_;  // fixed before the grabber starts
  std::unique_ptr<CaptureBackend> capture_;  // grabber thread only (after Open() returns)
  int width_ = 0, height_ = 0;  // expected size; grabber thread only

  mutable absl::Mutex mu_;
  Frame latest_ ABSL_GUARDED_BY(mu_);
  CameraStats stats_ ABSL_GUARDED_BY(mu_);
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  std::thread grabber_;
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_CAMERA_SOURCE_H_
