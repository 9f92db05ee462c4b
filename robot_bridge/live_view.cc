#include "robot_bridge/live_view.h"

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/plot/canvas.h"
#include "client/plot/colormap.h"
#include "client/plot/line_plot.h"
#include "client/plot/phase_plot.h"
#include "client/plot/scatter_plot.h"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace {

constexpr int kWidth = 1280;
constexpr int kTop = 480;       // camera frame and feature images
constexpr int kTraceHeight = 360;

absl::Status MakeDirectory(const std::string& dir) {
  if (mkdir(dir.c_str(), 0755) == 0 || errno == EEXIST) {
    struct stat st;
    if (stat(dir.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) return absl::OkStatus();
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--show directory '", dir, "' cannot be created: ", std::strerror(errno)));
}

// A feature image (CV_64F) scaled up with nearest neighbours and coloured by the diverging map
// with limits +-max|value| (0 is light grey), into `out` at `at`.
void DrawFeatureImage(const cv::Mat& feature, cv::Mat& out, cv::Rect at, const std::string& label) {
  double lo = 0, hi = 0;
  cv::minMaxLoc(feature, &lo, &hi);
  const double scale = std::max({std::abs(lo), std::abs(hi), 1e-9});
  for (int y = 0; y < at.height; ++y) {
    const int r = std::min(feature.rows - 1, y * feature.rows / at.height);
    for (int x = 0; x < at.width; ++x) {
      const int c = std::min(feature.cols - 1, x * feature.cols / at.width);
      const double t = 0.5 + 0.5 * feature.at<double>(r, c) / scale;
      const cv::Scalar col = plot::MapColor(plot::ColorMap::kDiverging, t);
      out.at<cv::Vec3b>(at.y + y, at.x + x) =
          cv::Vec3b(static_cast<uchar>(col[0]), static_cast<uchar>(col[1]),
                    static_cast<uchar>(col[2]));
    }
  }
  plot::TextStyle style;
  style.scale = 0.5;
  plot::DrawText(out, absl::StrFormat("%s (+-%.3g)", label, scale),
                 cv::Point(at.x + 4, at.y + 4), plot::HAlign::kLeft, plot::VAlign::kTop, style);
}

}  // namespace

absl::StatusOr<Frame> FrameTap::WaitForFrame(int64_t after_sequence, absl::Time deadline) {
  absl::StatusOr<Frame> f = inner_->WaitForFrame(after_sequence, deadline);
  if (f.ok()) {
    absl::MutexLock lock(&mu_);
    last_ = *f;
  }
  return f;
}

Frame FrameTap::last() const {
  absl::MutexLock lock(&mu_);
  return last_;
}

absl::Status LiveViewOptions::Validate() const {
  if (directory.empty()) return absl::InvalidArgumentError("--show: the directory is empty");
  if (every < 1) {
    return absl::InvalidArgumentError(absl::StrCat("--show_every is ", every, "; need >= 1"));
  }
  if (trace_steps < 2 || phase_rollouts < 1) {
    return absl::InvalidArgumentError(absl::StrCat("LiveViewOptions: trace_steps ", trace_steps,
                                                   " (need >= 2), phase_rollouts ",
                                                   phase_rollouts, " (need >= 1)"));
  }
  return preprocessor.Validate();
}

absl::Status WritePhasePlot(const std::vector<JointTrajectory>& trajectories,
                            const std::string& title, const std::string& path) {
  std::vector<plot::PhaseTrajectory> t;
  t.reserve(trajectories.size());
  for (const JointTrajectory& j : trajectories) t.push_back({j.theta, j.theta_dot, j.torque});
  plot::PhasePlotOptions o;
  o.title = title;
  return plot::WritePhasePlot(t, o, path);
}

absl::StatusOr<std::unique_ptr<LiveView>> LiveView::Create(const LiveViewOptions& options,
                                                           FrameTap* tap) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (tap == nullptr) return absl::InvalidArgumentError("LiveView::Create: no FrameTap");
  if (absl::Status s = MakeDirectory(options.directory); !s.ok()) return s;
  absl::StatusOr<Preprocessor> pre = Preprocessor::Create(options.preprocessor);
  if (!pre.ok()) return pre.status();
  std::unique_ptr<LiveView> v(new LiveView(options, tap, *std::move(pre)));
  const std::string csv = absl::StrCat(options.directory, "/trajectories.csv");
  v->csv_.open(csv, std::ios::out | std::ios::trunc);
  if (!v->csv_) return absl::InvalidArgumentError(absl::StrCat("cannot write '", csv, "'"));
  v->csv_ << "rollout,step,policy_version,theta,theta_dot,u,torque,reward\n";
  return v;
}

LiveView::LiveView(const LiveViewOptions& options, FrameTap* tap, Preprocessor pre)
    : options_(options), tap_(tap), preprocessor_(std::move(pre)) {}

