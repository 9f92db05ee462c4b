#include "robot_bridge/preprocessor.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"

namespace reps {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

// A 640x480 grey frame with a red bar from the image centre at angle phi: phi = 0 points up,
// positive phi turns clockwise in the image (the paper's camera view, Fig. 6b).
cv::Mat BarFrame(double phi, int width = 640, int height = 480) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(128, 128, 128));
  const cv::Point2d pivot(width / 2.0, height / 2.0);
  const double len = 0.25 * width;
  const cv::Point2d tip = pivot + len * cv::Point2d(std::sin(phi), -std::cos(phi));
  cv::line(img, pivot, tip, cv::Scalar(0, 0, 255), width / 40, cv::LINE_AA);
  return img;
}

struct Moments {
  double mass = 0.0, x = 0.0, y = 0.0;  // of the positive part, in feature-pixel coordinates
};

Moments PositiveMoments(const cv::Mat& img, double sign = 1.0) {
  Moments m;
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c) {
      const double w = std::max(0.0, sign * img.at<double>(r, c));
      m.mass += w;
      m.x += w * (c + 0.5);
      m.y += w * (r + 0.5);
    }
  }
  if (m.mass > 0.0) {
    m.x /= m.mass;
    m.y /= m.mass;
  }
  return m;
}

// Angle of a centroid around the image centre, same convention as BarFrame.
double AngleAroundCentre(const Moments& m, int rows, int cols) {
  return std::atan2(m.x - cols / 2.0, -(m.y - rows / 2.0));
}

double AngleDiff(double a, double b) { return std::remainder(a - b, 2.0 * kPi); }

cv::Mat ToImage(const Eigen::VectorXd& v, int offset, int rows, int cols) {
  cv::Mat img(rows, cols, CV_64F);
  for (int i = 0; i < rows * cols; ++i) img.at<double>(i / cols, i % cols) = v(offset + i);
  return img;
}

TEST(PreprocessorOptionsTest, DefaultIsTheFig7Layout) {
  const PreprocessorOptions o;
  EXPECT_EQ(o.rows, 15);
  EXPECT_EQ(o.cols, 20);
  EXPECT_EQ(o.feature_dim(), 601);
  EXPECT_TRUE(o.Validate().ok());
}

TEST(PreprocessorOptionsTest, RejectsBadValuesNamingTheField) {
  PreprocessorOptions o;
  o.rows = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("rows is 0"));
  o = {};
  o.blur_sigma_fraction = -0.1;
  EXPECT_THAT(o.Validate().message(), HasSubstr("blur_sigma_fraction is -0.1"));
  o = {};
  o.intensity_scale = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("intensity_scale"));
  EXPECT_FALSE(Preprocessor::Create(o).ok());
}

TEST(PreprocessorTest, OutputHas601NumbersWithTheTorqueLast) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd out;
  ASSERT_TRUE(p->Process(BarFrame(0.3), 0.75, &out).ok());
  EXPECT_EQ(out.size(), 601);
  EXPECT_EQ(out(600), 0.75);
  ASSERT_TRUE(p->Process(BarFrame(0.4), -1.25, &out).ok());
  EXPECT_EQ(out(600), -1.25);
}

TEST(PreprocessorTest, ConfigurableSizes) {
  PreprocessorOptions o;
  o.rows = 6;
  o.cols = 8;
  o.include_torque = false;
  auto p = Preprocessor::Create(o);
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd out;
  ASSERT_TRUE(p->Process(BarFrame(1.0), 3.0, &out).ok());
  EXPECT_EQ(out.size(), 96);
  o.include_difference = false;
  o.include_torque = true;
  auto q = Preprocessor::Create(o);
  ASSERT_TRUE(q->Process(BarFrame(1.0), 3.0, &out).ok());
  EXPECT_EQ(out.size(), 49);
  EXPECT_EQ(out(48), 3.0);
}

