// Benchmarks of the robot bridge (issue 5). Names are fixed so results compare across changes:
//   BM_Preprocess640x480        Fig. 7 on one rendered 640 x 480 frame -> 601 numbers
//   BM_ControlStep/<L>          one control step without the camera: preprocess, sample the
//                               L-feature GaussianPolicy on the 601 numbers, App. C feedback
//   BM_RenderSimulatedFrame     the simulated camera's cost per frame (noise included)
//   BM_LockstepVisionRollout    one 50-step vision roll-out of the offline robot environment
//   BM_RealTimeJitter10Hz       the control loop in real time on the simulated robot and camera
//                               (no camera jitter, vision, L = 1000) for --jitter_seconds
//                               (default 60; the ctest smoke run uses 2): counters give the
//                               latency from a control frame's arrival to its command (split
//                               into the simulated camera's wake-up + rendering and the loop's
//                               own work) and the error of the command period against 100 ms.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "benchmark/benchmark.h"
#include "client/runtime/gaussian_policy.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/preprocessor.h"
#include "robot_bridge/robot_environment.h"
#include "robot_bridge/rollout_buffer.h"
#include "robot_bridge/safety_feedback.h"
#include "robot_bridge/simulated_camera.h"
#include "sim/robot_pendulum.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

double g_jitter_seconds = 60.0;