absl::Status LiveView::OnStep(const StepRecord& rec, int64_t policy_version) {
  csv_ << rec.rollout_index << ',' << rec.step << ',' << policy_version << ','
       << absl::StrFormat("%.6f,%.6f,%.6f,%.6f,%.6f", rec.joint.position, rec.joint.velocity,
                          rec.u, rec.feedback.applied, rec.reward)
       << '\n';
  if (recent_.empty() || recent_.back().rollout_index != rec.rollout_index) {
    recent_.push_back(JointTrajectory{rec.rollout_index, policy_version, {}, {}, {}});
    if (static_cast<int>(recent_.size()) > options_.phase_rollouts) recent_.erase(recent_.begin());
  }
  recent_.back().theta.push_back(rec.joint.position);
  recent_.back().theta_dot.push_back(rec.joint.velocity);
  recent_.back().torque.push_back(rec.feedback.applied);
  trace_.push_back(rec);
  while (static_cast<int>(trace_.size()) > options_.trace_steps) trace_.pop_front();

  // The feature image is needed at every step for the next step's difference image.
  const Frame frame = tap_->last();
  cv::Mat feature;
  if (!frame.image.empty() && frame.sequence == rec.frame_sequence) {
    absl::StatusOr<cv::Mat> f = preprocessor_.FeatureImage(frame.image);
    if (f.ok()) feature = *std::move(f);
  }
  cv::Mat difference;
  if (!feature.empty()) {
    if (previous_rollout_ == rec.rollout_index && !previous_feature_.empty() && rec.step > 0) {
      difference = feature - previous_feature_;
    } else {
      difference = cv::Mat::zeros(feature.size(), CV_64F);
    }
  }
  previous_feature_ = feature;
  previous_rollout_ = rec.rollout_index;

  ++steps_;
  if (steps_ % options_.every != 0) return absl::OkStatus();
  cv::Mat image(kTop + kTraceHeight, kWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  plot::TextStyle style;
  if (!frame.image.empty() && frame.sequence == rec.frame_sequence) {
    cv::Mat shown;
    cv::resize(frame.image, shown, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
    shown.copyTo(image(cv::Rect(0, 0, 640, 480)));
  } else {
    plot::DrawText(image, "no camera image (joint-state run)", cv::Point(320, 240),
                   plot::HAlign::kCenter, plot::VAlign::kMiddle, style);
  }
  if (!feature.empty()) {
    DrawFeatureImage(feature, image, cv::Rect(660, 0, 320, 240), "feature image");
    DrawFeatureImage(difference, image, cv::Rect(660, 240, 320, 240), "difference");
  }
  style.scale = 0.55;
  const std::string info[] = {
      absl::StrFormat("roll-out %d step %d", rec.rollout_index, rec.step),
      absl::StrFormat("policy v%d", policy_version),
      absl::StrFormat("theta %.3f rad", rec.joint.position),
      absl::StrFormat("theta_dot %.3f rad/s", rec.joint.velocity),
      absl::StrFormat("u %.3f N m%s", rec.u, rec.clipped ? " (clipped)" : ""),
      absl::StrFormat("torque %.3f N m%s", rec.feedback.applied,
                      rec.feedback.limited ? " (limited)" : ""),
      absl::StrFormat("spring %.2f damper %.2f", rec.feedback.spring, rec.feedback.damper),
      absl::StrFormat("reward %.3f", rec.reward)};
  int y = 12;
  for (const std::string& line : info) {
    plot::DrawText(image, line, cv::Point(1000, y), plot::HAlign::kLeft, plot::VAlign::kTop,
                   style);
    y += 24;
  }
  plot::LinePlotOptions lo;
  lo.width = kWidth;
  lo.height = kTraceHeight;
  lo.title = "torque trace";
  lo.x.label = "control step (since start)";
  lo.y.label = "N m";
  plot::Series applied{"applied torque", {}, {}, {}, std::nullopt, false};
  plot::Series inc{"increment u", {}, {}, {}, std::nullopt, false};
  int64_t i = steps_ - static_cast<int64_t>(trace_.size());
  for (const StepRecord& r : trace_) {
    applied.x.push_back(static_cast<double>(i));
    applied.y.push_back(r.feedback.applied);
    inc.x.push_back(static_cast<double>(i));
    inc.y.push_back(r.u);
    ++i;
  }
  if (applied.x.size() == 1) {  // a line needs two points
    applied.x.push_back(applied.x[0] + 1);
    applied.y.push_back(applied.y[0]);
    inc.x.push_back(inc.x[0] + 1);
    inc.y.push_back(inc.y[0]);
  }
  plot::LinePlot lp(lo);
  if (absl::Status s = lp.AddSeries(std::move(applied)); !s.ok()) return s;
  if (absl::Status s = lp.AddSeries(std::move(inc)); !s.ok()) return s;
  absl::StatusOr<cv::Mat> trace = lp.Render();
  if (!trace.ok()) return trace.status();
  trace->copyTo(image(cv::Rect(0, kTop, kWidth, kTraceHeight)));
  if (absl::Status s = plot::WritePng(image, absl::StrCat(options_.directory, "/live.png"));
      !s.ok()) {
    return s;
  }
  ++images_;
  return absl::OkStatus();
}

absl::Status LiveView::OnRolloutEnd(int64_t rollout_index) {
  csv_.flush();
  if (recent_.empty()) return absl::OkStatus();
  return WritePhasePlot(
      recent_,
      absl::StrFormat("phase space, roll-outs %d-%d (colour: torque)",
                      recent_.front().rollout_index, rollout_index),
      absl::StrCat(options_.directory, "/phase.png"));
}

}  // namespace reps
