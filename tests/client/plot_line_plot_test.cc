#include <cmath>
#include <string>
#include <vector>

#include "client/plot/colormap.h"
#include "client/plot/line_plot.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/client/plot_test_util.h"

namespace reps {
namespace plot {
namespace {

using ::testing::HasSubstr;
using testing_plot::ColorDistance;

// Fixed limits so tests can compute where data lands.
LinePlotOptions FixedOptions() {
  LinePlotOptions o;
  o.title = "Learning curve";
  o.x.label = "roll-outs";
  o.y.label = "mean reward per step";
  o.x.min = 0.0;
  o.x.max = 10.0;
  o.y.min = 0.0;
  o.y.max = 4.0;
  return o;
}

cv::Point DataPixel(const cv::Rect& a, double x, double y) {  // for FixedOptions' limits
  return cv::Point(static_cast<int>(std::lround(a.x + x / 10.0 * a.width)),
                   static_cast<int>(std::lround(a.y + (1.0 - y / 4.0) * a.height)));
}

Series Flat(const std::string& label, double y, std::vector<double> band = {}) {
  Series s;
  s.label = label;
  for (int i = 0; i <= 10; ++i) {
    s.x.push_back(i);
    s.y.push_back(y);
  }
  s.band = std::move(band);
  return s;
}

TEST(LinePlotTest, WritesAPngOfTheRequestedSizeThatIsNotBlank) {
  LinePlotOptions o = FixedOptions();
  o.width = 800;
  o.height = 500;
  LinePlot plot(o);
  ASSERT_TRUE(plot.AddSeries(Flat("eps = 0.5", 2.0)).ok());
  const std::string path = testing_plot::OutputPath("plot_line_size.png");
  ASSERT_TRUE(plot.WritePng(path).ok());
  const cv::Mat image = cv::imread(path);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.cols, 800);
  EXPECT_EQ(image.rows, 500);
  EXPECT_GT(testing_plot::InkPixels(image), 2000);
}

TEST(LinePlotTest, ALongTitleStaysInsideTheFigure) {
  LinePlotOptions o = FixedOptions();
  o.width = 600;
  o.height = 400;
  o.title = "robot (init joints::-0.4/-0.3/-0.2/-0.1/0/0.1/0.2/0.3/0.4/0.5), rff L=1000, eps "
            "0.8: mean over 3 trials";
  LinePlot plot(o);
  ASSERT_TRUE(plot.AddSeries(Flat("eps = 0.8", 2.0)).ok());
  const std::string path = testing_plot::OutputPath("plot_line_long_title.png");
  ASSERT_TRUE(plot.WritePng(path).ok());
  const cv::Mat image = cv::imread(path);
  ASSERT_FALSE(image.empty());
  // The title row has ink, but none in the outer margins on either side.
  const cv::Mat title_rows = image.rowRange(0, 30);
  EXPECT_GT(testing_plot::InkPixels(title_rows), 100);
  EXPECT_EQ(testing_plot::InkPixels(title_rows.colRange(0, 6).clone()), 0);
  EXPECT_EQ(testing_plot::InkPixels(title_rows.colRange(o.width - 6, o.width).clone()), 0);
}

TEST(LinePlotTest, LinesAndLegendSwatchesHaveTheirSeriesColours) {
  LinePlot plot(FixedOptions());
  ASSERT_TRUE(plot.AddSeries(Flat("low", 1.0)).ok());
  ASSERT_TRUE(plot.AddSeries(Flat("high", 3.0)).ok());
  LinePlotLayout layout;
  absl::StatusOr<cv::Mat> image = plot.Render(&layout);
  ASSERT_TRUE(image.ok()) << image.status();
  // Midway between markers the line itself shows the colour.
  EXPECT_LT(ColorDistance(*image, DataPixel(layout.area, 4.5, 1.0), SeriesColor(0)), 40);
  EXPECT_LT(ColorDistance(*image, DataPixel(layout.area, 4.5, 3.0), SeriesColor(1)), 40);
  ASSERT_EQ(layout.legend_swatch.size(), 2u);
  EXPECT_LT(ColorDistance(*image, layout.legend_swatch[0], SeriesColor(0)), 10);
  EXPECT_LT(ColorDistance(*image, layout.legend_swatch[1], SeriesColor(1)), 10);
  // The legend text is dark ink right of the swatches.
  const cv::Rect text(layout.legend_swatch[0].x + 24, layout.legend.y, 40, layout.legend.height);
  EXPECT_GT(testing_plot::InkPixels((*image)(text & layout.legend)), 30);
}

// A label longer than the plot is wide (a CSV's file name used as the label) keeps the legend
// inside the plot area, on the area's right side, with the label cut (before, the box grew to
// the label's width, off the image's left edge and over the y axis).
TEST(LinePlotTest, ALongLegendLabelIsCutToFitInsideTheArea) {
  LinePlot plot(FixedOptions());
  const std::string long_label =
      "results/selection/s17-rff1500-seeds-202-eval-777-twenty-iterations-ten-trials-and-more";
  ASSERT_TRUE(plot.AddSeries(Flat(long_label, 1.0)).ok());
  ASSERT_TRUE(plot.AddSeries(Flat("short", 3.0)).ok());
  LinePlotLayout layout;
  absl::StatusOr<cv::Mat> image = plot.Render(&layout);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_LE(layout.legend.width, layout.area.width * 0.55 + 1);
  EXPECT_EQ(layout.legend & layout.area, layout.legend);  // wholly inside the area
  ASSERT_EQ(layout.legend_swatch.size(), 2u);
  EXPECT_LT(ColorDistance(*image, layout.legend_swatch[0], SeriesColor(0)), 10);
  EXPECT_LT(ColorDistance(*image, layout.legend_swatch[1], SeriesColor(1)), 10);
}

// A series of more points than get markers has none in the legend either (before, its swatch
// showed a marker the line did not have).
TEST(LinePlotTest, TheLegendSwatchHasAMarkerOnlyWhenTheLineHasThem) {
  for (const int points : {11, 300}) {
    Series s;
    s.label = "curve";
    for (int i = 0; i < points; ++i) {
      s.x.push_back(i);
      s.y.push_back(1.0);
    }
    LinePlot plot(FixedOptions());
    ASSERT_TRUE(plot.AddSeries(std::move(s)).ok());
    LinePlotLayout layout;
    absl::StatusOr<cv::Mat> image = plot.Render(&layout);
    ASSERT_TRUE(image.ok()) << image.status();
    ASSERT_EQ(layout.legend_swatch.size(), 1u);
    // 3 pixels above the swatch's centre: inside a marker disc (radius 3.5), off the 2-pixel line.
    const cv::Point above = layout.legend_swatch[0] - cv::Point(0, 3);
    if (points == 11) {
      EXPECT_LT(ColorDistance(*image, above, SeriesColor(0)), 40) << points;
    } else {
      EXPECT_GT(ColorDistance(*image, above, SeriesColor(0)), 100) << points;
    }
  }
}

TEST(LinePlotTest, AutomaticLegendAvoidsTheData) {
  LinePlot plot(FixedOptions());
  ASSERT_TRUE(plot.AddSeries(Flat("top", 3.8)).ok());  // a line along the top of the area
  LinePlotLayout layout;
  ASSERT_TRUE(plot.Render(&layout).ok());
  EXPECT_GT(layout.legend.y, layout.area.y + layout.area.height / 2);
}

TEST(LinePlotTest, AutomaticLegendGoesToAnEdgeMiddleWhenEveryCornerHasData) {
  LinePlot plot(FixedOptions());
  ASSERT_TRUE(plot.AddSeries(Flat("top", 3.8)).ok());
  ASSERT_TRUE(plot.AddSeries(Flat("bottom", 0.2)).ok());
  LinePlotLayout layout;
  ASSERT_TRUE(plot.Render(&layout).ok());
  const int centre = layout.legend.y + layout.legend.height / 2;
  EXPECT_NEAR(centre, layout.area.y + layout.area.height / 2, 2);
  EXPECT_GT(layout.legend.x, layout.area.x + layout.area.width / 2);  // the right edge first
}

TEST(LinePlotTest, ShadedBandTintsAroundTheLine) {
  LinePlot plot(FixedOptions());
  ASSERT_TRUE(plot.AddSeries(Flat("mean +- 2 s.e.", 2.0, std::vector<double>(11, 1.0))).ok());
  LinePlotLayout layout;
  absl::StatusOr<cv::Mat> image = plot.Render(&layout);
  ASSERT_TRUE(image.ok());
  const cv::Vec3b inside = image->at<cv::Vec3b>(DataPixel(layout.area, 4.5, 2.6));
  const cv::Vec3b outside = image->at<cv::Vec3b>(DataPixel(layout.area, 4.5, 3.5));
  EXPECT_EQ(outside, cv::Vec3b(255, 255, 255));
  EXPECT_NE(inside, cv::Vec3b(255, 255, 255));
  // The tint leans towards the series colour (blue: B stays high, R drops).
  EXPECT_GT(inside[0], inside[2]);
}

TEST(LinePlotTest, ErrorBarsAreDrawnAtThePoints) {
  LinePlotOptions o = FixedOptions();
  o.band_style = BandStyle::kErrorBars;
  LinePlot plot(o);
  ASSERT_TRUE(plot.AddSeries(Flat("bars", 2.0, std::vector<double>(11, 1.0))).ok());
  LinePlotLayout layout;
  absl::StatusOr<cv::Mat> image = plot.Render(&layout);
  ASSERT_TRUE(image.ok());
  EXPECT_LT(ColorDistance(*image, DataPixel(layout.area, 5.0, 2.7), SeriesColor(0)), 60);
  EXPECT_EQ(image->at<cv::Vec3b>(DataPixel(layout.area, 4.5, 2.7)), cv::Vec3b(255, 255, 255));
}

TEST(LinePlotTest, AutomaticLimitsIncludeEveryPointAndBand) {
  LinePlot plot(LinePlotOptions{});
  Series s;
  s.label = "curve";
  s.x = {0, 30, 40, 220};
  s.y = {-95, -60, -40, -15};
  s.band = {3, 5, 5, 2};
  ASSERT_TRUE(plot.AddSeries(s).ok());
  EXPECT_TRUE(plot.Render().ok());
}

TEST(LinePlotTest, RejectsBadSeriesWithClearMessages) {
  LinePlot plot(FixedOptions());
  Series empty;
  empty.label = "e";
  EXPECT_THAT(plot.AddSeries(empty).message(), HasSubstr("series 0 ('e'): no points"));
  Series mismatch = Flat("m", 1.0);
  mismatch.y.pop_back();
  EXPECT_THAT(plot.AddSeries(mismatch).message(), HasSubstr("y has 10 values but x has 11"));
  Series nan = Flat("n", 1.0);
  nan.y[3] = std::nan("");
  EXPECT_THAT(plot.AddSeries(nan).message(), HasSubstr("y[3] must be finite, got nan"));
  Series band = Flat("b", 1.0, {1.0, 2.0});
  EXPECT_THAT(plot.AddSeries(band).message(), HasSubstr("band has 2 values but x has 11"));
  Series negative = Flat("neg", 1.0, std::vector<double>(11, -1.0));
  EXPECT_THAT(plot.AddSeries(negative).message(), HasSubstr("band[0] must be >= 0"));
  EXPECT_EQ(plot.num_series(), 0);
  EXPECT_THAT(plot.Render().status().message(), HasSubstr("no series"));
}

TEST(LinePlotTest, RejectsBadOptions) {
  LinePlotOptions o = FixedOptions();
  o.width = 50;
  LinePlot plot(o);
  ASSERT_TRUE(plot.AddSeries(Flat("a", 1.0)).ok());
  EXPECT_THAT(plot.Render().status().message(), HasSubstr("figure size 50 x 600"));
  LinePlotOptions thick = FixedOptions();
  thick.line_thickness = 0;
  EXPECT_THAT(thick.Validate().message(), HasSubstr("line_thickness"));
}

TEST(LinePlotTest, WritePngReportsAnUnwritablePath) {
  LinePlot plot(FixedOptions());
  ASSERT_TRUE(plot.AddSeries(Flat("a", 1.0)).ok());
  EXPECT_EQ(plot.WritePng("/nonexistent-dir/curve.png").code(),
            absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace plot
}  // namespace reps
