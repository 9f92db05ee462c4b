#include "robot_bridge/camera_source.h"

#include <unistd.h>

#include <cstdio>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "opencv2/videoio.hpp"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr int kWidth = 160, kHeight = 120, kFrames = 12;
constexpr double kFps = 30.0;

// Frame i of the test video: black with a white 10-pixel square at x = 12 i.
cv::Mat TestImage(int i) {
  cv::Mat img(kHeight, kWidth, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::rectangle(img, cv::Rect(12 * i, 50, 10, 10), cv::Scalar(255, 255, 255), cv::FILLED);
  return img;
}

// Which test frame an (MJPG-decoded) image is: the column of the bright square.
int FrameIndexOf(const cv::Mat& img) {
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  cv::Point max_loc;
  cv::Mat row = grey.row(55);
  cv::minMaxLoc(row, nullptr, nullptr, nullptr, &max_loc);
  return max_loc.x / 12;
}

std::string WriteTestVideo(const std::string& name) {
  const std::string path = absl::StrCat(::testing::TempDir(), "/", name, "_", getpid(), ".avi");
  cv::VideoWriter writer(path, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                         kFps, cv::Size(kWidth, kHeight));
  EXPECT_TRUE(writer.isOpened()) << path;
  for (int i = 0; i < kFrames; ++i) writer.write(TestImage(i));
  writer.release();
  return path;
}

OpenCvCameraOptions FileOptions(const std::string& path) {
  OpenCvCameraOptions o;
  o.source = path;
  o.expected_width = kWidth;
  o.expected_height = kHeight;
  return o;
}

// Reads until the source reports an error; returns the frames seen and that error.
std::vector<Frame> Drain(OpenCvCamera& cam, Clock& clock, absl::Status* end) {
  std::vector<Frame> frames;
  int64_t last = 0;
  for (;;) {
    absl::StatusOr<Frame> f = cam.WaitForFrame(last, clock.Now() + absl::Seconds(20));
    if (!f.ok()) {
      *end = f.status();
      return frames;
    }
    last = f->sequence;
    frames.push_back(*std::move(f));
  }
}

TEST(OpenCvCameraOptionsTest, RejectsBadValuesNamingTheField) {
  OpenCvCameraOptions o;
  EXPECT_THAT(o.Validate().message(), HasSubstr("source is empty"));
  o.source = "0";
  EXPECT_TRUE(o.Validate().ok());
  o.expected_width = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("expected_width x expected_height is 0 x 480"));
  o = {};
  o.source = "x.avi";
  o.fps = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("fps is 0"));
  o = {};
  o.source = "x.avi";
  o.initial_backoff = absl::Seconds(10);
  EXPECT_THAT(o.Validate().message(), HasSubstr("initial_backoff (10s) exceeds max_backoff"));
  o = {};
  o.source = "cam";
  o.kind = SourceKind::kDevice;
  EXPECT_THAT(o.Validate().message(), HasSubstr("must be an index"));
}

TEST(OpenCvCameraTest, MissingFileFailsToOpenNamingThePath) {
  OpenCvCameraOptions o = FileOptions("/nonexistent/dir/video.avi");
  o.api_preference = cv::CAP_FFMPEG;
  auto cam = OpenCvCamera::Open(o);
  ASSERT_FALSE(cam.ok());
  EXPECT_EQ(cam.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(cam.status().message(), HasSubstr("'/nonexistent/dir/video.avi' (file"));
}

TEST(OpenCvCameraTest, ReplaysAFileInOrderAtItsFrameRate) {
  const std::string path = WriteTestVideo("replay");
  ManualClock clock;
  const absl::Time start = clock.Now();
  auto cam = OpenCvCamera::Open(FileOptions(path), &clock);
  ASSERT_TRUE(cam.ok()) << cam.status();
  EXPECT_EQ((*cam)->frame_period(), absl::Seconds(1.0 / kFps));
  absl::Status end;
  const std::vector<Frame> frames = Drain(**cam, clock, &end);
  EXPECT_EQ(end.code(), absl::StatusCode::kOutOfRange) << end;
  EXPECT_THAT(end.message(), HasSubstr("ended after 12 good frames"));
  ASSERT_FALSE(frames.empty());
  int64_t prev = 0;
  for (const Frame& f : frames) {
    EXPECT_GT(f.sequence, prev);
    prev = f.sequence;
    ASSERT_EQ(f.image.size(), cv::Size(kWidth, kHeight));
    EXPECT_EQ(f.image.type(), CV_8UC3);
    // Paced on an absolute schedule: frame n arrives at start + (n - 1) / fps exactly.
    EXPECT_EQ(f.timestamp - start, (f.sequence - 1) * absl::Seconds(1.0 / kFps));
    EXPECT_EQ(FrameIndexOf(f.image), f.sequence - 1);
  }
  EXPECT_EQ(frames.back().sequence, kFrames);
  const CameraStats stats = (*cam)->stats();
  EXPECT_EQ(stats.frames, kFrames);
  EXPECT_EQ(stats.state, CameraState::kEnded);
  std::remove(path.c_str());
}

TEST(OpenCvCameraTest, KeepsOnlyTheNewestFrame) {
  const std::string path = WriteTestVideo("newest");
  ManualClock clock;
  OpenCvCameraOptions o = FileOptions(path);
  o.pace_file = false;
  auto cam = OpenCvCamera::Open(o, &clock);
  ASSERT_TRUE(cam.ok()) << cam.status();
  // Wait for the end of the file, then ask for anything newer than #0: the newest comes back.
  absl::Status end;
  Drain(**cam, clock, &end);
  ASSERT_EQ(end.code(), absl::StatusCode::kOutOfRange);
  absl::StatusOr<Frame> f = (*cam)->WaitForFrame(0, clock.Now());
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->sequence, kFrames);
  EXPECT_EQ(FrameIndexOf(f->image), kFrames - 1);
  std::remove(path.c_str());
}

