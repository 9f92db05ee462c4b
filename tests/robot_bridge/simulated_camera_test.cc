// SimulatedCamera timing on the manual clock, and the lockstep rig under the real control loop.
#include "robot_bridge/simulated_camera.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/runtime/gaussian_policy.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/rollout_buffer.h"
#include "tests/robot_bridge/fakes.h"
#include "tests/robot_bridge/test_dirs.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;
const absl::Duration kPeriod = absl::Seconds(1.0 / 30.0);

SimulatedRig MakeRig(SimulatedCameraOptions camera = {}) {
  absl::StatusOr<SimulatedRig> rig = MakeSimulatedRig({}, camera, /*lockstep=*/true);
  EXPECT_TRUE(rig.ok()) << rig.status();
  return *std::move(rig);
}

TEST(SimulatedCameraTest, FramesArriveInOrderOnAJitteredThirtyHertzGridAndTheClockFollows) {
  SimulatedCameraOptions o;
  o.render = false;  // timing only
  SimulatedRig rig = MakeRig(o);
  const absl::Time origin = rig.clock->Now();
  std::vector<double> deviation_ms, control_interval_ms;
  absl::Time last;
  for (int64_t k = 1; k <= 600; ++k) {
    absl::StatusOr<Frame> f = rig.camera->WaitForFrame(k - 1, absl::InfiniteFuture());
    ASSERT_TRUE(f.ok()) << f.status();
    ASSERT_EQ(f->sequence, k);
    EXPECT_EQ(f->timestamp, rig.camera->Arrival(k));
    EXPECT_EQ(rig.clock->Now(), f->timestamp);  // lockstep: the wait jumped the clock there
    EXPECT_TRUE(f->image.empty());
    if (k > 1) {
      EXPECT_GT(f->timestamp, last);
    }
    deviation_ms.push_back(absl::ToDoubleMilliseconds(f->timestamp - (origin + k * kPeriod)));
    if (k % 3 == 0 && k > 3) {
      control_interval_ms.push_back(
          absl::ToDoubleMilliseconds(f->timestamp - rig.camera->Arrival(k - 3)));
    }
    last = f->timestamp;
  }
  const auto [dmin, dmax] = std::minmax_element(deviation_ms.begin(), deviation_ms.end());
  EXPECT_GE(*dmin, -3.0);
  EXPECT_LE(*dmax, 3.0);
  EXPECT_LT(*dmin, -2.5);  // the jitter really spans its range
  EXPECT_GT(*dmax, 2.5);
  // Every third frame: 100 ms +- 6 ms between control steps, never all the same.
  const auto [cmin, cmax] =
      std::minmax_element(control_interval_ms.begin(), control_interval_ms.end());
  EXPECT_GE(*cmin, 100.0 - 6.0);
  EXPECT_LE(*cmax, 100.0 + 6.0);
  EXPECT_GT(*cmax - *cmin, 5.0);
}

