#include <cmath>
#include <limits>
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

// A jump in y breaks the line too (a wrapped angle on the y axis), and only with y_break_jump:
// without it the same points are joined.
TEST(ScatterPlotTest, DoesNotJoinPointsAcrossAJumpInY) {
  for (const bool broken : {true, false}) {
    ScatterPlot plot(Options());
    ColoredPoints p;
    p.x = {5, 5};
    p.y = {1, 9};
    p.value = {30, 30};
    if (broken) p.y_break_jump = 4.0;
    ASSERT_TRUE(plot.AddPoints(p).ok());
    cv::Rect area;
    absl::StatusOr<cv::Mat> image = plot.Render(&area);
    ASSERT_TRUE(image.ok());
    const cv::Vec3b mid = image->at<cv::Vec3b>(Pixel(area, 5, 5.1));
    if (broken) {
      EXPECT_EQ(mid, cv::Vec3b(255, 255, 255));
    } else {
      EXPECT_NE(mid, cv::Vec3b(255, 255, 255));
    }
  }
}

// WritePhasePlot breaks each trajectory where its own velocity_break_jump says: an angle on the
// y axis that wraps draws no line across the plot.
TEST(PhasePlotTest, EachTrajectoryBreaksOnItsOwnAxes) {
  const auto render = [](double velocity_break_jump) {
    PhaseTrajectory t{{0.0, 0.0}, {4.6, -1.5}, {1.0, 1.0}};
    t.angle_break_jump = std::numeric_limits<double>::infinity();
    t.velocity_break_jump = velocity_break_jump;
    const std::string path = testing_plot::OutputPath("plot_phase_y_wrap.png");
    EXPECT_TRUE(WritePhasePlot({t}, {}, path).ok());
    return cv::imread(path);
  };
  const cv::Mat joined = render(std::numeric_limits<double>::infinity());
  const cv::Mat broken = render(M_PI);
  ASSERT_FALSE(joined.empty());
  ASSERT_FALSE(broken.empty());
  // The x data is one value, so the plot's centre column is where the line would run; half-way
  // up, between the two points, only the joined plot has it.
  const auto coloured_rows = [](const cv::Mat& m) {
    int n = 0;
    for (int row = m.rows * 2 / 5; row < m.rows * 3 / 5; ++row) {
      for (int col = 0; col < m.cols * 4 / 5; ++col) {
        const cv::Vec3b p = m.at<cv::Vec3b>(row, col);
        if (p[2] > 150 && p[0] < 100 && p[1] < 100) {  // the top of the diverging map: red
          ++n;
          break;
        }
      }
    }
    return n;
  };
  EXPECT_GT(coloured_rows(joined), 10);
  EXPECT_EQ(coloured_rows(broken), 0);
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
