#include <cmath>
#include <string>
#include <vector>

#include "client/plot/heat_map.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/client/plot_test_util.h"

namespace reps {
namespace plot {
namespace {

using ::testing::HasSubstr;
using testing_plot::ColorDistance;

// Left half of the grid at -1, right half at +1, over [0, 4] x [0, 2].
Eigen::MatrixXd Halves() {
  Eigen::MatrixXd z(10, 20);
  z.leftCols(10).setConstant(-1.0);
  z.rightCols(10).setConstant(1.0);
  return z;
}

cv::Point Pixel(const cv::Rect& a, double x, double y) {  // for the [0, 4] x [0, 2] grid
  return cv::Point(static_cast<int>(std::lround(a.x + x / 4.0 * a.width)),
                   static_cast<int>(std::lround(a.y + (1.0 - y / 2.0) * a.height)));
}

HeatMapOptions Options() {
  HeatMapOptions o;
  o.title = "Policy mean";
  o.x.label = "theta (rad)";
  o.y.label = "dtheta/dt (rad/s)";
  o.colorbar_label = "torque (Nm)";
  return o;
}

TEST(HeatMapTest, WritesAPngOfTheRequestedSize) {
  HeatMapOptions o = Options();
  o.width = 700;
  o.height = 500;
  HeatMap map(o);
  ASSERT_TRUE(map.SetValues(Halves(), 0, 4, 0, 2).ok());
  const std::string path = testing_plot::OutputPath("plot_heat_map_size.png");
  ASSERT_TRUE(map.WritePng(path).ok());
  const cv::Mat image = cv::imread(path);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.cols, 700);
  EXPECT_EQ(image.rows, 500);
}

TEST(HeatMapTest, CellsTakeTheirColourMapColours) {
  HeatMap map(Options());
  ASSERT_TRUE(map.SetValues(Halves(), 0, 4, 0, 2).ok());
  cv::Rect area;
  absl::StatusOr<cv::Mat> image = map.Render(&area);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_LT(ColorDistance(*image, Pixel(area, 1.0, 1.0), MapColor(ColorMap::kDiverging, 0.0)), 2);
  EXPECT_LT(ColorDistance(*image, Pixel(area, 3.0, 1.0), MapColor(ColorMap::kDiverging, 1.0)), 2);
  // The colour bar right of the area runs from the high colour at the top to the low one.
  const int bar_x = area.br().x + 16 + 9;
  EXPECT_LT(ColorDistance(*image, {bar_x, area.y + 2}, MapColor(ColorMap::kDiverging, 1.0)), 12);
  EXPECT_LT(ColorDistance(*image, {bar_x, area.br().y - 2}, MapColor(ColorMap::kDiverging, 0.0)),
            12);
}

TEST(HeatMapTest, FixedColourLimitsClampValues) {
  HeatMapOptions o = Options();
  o.value_min = -10.0;
  o.value_max = 10.0;
  HeatMap map(o);
  ASSERT_TRUE(map.SetValues(Halves(), 0, 4, 0, 2).ok());
  cv::Rect area;
  absl::StatusOr<cv::Mat> image = map.Render(&area);
  ASSERT_TRUE(image.ok());
  EXPECT_LT(ColorDistance(*image, Pixel(area, 1.0, 1.0), MapColor(ColorMap::kDiverging, 0.45)), 2);
}

TEST(HeatMapTest, PathsAreDrawnOnTopAndBrokenAtJumps) {
  HeatMap map(Options());
  ASSERT_TRUE(map.SetValues(Halves(), 0, 4, 0, 2).ok());
  Path p;
  p.x = {0.5, 1.0, 3.5, 3.8};  // the step from 1.0 to 3.5 is a wrap, not a segment
  p.y = {1.5, 1.5, 0.5, 0.5};
  p.break_jump = 2.0;
  p.mark_start = false;
  ASSERT_TRUE(map.AddPath(p).ok());
  cv::Rect area;
  absl::StatusOr<cv::Mat> image = map.Render(&area);
  ASSERT_TRUE(image.ok());
  EXPECT_LT(ColorDistance(*image, Pixel(area, 0.75, 1.5), cv::Scalar(0, 0, 0)), 40);
  EXPECT_LT(ColorDistance(*image, Pixel(area, 3.65, 0.5), cv::Scalar(0, 0, 0)), 40);
  // Midway along the wrap the heat map shows through.
  EXPECT_LT(ColorDistance(*image, Pixel(area, 2.25, 1.0), MapColor(ColorMap::kDiverging, 1.0)), 2);
}

TEST(HeatMapTest, RejectsBadInputs) {
  HeatMap map(Options());
  EXPECT_THAT(map.Render().status().message(), HasSubstr("no values"));
  EXPECT_THAT(map.SetValues(Eigen::MatrixXd(0, 0), 0, 1, 0, 1).message(), HasSubstr("empty"));
  Eigen::MatrixXd nan = Halves();
  nan(2, 3) = std::nan("");
  EXPECT_THAT(map.SetValues(nan, 0, 4, 0, 2).message(), HasSubstr("values(2, 3)"));
  EXPECT_THAT(map.SetValues(Halves(), 4, 0, 0, 2).message(), HasSubstr("increasing"));
  Path empty;
  EXPECT_THAT(map.AddPath(empty).message(), HasSubstr("path 0: no points"));
  Path mismatch;
  mismatch.x = {1, 2};
  mismatch.y = {1};
  EXPECT_THAT(map.AddPath(mismatch).message(), HasSubstr("y has 1 values but x has 2"));
  Path inf;
  inf.x = {1, INFINITY};
  inf.y = {1, 1};
  EXPECT_THAT(map.AddPath(inf).message(), HasSubstr("point 1"));
  HeatMapOptions bad = Options();
  bad.value_min = 1.0;
  bad.value_max = 0.0;
  EXPECT_FALSE(bad.Validate().ok());
}

}  // namespace
}  // namespace plot
}  // namespace reps