TEST(SimulatedCameraTest, LateReadersGetTheNewestFrameDeadlinesHoldAndSeedsFixEverything) {
  SimulatedRig rig = MakeRig();
  ASSERT_TRUE(rig.robot->SetState(-kPi + 0.3, 0.0, 0.0).ok());
  rig.manual_clock->AdvanceBy(5.5 * kPeriod);
  absl::StatusOr<Frame> f = rig.camera->WaitForFrame(0, absl::InfiniteFuture());
  ASSERT_TRUE(f.ok());
  EXPECT_EQ(f->sequence, 5);  // 1..4 were replaced before anyone asked
  EXPECT_EQ(f->image.type(), CV_8UC3);
  EXPECT_EQ(f->image.cols, 640);
  EXPECT_EQ(f->image.rows, 480);
  EXPECT_EQ(rig.camera->frames_rendered(), 1);

  const absl::Time now = rig.clock->Now();
  absl::StatusOr<Frame> none = rig.camera->WaitForFrame(5, now + absl::Milliseconds(1));
  EXPECT_EQ(none.status().code(), absl::StatusCode::kDeadlineExceeded);
  EXPECT_THAT(none.status().message(), HasSubstr("no frame after #5"));
  EXPECT_EQ(rig.clock->Now(), now + absl::Milliseconds(1));  // slept to the deadline, no more

  // Same seed and pose: the same schedule and the same pixels (noise included); another seed
  // gives another schedule and other noise.
  SimulatedRig twin = MakeRig();
  ASSERT_TRUE(twin.robot->SetState(-kPi + 0.3, 0.0, 0.0).ok());
  twin.manual_clock->AdvanceBy(5.5 * kPeriod);
  absl::StatusOr<Frame> g = twin.camera->WaitForFrame(0, absl::InfiniteFuture());
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->timestamp, f->timestamp);  // both manual clocks start at the same instant
  EXPECT_EQ(cv::norm(f->image, g->image, cv::NORM_INF), 0.0);
  SimulatedCameraOptions other;
  other.seed = 2;
  SimulatedRig third = MakeRig(other);
  ASSERT_TRUE(third.robot->SetState(-kPi + 0.3, 0.0, 0.0).ok());
  third.manual_clock->AdvanceBy(5.5 * kPeriod);
  absl::StatusOr<Frame> h = third.camera->WaitForFrame(0, absl::InfiniteFuture());
  ASSERT_TRUE(h.ok());
  EXPECT_NE(h->timestamp, f->timestamp);
  EXPECT_GT(cv::norm(f->image, h->image, cv::NORM_INF), 0.0);

  // Restart: a new schedule from now; sequence numbers keep growing.
  rig.camera->Restart(9);
  const absl::Time restarted = rig.clock->Now();
  absl::StatusOr<Frame> r = rig.camera->WaitForFrame(0, absl::InfiniteFuture());
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->sequence, 6);
  EXPECT_LE(absl::AbsDuration(r->timestamp - (restarted + kPeriod)), absl::Milliseconds(3));

  SimulatedCameraOptions bad;
  bad.jitter = absl::Milliseconds(20);
  EXPECT_THAT(bad.Validate().message(), HasSubstr("below half the frame period"));
}

// After Restart(seed) the schedule and the noise are the seed's alone: a camera that has
// already delivered many frames and a fresh one give the same arrival offsets and the same pixels.
// (Frames used to draw from the sequence number, so a roll-out depended on how many came before.)
TEST(SimulatedCameraTest, RestartGivesTheSameScheduleAndNoiseWhateverCameBefore) {
  SimulatedRig used = MakeRig(), fresh = MakeRig();
  used.manual_clock->AdvanceBy(100.4 * kPeriod);  // 100 frames of the first schedule
  for (SimulatedRig* rig : {&used, &fresh}) {
    ASSERT_TRUE(rig->robot->SetState(-kPi + 0.3, 0.0, 0.0).ok());  // the same swing from here
    rig->camera->Restart(9);
  }
  const absl::Time used_origin = used.clock->Now(), fresh_origin = fresh.clock->Now();
  int64_t used_seq = 0, fresh_seq = 0;
  std::vector<double> offsets_ms;
  for (int j = 0; j < 10; ++j) {
    absl::StatusOr<Frame> a = used.camera->WaitForFrame(used_seq, absl::InfiniteFuture());
    absl::StatusOr<Frame> b = fresh.camera->WaitForFrame(fresh_seq, absl::InfiniteFuture());
    ASSERT_TRUE(a.ok() && b.ok());
    used_seq = a->sequence;
    fresh_seq = b->sequence;
    EXPECT_EQ(a->sequence - 100, b->sequence);
    EXPECT_EQ(a->timestamp - used_origin, b->timestamp - fresh_origin) << "frame " << j;
    EXPECT_EQ(cv::norm(a->image, b->image, cv::NORM_INF), 0.0) << "frame " << j;
    offsets_ms.push_back(absl::ToDoubleMilliseconds(b->timestamp - fresh_origin));
  }
  // The offsets are jittered (not a bare grid), so equal offsets say the draws are equal.
  double max_dev = 0.0;
  for (int j = 0; j < 10; ++j) {
    max_dev = std::max(max_dev, std::abs(offsets_ms[j] - (j + 1) * 1000.0 / 30.0));
  }
  EXPECT_GT(max_dev, 0.5);
}

std::string FreshDir(const std::string& name) {
  return testing_util::FreshTestDir("sim_camera", name);
}