// reps-robot-bridge --intensity_scale: the image and difference parts are in these units, the
// torque is not. Two frames, scale 1/255 and 50/255: the images 50 times larger, the torque the
// same (linear in the intensity, as red minus brightness and the blur are).
TEST(PreprocessorTest, IntensityScaleScalesTheImagesNotTheTorque) {
  PreprocessorOptions big;
  big.intensity_scale = 50.0 / 255.0;
  auto p = Preprocessor::Create({});
  auto q = Preprocessor::Create(big);
  ASSERT_TRUE(p.ok() && q.ok());
  Eigen::VectorXd a, b;
  for (double phi : {0.2, 0.9}) {
    ASSERT_TRUE(p->Process(BarFrame(phi), 1.5, &a).ok());
    ASSERT_TRUE(q->Process(BarFrame(phi), 1.5, &b).ok());
  }
  ASSERT_GT(a.head(300).cwiseAbs().maxCoeff(), 0.05);
  ASSERT_GT(a.segment(300, 300).cwiseAbs().maxCoeff(), 0.05);
  for (int i = 0; i < 600; ++i) EXPECT_NEAR(b(i), 50.0 * a(i), 1e-9 * (1 + std::abs(b(i)))) << i;
  EXPECT_EQ(b(600), 1.5);
}

TEST(PreprocessorTest, IdenticalFramesGiveAZeroDifferenceImage) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd first, second;
  const cv::Mat frame = BarFrame(-2.0);
  ASSERT_TRUE(p->Process(frame, 0.0, &first).ok());
  ASSERT_TRUE(p->Process(frame.clone(), 0.0, &second).ok());
  EXPECT_EQ(second.segment(300, 300).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT(second.head(300).cwiseAbs().maxCoeff(), 0.05);
  EXPECT_EQ((first.head(300) - second.head(300)).cwiseAbs().maxCoeff(), 0.0);
}

TEST(PreprocessorTest, DifferenceIsZeroOnTheFirstStepAfterReset) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd out;
  ASSERT_TRUE(p->Process(BarFrame(0.0), 0.0, &out).ok());
  ASSERT_TRUE(p->Process(BarFrame(1.5), 0.0, &out).ok());
  EXPECT_GT(out.segment(300, 300).cwiseAbs().maxCoeff(), 0.05);
  p->Reset();
  ASSERT_TRUE(p->Process(BarFrame(1.5), 0.0, &out).ok());
  EXPECT_EQ(out.segment(300, 300).cwiseAbs().maxCoeff(), 0.0);
}

TEST(PreprocessorTest, GreyBackgroundIsZeroAndRedIsPositive) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  cv::Mat grey(480, 640, CV_8UC3, cv::Scalar(200, 200, 200));
  auto img = p->FeatureImage(grey);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(cv::norm(*img, cv::NORM_INF), 0.0);
  cv::Mat red(480, 640, CV_8UC3, cv::Scalar(0, 0, 255));
  img = p->FeatureImage(red);
  ASSERT_TRUE(img.ok());
  // (2 * 255 - 0 - 0) / 3 / 255 = 2/3 everywhere, unchanged by the blur.
  for (int r = 0; r < 15; ++r) {
    for (int c = 0; c < 20; ++c) EXPECT_NEAR(img->at<double>(r, c), 2.0 / 3.0, 1e-12);
  }
}

TEST(PreprocessorTest, FeatureMassFollowsTheBarAngle) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  double mass0 = 0.0;
  for (double phi : {0.0, 0.6, 1.2, kPi / 2, 2.5, kPi, -2.2, -kPi / 2, -0.7}) {
    auto img = p->FeatureImage(BarFrame(phi));
    ASSERT_TRUE(img.ok());
    const Moments m = PositiveMoments(*img);
    if (mass0 == 0.0) mass0 = m.mass;
    // The centroid lies along the bar, and the bar's mass does not depend on its angle.
    EXPECT_NEAR(AngleDiff(AngleAroundCentre(m, 15, 20), phi), 0.0, 0.08) << "phi " << phi;
    EXPECT_NEAR(m.mass / mass0, 1.0, 0.1) << "phi " << phi;
    const double dist = std::hypot(m.x - 10.0, m.y - 7.5);
    EXPECT_GT(dist, 1.5) << "phi " << phi;  // the bar's half-length is 2.5 feature pixels
  }
}

