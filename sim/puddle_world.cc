#include "sim/puddle_world.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace {

constexpr double kPuddleRadius = 0.1;
constexpr double kPuddleSlope = 400.0;
// cv::circle's fractional-coordinate precision: 8 bits (1/256 pixel).
constexpr int kDrawShift = 8;

double DistanceToSegment(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                         const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (p - (a + t * ab)).norm();
}

}  // namespace

absl::Status PuddleWorldOptions::Validate() const {
  if (!std::isfinite(step_size) || step_size <= 0.0 || step_size > 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("puddle step_size must be in (0, 1], got ", step_size));
  }
  if (!std::isfinite(noise_std) || noise_std < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("puddle noise_std must be finite and >= 0, got ", noise_std));
  }
  if (image_size < 2 || image_size > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("puddle image_size must be in [2, 256], got ", image_size));
  }
  if (render_size < image_size || render_size > 1024) {
    return absl::InvalidArgumentError(absl::StrCat(
        "puddle render_size must be in [image_size = ", image_size, ", 1024], got ", render_size));
  }
  if (!(disc_diameter_fraction > 0.0 && disc_diameter_fraction <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "puddle disc_diameter_fraction must be in (0, 1], got ", disc_diameter_fraction));
  }
  if (!(blur_sigma_fraction > 0.0 && blur_sigma_fraction <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("puddle blur_sigma_fraction must be in (0, 1], got ", blur_sigma_fraction));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<PuddleWorld>> PuddleWorld::Create(
    const PuddleWorldOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  std::unique_ptr<PuddleWorld> world(new PuddleWorld(options));
  const double peak = world->RenderUnscaled(Eigen::Vector2d(0.5, 0.5)).maxCoeff();
  if (!(peak > 0.0)) {
    return absl::InternalError("puddle world: the image of a centred agent is black");
  }
  world->intensity_scale_ = 1.0 / peak;
  return world;
}

std::vector<bool> PuddleWorld::periodic() const {
  return std::vector<bool>(observation_dim(), false);
}

std::vector<int> PuddleWorld::bandwidth_groups() const {
  return std::vector<int>(observation_dim(), 0);
}

ActionBounds PuddleWorld::action_bounds() const {
  return {Eigen::VectorXd::Constant(2, -1.0), Eigen::VectorXd::Constant(2, 1.0)};
}

bool PuddleWorld::InGoal(const Eigen::Vector2d& position) {
  return position.x() + position.y() >= kGoalSum;
}

double PuddleWorld::PuddlePenalty(const Eigen::Vector2d& position) {
  const double d1 =
      DistanceToSegment(position, Eigen::Vector2d(0.10, 0.75), Eigen::Vector2d(0.45, 0.75));
  const double d2 =
      DistanceToSegment(position, Eigen::Vector2d(0.45, 0.40), Eigen::Vector2d(0.45, 0.80));
  double penalty = 0.0;
  if (d1 < kPuddleRadius) penalty -= kPuddleSlope * (kPuddleRadius - d1);
  if (d2 < kPuddleRadius) penalty -= kPuddleSlope * (kPuddleRadius - d2);
  return penalty;
}

double PuddleWorld::Reward(const Eigen::Vector2d& position) {
  return (InGoal(position) ? 0.0 : kStepReward) + PuddlePenalty(position);
}

void PuddleWorld::SetPosition(const Eigen::Vector2d& position) {
  position_ = position.cwiseMax(0.0).cwiseMin(1.0);
}

Eigen::VectorXd PuddleWorld::RenderUnscaled(const Eigen::Vector2d& position) const {
  const int n = options_.render_size;
  const double scale = static_cast<double>(1 << kDrawShift);
  const double radius = 0.5 * options_.disc_diameter_fraction * n;
  // The square's edges are mirrors: the disc and its mirror images across the edges and
  // corners (the parts of them inside the canvas) are drawn and added, and the blur reflects
  // at the edges, so the image always holds the whole disc's brightness. With a black canvas
  // beyond the edges instead, an agent in a corner kept a quarter of it and the three corners
  // away from the goal's rendered almost as the goal's corner does (tested).
  cv::Mat image = cv::Mat::zeros(n, n, CV_32F);
  cv::Mat canvas(n, n, CV_8UC1), layer;
  const double r = 0.5 * options_.disc_diameter_fraction;
  for (int mx = -1; mx <= 1; ++mx) {
    const double x = mx == 0 ? position.x() : (mx < 0 ? -position.x() : 2.0 - position.x());
    if (x + r < 0.0 || x - r > 1.0) continue;
    for (int my = -1; my <= 1; ++my) {
      const double y = my == 0 ? position.y() : (my < 0 ? -position.y() : 2.0 - position.y());
      if (y + r < 0.0 || y - r > 1.0) continue;
      // Pixel (c, r) covers [c, c + 1) x [r, r + 1) of the canvas; OpenCV's coordinates are
      // those of pixel centres, hence the half-pixel shift.
      const double cx = x * n - 0.5;
      const double cy = (1.0 - y) * n - 0.5;
      canvas.setTo(0);
      cv::circle(canvas,
                 cv::Point(static_cast<int>(std::lround(cx * scale)),
                           static_cast<int>(std::lround(cy * scale))),
                 static_cast<int>(std::lround(radius * scale)), cv::Scalar(255), cv::FILLED,
                 cv::LINE_AA, kDrawShift);
      canvas.convertTo(layer, CV_32F, 1.0 / 255.0);
      image += layer;
    }
  }
  const double sigma = options_.blur_sigma_fraction * n;
  const int half = static_cast<int>(std::ceil(3.0 * sigma));
  cv::GaussianBlur(image, image, cv::Size(2 * half + 1, 2 * half + 1), sigma, sigma,
                   cv::BORDER_REFLECT);
  cv::Mat small;
  cv::resize(image, small, cv::Size(options_.image_size, options_.image_size), 0, 0,
             cv::INTER_AREA);
  Eigen::VectorXd out(options_.image_size * options_.image_size);
  for (int row = 0; row < options_.image_size; ++row) {
    const float* values = small.ptr<float>(row);
    for (int c = 0; c < options_.image_size; ++c) out(row * options_.image_size + c) = values[c];
  }
  return out;
}

Eigen::VectorXd PuddleWorld::Render(const Eigen::Vector2d& position) const {
  return intensity_scale_ * RenderUnscaled(position);
}

Eigen::VectorXd PuddleWorld::Reset(Rng& rng) {
  Eigen::Vector2d p;
  do {
    p = Eigen::Vector2d(rng.Uniform(), rng.Uniform());
  } while (InGoal(p));
  SetPosition(p);
  return Render(position_);
}

StepResult PuddleWorld::Step(const Eigen::VectorXd& action, Rng& rng) {
  const Eigen::Vector2d a(std::clamp(action(0), -1.0, 1.0), std::clamp(action(1), -1.0, 1.0));
  StepResult result;
  result.reward = Reward(position_);
  const double nx = rng.Normal();
  const double ny = rng.Normal();
  SetPosition(position_ + options_.step_size * a + options_.noise_std * Eigen::Vector2d(nx, ny));
  result.observation = Render(position_);
  return result;
}

std::unique_ptr<Environment> PuddleWorld::Clone() const {
  return std::unique_ptr<Environment>(new PuddleWorld(*this));
}


PuddleReferencePolicy::PuddleReferencePolicy(int observation_dim)
    : observation_dim_(observation_dim),
      bounds_{Eigen::VectorXd::Constant(2, -1.0), Eigen::VectorXd::Constant(2, 1.0)} {}

void PuddleReferencePolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& /*s*/,
                                     Eigen::VectorXd* mean, double* variance) const {
  *mean = Eigen::VectorXd::Ones(2);
  *variance = 0.0;
}

}  // namespace reps