// --lockstep end to end: the unchanged control loop on the simulated camera and robot, driven
// only by the camera's frame waits on the manual clock.
TEST(LockstepTest, ControlLoopOnTheSimulatedRigRecordsFiftyStepRolloutsOf601Numbers) {
  SimulatedRig rig = MakeRig();
  ActionBounds bounds{Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
  absl::StatusOr<GaussianPolicy> policy = GaussianPolicy::Exploratory(601, bounds, 0.5);
  ASSERT_TRUE(policy.ok());
  FakePolicySource source;
  source.policy = std::make_shared<GaussianPolicy>(*std::move(policy));
  source.version = 1;
  absl::StatusOr<std::unique_ptr<RolloutBuffer>> buffer = RolloutBuffer::Open(FreshDir("e2e"));
  ASSERT_TRUE(buffer.ok());
  ControlLoopOptions o;
  o.feedback = SimTunedFeedbackOptions();
  o.rollout_id_prefix = "lockstep";
  std::vector<std::string> logs;
  o.log = [&](std::string_view line) { logs.emplace_back(line); };
  std::vector<StepRecord> steps;
  o.on_step = [&](const StepRecord& r) { steps.push_back(r); };
  absl::StatusOr<std::unique_ptr<ControlLoop>> loop = ControlLoop::Create(
      o, {rig.clock, rig.camera.get(), rig.robot.get(), &source, buffer->get()});
  ASSERT_TRUE(loop.ok()) << loop.status();

  const absl::Time start = rig.clock->Now();
  while ((*loop)->stats().rollouts_completed < 3) {
    source.last_contact = rig.clock->Now();
    absl::StatusOr<ControlLoop::TickResult> t = (*loop)->Tick();
    ASSERT_TRUE(t.ok()) << t.status();
    ASSERT_NE(t->event, ControlLoop::Event::kHold) << (*loop)->stats().last_hold_detail;
  }
  const LoopStats& stats = (*loop)->stats();
  EXPECT_EQ(stats.overruns, 0);
  EXPECT_EQ(stats.rollouts_cut, 0);
  EXPECT_EQ(stats.latency.max, absl::ZeroDuration());  // lockstep: computing takes no time
  EXPECT_GE(stats.period.min, absl::Milliseconds(94));
  EXPECT_LE(stats.period.max, absl::Milliseconds(106));
  EXPECT_LT(stats.period.min, stats.period.max);  // the jitter: steps of varying duration
  EXPECT_EQ(rig.robot->fault_count(), 0) << rig.robot->last_fault();
  // Three resets of 2 s and 3 x 50 steps of ~0.1 s of simulated time.
  EXPECT_NEAR(absl::ToDoubleSeconds(rig.clock->Now() - start), 3 * 2.0 + 150 * 0.1, 0.6);

  const std::vector<std::string> ids = (*buffer)->Ids();
  ASSERT_EQ(ids.size(), 3u);
  for (size_t i = 0; i < ids.size(); ++i) {
    absl::StatusOr<Rollout> r = (*buffer)->Load(ids[i]);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->steps(), 50);
    EXPECT_EQ(r->observations.rows(), 51);
    EXPECT_EQ(r->observations.cols(), 601);
    EXPECT_TRUE(r->ended_by_reset);
    EXPECT_EQ(r->observations.row(0).segment(300, 300).norm(), 0.0);  // no previous image yet
    EXPECT_GT(r->observations.row(10).head(300).maxCoeff(), 0.03);    // the red rod
    for (int t = 1; t <= 50; ++t) {  // tau_prev is the torque commanded at the step before
      EXPECT_EQ(r->observations(t, 600), steps[i * 50 + t - 1].feedback.applied);
    }
    EXPECT_NEAR(steps[i * 50].joint.position, DefaultStartAngles()[i], 1e-12);  // at rest
    for (int t = 0; t < 50; ++t) {
      const StepRecord& s = steps[i * 50 + t];
      EXPECT_EQ(r->rewards(t), RobotReward(s.joint.position, s.u));
      if (t > 0) {
        EXPECT_EQ(s.frame_sequence - steps[i * 50 + t - 1].frame_sequence, 3);
      }
    }
  }
}

}  // namespace
}  // namespace reps