TEST(PreprocessorTest, DifferenceImageGainsMassAtTheNewAngleAndLosesItAtTheOld) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd out;
  const double from = -0.8, to = 0.9;
  ASSERT_TRUE(p->Process(BarFrame(from), 0.0, &out).ok());
  ASSERT_TRUE(p->Process(BarFrame(to), 0.0, &out).ok());
  const cv::Mat diff = ToImage(out, 300, 15, 20);
  const Moments gained = PositiveMoments(diff, +1.0);
  const Moments lost = PositiveMoments(diff, -1.0);
  EXPECT_NEAR(AngleDiff(AngleAroundCentre(gained, 15, 20), to), 0.0, 0.15);
  EXPECT_NEAR(AngleDiff(AngleAroundCentre(lost, 15, 20), from), 0.0, 0.15);
  EXPECT_NEAR(gained.mass / lost.mass, 1.0, 0.1);
}

TEST(PreprocessorTest, BlurOrderMakesLittleDifference) {
  PreprocessorOptions before;
  before.blur_order = BlurOrder::kBeforeDownsample;
  auto a = Preprocessor::Create({});
  auto b = Preprocessor::Create(before);
  ASSERT_TRUE(a.ok() && b.ok());
  for (double phi : {0.0, 1.0, -2.5}) {
    auto ia = a->FeatureImage(BarFrame(phi));
    auto ib = b->FeatureImage(BarFrame(phi));
    ASSERT_TRUE(ia.ok() && ib.ok());
    const double rel = cv::norm(*ia - *ib) / cv::norm(*ib);
    EXPECT_LT(rel, 0.1) << "phi " << phi;
  }
}

TEST(PreprocessorTest, BlockPathEqualsDirectAreaAverage) {
  PreprocessorOptions o;
  o.blur_sigma_fraction = 0.0;
  auto p = Preprocessor::Create(o);
  ASSERT_TRUE(p.ok());
  cv::Mat frame(480, 640, CV_8UC3);
  cv::randu(frame, cv::Scalar::all(0), cv::Scalar::all(256));
  auto img = p->FeatureImage(frame);
  ASSERT_TRUE(img.ok());
  for (int r = 0; r < 15; ++r) {
    for (int c = 0; c < 20; ++c) {
      double sum = 0.0;
      for (int y = 32 * r; y < 32 * (r + 1); ++y) {
        for (int x = 32 * c; x < 32 * (c + 1); ++x) {
          const cv::Vec3b px = frame.at<cv::Vec3b>(y, x);
          sum += (2.0 * px[2] - px[1] - px[0]) / 3.0 / 255.0;
        }
      }
      EXPECT_NEAR(img->at<double>(r, c), sum / (32 * 32), 1e-12);
    }
  }
}

TEST(PreprocessorTest, NonIntegerRatioFramesWork) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  cv::Mat frame(490, 650, CV_8UC3, cv::Scalar(30, 60, 240));
  auto img = p->FeatureImage(frame);
  ASSERT_TRUE(img.ok());
  const double expected = (2.0 * 240 - 60 - 30) / 3.0 / 255.0;
  for (int r = 0; r < 15; ++r) {
    for (int c = 0; c < 20; ++c) EXPECT_NEAR(img->at<double>(r, c), expected, 1e-6);  // OpenCV area weights are float
  }
  // The bar still lands where it should.
  img = p->FeatureImage(BarFrame(1.0, 650, 490));
  ASSERT_TRUE(img.ok());
  EXPECT_NEAR(AngleDiff(AngleAroundCentre(PositiveMoments(*img), 15, 20), 1.0), 0.0, 0.1);
}

TEST(PreprocessorTest, RejectsFramesItCannotUse) {
  auto p = Preprocessor::Create({});
  ASSERT_TRUE(p.ok());
  Eigen::VectorXd out = Eigen::VectorXd::Constant(3, 7.0);
  EXPECT_THAT(p->Process(cv::Mat(), 0.0, &out).message(), HasSubstr("empty"));
  EXPECT_THAT(p->Process(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)), 0.0, &out).message(),
              HasSubstr("expected 8-bit BGR"));
  EXPECT_THAT(p->Process(cv::Mat(10, 10, CV_8UC3, cv::Scalar(0)), 0.0, &out).message(),
              HasSubstr("at least the feature size 20x15"));
  EXPECT_EQ(out.size(), 3);  // untouched on error
}

}  // namespace
}  // namespace reps
