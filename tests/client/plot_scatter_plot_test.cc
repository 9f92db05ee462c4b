#include <cmath>
#include <string>

#include "client/plot/phase_plot.h"
#include "client/plot/scatter_plot.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/client/plot_test_util.h"

namespace reps {
namespace plot {
namespace {

using ::testing::HasSubstr;
using testing_plot::ColorDistance;

ScatterPlotOptions Options() {
  ScatterPlotOptions o;
  o.title = "Phase space";
  o.x.label = "theta (rad)";
  o.y.label = "dtheta/dt (rad/s)";
  o.x.min = 0.0;
  o.x.max = 10.0;
  o.y.min = 0.0;
  o.y.max = 10.0;
  o.colorbar_label = "torque (Nm)";
  o.value_min = -30.0;
  o.value_max = 30.0;
  return o;
}

cv::Point Pixel(const cv::Rect& a, double x, double y) {
  return cv::Point(static_cast<int>(std::lround(a.x + x / 10.0 * a.width)),
                   static_cast<int>(std::lround(a.y + (1.0 - y / 10.0) * a.height)));
}

TEST(ScatterPlotTest, WritesAPngAndColoursPointsAndSegmentsByValue) {
  ScatterPlot plot(Options());
  ColoredPoints p;
  p.x = {2, 8, 8};
  p.y = {5, 5, 2};
  p.value = {-30, 30, 0};
  p.marker_radius = 4;
  ASSERT_TRUE(plot.AddPoints(p).ok());
  cv::Rect area;
  absl::StatusOr<cv::Mat> image = plot.Render(&area);
  ASSERT_TRUE(image.ok()) << image.status();
  // The first segment takes the colour of its first point (-30: the low end of the map).
  EXPECT_LT(ColorDistance(*image, Pixel(area, 5, 5), MapColor(ColorMap::kDiverging, 0.0)), 40);
  EXPECT_LT(ColorDistance(*image, Pixel(area, 8, 5), MapColor(ColorMap::kDiverging, 1.0)), 10);
  EXPECT_LT(ColorDistance(*image, Pixel(area, 8, 3.5), MapColor(ColorMap::kDiverging, 1.0)), 40);
  const std::string path = testing_plot::OutputPath("plot_scatter.png");
  ASSERT_TRUE(plot.WritePng(path).ok());
  const cv::Mat back = cv::imread(path);
  EXPECT_EQ(back.cols, 900);
  EXPECT_EQ(back.rows, 650);
}

TEST(ScatterPlotTest, DoesNotJoinPointsAcrossAJump) {
  ScatterPlot plot(Options());
  ColoredPoints p;
  p.x = {1, 9};
  p.y = {5, 5};
  p.value = {0, 0};
  p.break_jump = 4.0;
  ASSERT_TRUE(plot.AddPoints(p).ok());
  cv::Rect area;
  absl::StatusOr<cv::Mat> image = plot.Render(&area);
  ASSERT_TRUE(image.ok());
  EXPECT_EQ(image->at<cv::Vec3b>(Pixel(area, 5.1, 5)), cv::Vec3b(255, 255, 255));
}

TEST(ScatterPlotTest, RejectsBadInputs) {
  ScatterPlot plot(Options());
  EXPECT_THAT(plot.Render().status().message(), HasSubstr("no points"));
  ColoredPoints p;
  p.x = {1, 2};
  p.y = {1, 2};
  p.value = {0};
  EXPECT_THAT(plot.AddPoints(p).message(), HasSubstr("value has 1 entries but x has 2"));
  p.value = {0, std::nan("")};
  EXPECT_THAT(plot.AddPoints(p).message(), HasSubstr("value[1] must be finite"));
  p.value = {0, 0};
  p.y = {1, NAN};
  EXPECT_THAT(plot.AddPoints(p).message(), HasSubstr("point 1"));
}

TEST(PhasePlotTest, WritesThePngWithTorqueSymmetricAboutZero) {
  PhaseTrajectory a{{-3.1, -2.0, -1.0, 0.0}, {0.0, 2.0, 3.0, 0.5}, {-1.0, 2.0, 0.0, 0.5}};
  PhasePlotOptions o;
  o.title = "robot: 1 roll-out";
  const std::string path = testing_plot::OutputPath("plot_phase.png");
  ASSERT_TRUE(WritePhasePlot({a, PhaseTrajectory{}}, o, path).ok());
  const cv::Mat back = cv::imread(path);
  EXPECT_EQ(back.cols, 900);
  EXPECT_EQ(back.rows, 650);
  // The colour scale is [-2, 2] (the largest |torque|), not the data's [-1, 2].
  EXPECT_EQ(SymmetricTorqueLimit({a}), 2.0);
  EXPECT_EQ(SymmetricTorqueLimit({PhaseTrajectory{{0.0}, {0.0}, {-3.5}}, a}), 3.5);
  EXPECT_EQ(SymmetricTorqueLimit({PhaseTrajectory{{0.0}, {0.0}, {0.0}}}), 0.0);
}

TEST(PhasePlotTest, RejectsEmptyAndRaggedTrajectories) {
  const std::string path = testing_plot::OutputPath("plot_phase_bad.png");
  EXPECT_THAT(WritePhasePlot({PhaseTrajectory{}}, {}, path).message(),
              HasSubstr("no trajectory has a point"));
  PhaseTrajectory ragged{{0.0, 1.0}, {0.0, 1.0}, {0.0}};
  EXPECT_THAT(WritePhasePlot({ragged}, {}, path).message(),
              HasSubstr("trajectory 0 has 2 angles, 2 velocities and 1 torques"));
}

}  // namespace
}  // namespace plot
}  // namespace reps