ActionBounds UnitBounds() {
  return ActionBounds{Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
}

cv::Mat RenderedFrame(double theta, uint64_t seed) {
  absl::StatusOr<RobotPendulum> p = RobotPendulum::Create();
  (void)p->SetState(theta, 0.0);
  Rng rng(seed);
  return p->RenderFrame(rng);
}

// A 601-input policy with L random Fourier features, the paper's three tied bandwidths and a
// random dense covariance factor: what the learner ships for the vision task.
std::shared_ptr<const GaussianPolicy> VisionPolicy(int num_features) {
  std::vector<double> bandwidths(601, 0.5);
  std::fill(bandwidths.begin() + 300, bandwidths.begin() + 600, 1.4);
  bandwidths[600] = 4.0;
  absl::StatusOr<FeatureMap> map =
      FeatureMap::Create({std::vector<bool>(601, false), bandwidths, num_features, 5});
  Rng rng(3);
  Eigen::MatrixXd w(num_features, 1), f = Eigen::MatrixXd::Zero(num_features, num_features);
  for (int i = 0; i < num_features; ++i) {
    w(i, 0) = 0.1 * rng.Normal();
    for (int j = 0; j <= i; ++j) f(i, j) = 0.01 * rng.Normal();
  }
  absl::StatusOr<GaussianPolicy> p =
      GaussianPolicy::Create(*std::move(map), w, f, 0.04, UnitBounds());
  if (!p.ok()) {
    std::fprintf(stderr, "%s\n", p.status().ToString().c_str());
    std::abort();
  }
  return std::make_shared<GaussianPolicy>(*std::move(p));
}

void BM_Preprocess640x480(benchmark::State& state) {
  const cv::Mat a = RenderedFrame(-2.8, 1), b = RenderedFrame(-2.7, 2);
  absl::StatusOr<Preprocessor> pre = Preprocessor::Create({});
  Eigen::VectorXd out;
  bool flip = false;
  for (auto _ : state) {
    (void)pre->Process(flip ? a : b, 0.3, &out);
    flip = !flip;
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_Preprocess640x480)->Unit(benchmark::kMicrosecond);

void BM_ControlStep(benchmark::State& state) {
  const cv::Mat a = RenderedFrame(-2.8, 1), b = RenderedFrame(-2.7, 2);
  absl::StatusOr<Preprocessor> pre = Preprocessor::Create({});
  absl::StatusOr<SafetyFeedback> fb = SafetyFeedback::Create(SimTunedFeedbackOptions());
  std::shared_ptr<const GaussianPolicy> policy = VisionPolicy(static_cast<int>(state.range(0)));
  Rng rng(7);
  Eigen::VectorXd obs;
  double tau = 0.3;
  bool flip = false;
  for (auto _ : state) {
    JointState joint{-2.8, 0.4, absl::Time()};
    (void)BuildObservation(ObservationKind::kVision, flip ? a : b, joint, tau, &*pre, &obs);
    const ActionSample s = policy->Sample(obs, rng);
    tau = fb->Apply(tau, s.action(0), joint.position, joint.velocity).applied;
    flip = !flip;
    benchmark::DoNotOptimize(tau);
  }
}
BENCHMARK(BM_ControlStep)->Arg(1000)->Unit(benchmark::kMicrosecond);

void BM_RenderSimulatedFrame(benchmark::State& state) {
  absl::StatusOr<RobotPendulum> p = RobotPendulum::Create();
  (void)p->SetState(-2.8, 0.0);
  Rng rng(1);
  for (auto _ : state) {
    cv::Mat f = p->RenderFrame(rng);
    benchmark::DoNotOptimize(f.data);
  }
}
BENCHMARK(BM_RenderSimulatedFrame)->Unit(benchmark::kMicrosecond);

void BM_LockstepVisionRollout(benchmark::State& state) {
  RobotEnvironmentOptions o;
  o.feedback = SimTunedFeedbackOptions();
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  absl::StatusOr<GaussianPolicy> policy = GaussianPolicy::Exploratory(601, UnitBounds(), 0.5);
  Rng rng(1);
  for (auto _ : state) {
    absl::StatusOr<Rollout> r = RunRollout(**env, *policy, rng);
    benchmark::DoNotOptimize(r->rewards.data());
  }
}
BENCHMARK(BM_LockstepVisionRollout)->Unit(benchmark::kMillisecond);

class FixedPolicySource : public PolicySource {
 public:
  explicit FixedPolicySource(std::shared_ptr<const Policy> p) : p_(std::move(p)) {}
  Current GetPolicy() override { return {p_, 1}; }
  absl::Time LastContact() override { return RealClock()->Now(); }

 private:
  std::shared_ptr<const Policy> p_;
};

// Records when each frame was handed to the loop, to split the latency into the simulated
// camera's part (wake-up + rendering) and the loop's (preprocess, policy, feedback, command).
class TimingCamera : public CameraSource {
 public:
  explicit TimingCamera(CameraSource* inner) : inner_(inner) {}
  absl::StatusOr<Frame> WaitForFrame(int64_t after, absl::Time deadline) override {
    absl::StatusOr<Frame> f = inner_->WaitForFrame(after, deadline);
    if (f.ok()) delivered[f->sequence] = RealClock()->Now();
    return f;
  }
  absl::Duration frame_period() const override { return inner_->frame_period(); }
  std::map<int64_t, absl::Time> delivered;

 private:
  CameraSource* inner_;
};

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

void BM_RealTimeJitter10Hz(benchmark::State& state) {
  SimulatedCameraOptions camera;
  camera.jitter = absl::ZeroDuration();  // measure the loop, not the simulated camera's jitter
  SimulatedRobotOptions robot;
  robot.reset_duration = absl::Seconds(1);
  absl::StatusOr<SimulatedRig> rig = MakeSimulatedRig(robot, camera, /*lockstep=*/false);
  const std::string dir = absl::StrCat(std::filesystem::temp_directory_path().string(),
                                       "/bench_robot_jitter_", getpid());
  std::filesystem::remove_all(dir);
  absl::StatusOr<std::unique_ptr<RolloutBuffer>> buffer = RolloutBuffer::Open(dir);
  FixedPolicySource source(VisionPolicy(1000));
  TimingCamera camera_timing(rig->camera.get());
  std::vector<double> latency_ms, period_err_ms, camera_ms, loop_ms;
  absl::Time last_command;
  int last_step = -1;
  ControlLoopOptions o;
  o.feedback = SimTunedFeedbackOptions();
  o.rollout_id_prefix = absl::StrCat("bench-", getpid());
  o.log = [](std::string_view) {};
  o.on_step = [&](const StepRecord& r) {
    latency_ms.push_back(absl::ToDoubleMilliseconds(r.command_time - r.frame_time));
    const absl::Time delivered = camera_timing.delivered[r.frame_sequence];
    camera_ms.push_back(absl::ToDoubleMilliseconds(delivered - r.frame_time));
    loop_ms.push_back(absl::ToDoubleMilliseconds(r.command_time - delivered));
    if (r.step == last_step + 1 && r.step > 0) {
      period_err_ms.push_back(
          absl::ToDoubleMilliseconds(r.command_time - last_command - absl::Milliseconds(100)));
    }
    last_step = r.step;
    last_command = r.command_time;
  };
  absl::StatusOr<std::unique_ptr<ControlLoop>> loop = ControlLoop::Create(
      o, {rig->clock, &camera_timing, rig->robot.get(), &source, buffer->get()});
  if (!loop.ok()) {
    state.SkipWithError(std::string(loop.status().message()).c_str());
    return;
  }
  for (auto _ : state) {
    const absl::Time end = rig->clock->Now() + absl::Seconds(g_jitter_seconds);
    while (rig->clock->Now() < end) {
      absl::StatusOr<ControlLoop::TickResult> t = (*loop)->Tick();
      if (!t.ok()) {
        state.SkipWithError(std::string(t.status().message()).c_str());
        break;
      }
    }
  }
  std::vector<double> abs_err;
  for (double e : period_err_ms) abs_err.push_back(std::abs(e));
  state.counters["steps"] = static_cast<double>(latency_ms.size());
  state.counters["overruns"] = static_cast<double>((*loop)->stats().overruns);
  state.counters["holds"] = static_cast<double>((*loop)->stats().hold_ticks);
  state.counters["lat_p50_ms"] = Quantile(latency_ms, 0.5);
  state.counters["lat_p99_ms"] = Quantile(latency_ms, 0.99);
  state.counters["lat_max_ms"] = Quantile(latency_ms, 1.0);
  state.counters["camera_p50_ms"] = Quantile(camera_ms, 0.5);
  state.counters["camera_p99_ms"] = Quantile(camera_ms, 0.99);
  state.counters["loop_p50_ms"] = Quantile(loop_ms, 0.5);
  state.counters["loop_p99_ms"] = Quantile(loop_ms, 0.99);
  state.counters["period_err_p50_ms"] = Quantile(abs_err, 0.5);
  state.counters["period_err_p99_ms"] = Quantile(abs_err, 0.99);
  state.counters["period_err_max_ms"] = Quantile(abs_err, 1.0);
  std::filesystem::remove_all(dir);
}
BENCHMARK(BM_RealTimeJitter10Hz)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
}  // namespace reps

// Takes --jitter_seconds=S out of the arguments before Google Benchmark sees them.
int main(int argc, char** argv) {
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    if (std::strncmp(argv[i], "--jitter_seconds=", 17) == 0) {
      reps::g_jitter_seconds = std::atof(argv[i] + 17);
    } else {
      args.push_back(argv[i]);
    }
  }
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