// A video of another size is refused when it is opened (before, it opened, every frame was
// refused, and the bridge held until the file ended, then stopped as if the camera were lost).
TEST(OpenCvCameraTest, RefusesAVideoOfTheWrongSizeWhenOpened) {
  const std::string path = WriteTestVideo("size");
  ManualClock clock;
  OpenCvCameraOptions o = FileOptions(path);
  o.expected_width = 640;
  o.expected_height = 480;
  o.pace_file = false;
  auto cam = OpenCvCamera::Open(o, &clock);
  EXPECT_EQ(cam.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(cam.status().message(), HasSubstr("is 160x120; expected 640x480 frames"));
  std::remove(path.c_str());
}



TEST(OpenCvCameraTest, AcceptsTheFirstFramesSizeWhenNoneIsExpected) {
  const std::string path = WriteTestVideo("anysize");
  ManualClock clock;
  OpenCvCameraOptions o = FileOptions(path);
  o.expected_width = o.expected_height = 0;
  o.pace_file = false;
  auto cam = OpenCvCamera::Open(o, &clock);
  ASSERT_TRUE(cam.ok()) << cam.status();
  absl::Status end;
  Drain(**cam, clock, &end);
  EXPECT_EQ((*cam)->stats().frames, kFrames);
  std::remove(path.c_str());
}

TEST(OpenCvCameraTest, LoopsAFileWhenAsked) {
  const std::string path = WriteTestVideo("loop");
  ManualClock clock;
  OpenCvCameraOptions o = FileOptions(path);
  o.loop_file = true;
  auto cam = OpenCvCamera::Open(o, &clock);
  ASSERT_TRUE(cam.ok()) << cam.status();
  int64_t last = 0;
  while (last <= 2 * kFrames) {
    absl::StatusOr<Frame> f = (*cam)->WaitForFrame(last, clock.Now() + absl::Seconds(20));
    ASSERT_TRUE(f.ok()) << f.status();
    EXPECT_EQ(FrameIndexOf(f->image), (f->sequence - 1) % kFrames);
    last = f->sequence;
  }
  EXPECT_GE((*cam)->stats().opens, 3);
  (*cam)->Stop();
  EXPECT_EQ((*cam)->WaitForFrame(last, clock.Now()).status().code(),
            absl::StatusCode::kCancelled);
  std::remove(path.c_str());
}

// A scripted capture: each Open() pops the next open result; each Read() pops the next read
// step (a good frame, "success" with an empty image as from an unplugged camera, or failure).
class ScriptedBackend : public CaptureBackend {
 public:
  enum Step { kGood, kEmpty, kFail };
  struct Script {
    std::vector<bool> opens;   // result of each Open(); later opens fail
    std::vector<Step> reads;   // later reads fail
  };
  explicit ScriptedBackend(Script* s) : s_(s) {}
  bool Open(const std::string&, SourceKind, int, const std::vector<int>&) override {
    if (next_open_ >= s_->opens.size()) return false;
    return s_->opens[next_open_++];
  }
  bool Read(cv::Mat* image) override {
    const Step step = next_read_ < s_->reads.size() ? s_->reads[next_read_++] : kFail;
    if (step == kFail) return false;
    *image = step == kGood ? TestImage(static_cast<int>(next_read_ % kFrames)) : cv::Mat();
    return true;
  }
  double Get(int) override { return 0.0; }
  bool Set(int, double) override { return true; }
  void Release() override {}

 private:
  Script* s_;
  size_t next_open_ = 0, next_read_ = 0;
};

OpenCvCameraOptions StreamOptions() {
  OpenCvCameraOptions o;
  o.source = "rtsp://camera.invalid/stream";
  o.expected_width = kWidth;
  o.expected_height = kHeight;
  o.max_reconnect_attempts = 3;
  o.initial_backoff = absl::Milliseconds(100);
  o.backoff_multiplier = 2.0;
  o.no_frame_timeout = absl::Seconds(1);
  return o;
}

// A source whose size is not known when it opens (a device, a stream) has each frame of another
// size refused and counted.
TEST(OpenCvCameraTest, RejectsFramesOfTheWrongSize) {
  ScriptedBackend::Script script;
  script.opens = {true};
  script.reads.assign(5, ScriptedBackend::kGood);  // 160 x 120 frames, then failures
  ManualClock clock;
  OpenCvCameraOptions o = StreamOptions();
  o.expected_width = 640;
  o.expected_height = 480;
  auto cam = OpenCvCamera::Open(o, &clock, std::make_unique<ScriptedBackend>(&script));
  ASSERT_TRUE(cam.ok()) << cam.status();
  absl::Status end;
  EXPECT_TRUE(Drain(**cam, clock, &end).empty());
  EXPECT_EQ((*cam)->stats().rejected_size, 5);
  EXPECT_EQ((*cam)->stats().frames, 0);
}

TEST(OpenCvCameraTest, UnpluggedCamerasEmptyFramesAreRejectedThenItReconnectsAndGivesUp) {
  ScriptedBackend::Script script;
  script.opens = {true};  // the first open works, every reconnect fails
  script.reads.assign(5, ScriptedBackend::kGood);
  script.reads.resize(5 + 1000, ScriptedBackend::kEmpty);  // read() "succeeds" with nothing
  ManualClock clock;
  const absl::Time t0 = clock.Now();
  auto cam =
      OpenCvCamera::Open(StreamOptions(), &clock, std::make_unique<ScriptedBackend>(&script));
  ASSERT_TRUE(cam.ok()) << cam.status();
  absl::Status end;
  const std::vector<Frame> frames = Drain(**cam, clock, &end);
  for (const Frame& f : frames) EXPECT_FALSE(f.image.empty());
  EXPECT_EQ(end.code(), absl::StatusCode::kUnavailable) << end;
  EXPECT_THAT(end.message(), HasSubstr("gave up after 3 failed reconnects"));
  EXPECT_THAT(end.message(), HasSubstr("rtsp://camera.invalid/stream"));
  const CameraStats stats = (*cam)->stats();
  EXPECT_EQ(stats.state, CameraState::kFailed);
  EXPECT_EQ(stats.frames, 5);
  // One empty frame every half frame period until the 1 s watchdog fires.
  const absl::Duration half_period = absl::Seconds(1.0 / 30.0) / 2;
  absl::Duration watchdog_fired;
  int64_t empties = 1;
  while (watchdog_fired < absl::Seconds(1)) {
    watchdog_fired += half_period;
    ++empties;
  }
  EXPECT_EQ(stats.rejected_empty, empties);
  EXPECT_EQ(stats.reconnects, 1);
  EXPECT_EQ(stats.failed_opens, 3);
  EXPECT_EQ(stats.last_backoff, absl::Milliseconds(400));  // 100, 200, 400 ms
  EXPECT_EQ(clock.Now() - t0, watchdog_fired + absl::Milliseconds(700));
}

TEST(OpenCvCameraTest, DroppedStreamComesBackAndSequenceNumbersContinue) {
  ScriptedBackend::Script script;
  script.opens = {true, false, true};  // drop, one failed reopen, then back
  for (int i = 0; i < 3; ++i) script.reads.push_back(ScriptedBackend::kGood);
  for (int i = 0; i < 100; ++i) script.reads.push_back(ScriptedBackend::kFail);
  // Then good frames for as long as the test reads.
  for (int i = 0; i < 100000; ++i) script.reads.push_back(ScriptedBackend::kGood);
  ManualClock clock;
  OpenCvCameraOptions o = StreamOptions();
  o.max_reconnect_attempts = -1;
  auto cam = OpenCvCamera::Open(o, &clock, std::make_unique<ScriptedBackend>(&script));
  ASSERT_TRUE(cam.ok()) << cam.status();
  int64_t last = 0;
  while (last < 7) {  // 3 frames before the drop, 4 or more after
    absl::StatusOr<Frame> f = (*cam)->WaitForFrame(last, clock.Now() + absl::Seconds(20));
    ASSERT_TRUE(f.ok()) << f.status();
    ASSERT_GT(f->sequence, last);  // numbering continues across the reconnect
    last = f->sequence;
  }
  (*cam)->Stop();
  const CameraStats stats = (*cam)->stats();
  EXPECT_EQ(stats.reconnects, 1);
  EXPECT_EQ(stats.failed_opens, 1);
  EXPECT_EQ(stats.opens, 2);
  EXPECT_EQ(stats.last_backoff, absl::Milliseconds(200));
  EXPECT_EQ(stats.read_failures, 100);
}

}  // namespace
}  // namespace reps
