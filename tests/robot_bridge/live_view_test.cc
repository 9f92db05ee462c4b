// The --show live view (robot_bridge/live_view.h) on a fake camera: one CSV row per control
// step, live.png every `every` steps, the newest `phase_rollouts` joint trajectories kept for
// the phase plot, and options refused by name. (The bridge process test checks the files of a
// real lockstep run.)
#include "robot_bridge/live_view.h"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "tests/robot_bridge/fakes.h"
#include "tests/robot_bridge/test_dirs.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

std::string FreshDir(const std::string& name) {
  return testing_util::FreshTestDir("live_view", name);
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(LiveViewTest, OptionsAreRefusedByName) {
  LiveViewOptions o;
  EXPECT_THAT(o.Validate().message(), HasSubstr("--show: the directory is empty"));
  o.directory = FreshDir("options");
  o.every = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("--show_every is 0; need >= 1"));
  o.every = 1;
  o.trace_steps = 1;
  EXPECT_THAT(o.Validate().message(), HasSubstr("trace_steps 1 (need >= 2)"));
  o.trace_steps = 2;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_THAT(LiveView::Create(o, nullptr).status().message(), HasSubstr("no FrameTap"));
}

TEST(LiveViewTest, WritesEveryStepToTheCsvAndTheImageEveryNthWithTheStepsFrame) {
  ManualClock clock;
  cv::Mat frame(480, 640, CV_8UC3, cv::Scalar(128, 128, 128));
  cv::rectangle(frame, cv::Rect(300, 100, 40, 200), cv::Scalar(0, 0, 255), cv::FILLED);
  FakeCamera camera(&clock, absl::Milliseconds(33), frame);
  FrameTap tap(&camera);
  LiveViewOptions o;
  o.directory = FreshDir("steps");
  o.every = 5;
  o.trace_steps = 10;
  o.phase_rollouts = 2;
  absl::StatusOr<std::unique_ptr<LiveView>> view = LiveView::Create(o, &tap);
  ASSERT_TRUE(view.ok()) << view.status();
  int64_t sequence = 0;
  for (int rollout = 0; rollout < 3; ++rollout) {
    for (int step = 0; step < 6; ++step) {
      absl::StatusOr<Frame> f = tap.WaitForFrame(sequence, clock.Now() + absl::Seconds(1));
      ASSERT_TRUE(f.ok()) << f.status();
      sequence = f->sequence;
      StepRecord rec;
      rec.rollout_index = rollout;
      rec.step = step;
      rec.frame_sequence = f->sequence;
      rec.joint.position = -3.0 + 0.1 * step + rollout;
      rec.joint.velocity = 0.5 * step;
      rec.u = 0.25;
      rec.feedback.applied = 0.1 * step;
      rec.reward = 0.01 * rollout;
      ASSERT_TRUE((*view)->OnStep(rec, /*policy_version=*/7 + rollout).ok());
    }
    ASSERT_TRUE((*view)->OnRolloutEnd(rollout).ok());
  }
  EXPECT_EQ((*view)->images_written(), 3);  // 18 steps, every 5th
  EXPECT_EQ(ReadFile(o.directory + "/live.png").substr(0, 4), "\x89PNG");
  EXPECT_EQ(ReadFile(o.directory + "/phase.png").substr(0, 4), "\x89PNG");
  // The step's camera frame is in the top left corner: the red bar where it was drawn.
  const cv::Mat live = cv::imread(o.directory + "/live.png");
  ASSERT_FALSE(live.empty());
  EXPECT_EQ(live.at<cv::Vec3b>(200, 320), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(live.at<cv::Vec3b>(50, 100), cv::Vec3b(128, 128, 128));
  // The CSV: the header and one row per step, the joint as given.
  view->reset();  // closes (and flushes) the CSV
  const std::vector<std::string> lines =
      absl::StrSplit(ReadFile(o.directory + "/trajectories.csv"), '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 1u + 18u);
  EXPECT_EQ(lines[0], "rollout,step,policy_version,theta,theta_dot,u,torque,reward");
  EXPECT_EQ(lines[18], "2,5,9,-0.500000,2.500000,0.250000,0.500000,0.020000");
}

TEST(LiveViewTest, KeepsOnlyTheNewestPhaseRollouts) {
  ManualClock clock;
  FakeCamera camera(&clock, absl::Milliseconds(33), cv::Mat(480, 640, CV_8UC3, cv::Scalar::all(0)));
  FrameTap tap(&camera);
  LiveViewOptions o;
  o.directory = FreshDir("recent");
  o.phase_rollouts = 2;
  auto view = LiveView::Create(o, &tap);
  ASSERT_TRUE(view.ok()) << view.status();
  for (int rollout = 0; rollout < 3; ++rollout) {
    for (int step = 0; step < 4; ++step) {
      StepRecord rec;
      rec.rollout_index = rollout;
      rec.step = step;
      rec.joint.position = rollout + 0.01 * step;
      ASSERT_TRUE((*view)->OnStep(rec, 1).ok());
    }
  }
  const std::vector<JointTrajectory>& recent = (*view)->recent();
  ASSERT_EQ(recent.size(), 2u);
  EXPECT_EQ(recent[0].rollout_index, 1);
  EXPECT_EQ(recent[1].rollout_index, 2);
  ASSERT_EQ(recent[1].theta.size(), 4u);
  EXPECT_DOUBLE_EQ(recent[1].theta[3], 2.03);
}

}  // namespace
}  // namespace reps
