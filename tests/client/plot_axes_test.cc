#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "client/plot/axes.h"
#include "client/plot/canvas.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/client/plot_test_util.h"

namespace reps {
namespace plot {
namespace {

using ::testing::DoubleNear;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Pointwise;
namespace fs = std::filesystem;

AxisSpec Labelled(const std::string& label) {
  AxisSpec s;
  s.label = label;
  return s;
}

TEST(FitTextTest, KeepsShrinksOrElidesToTheWidth) {
  const TextStyle style;  // scale 0.5
  const std::string short_text = "pendulum";
  auto [same, same_style] = FitText(short_text, style, 400);
  EXPECT_EQ(same, short_text);
  EXPECT_EQ(same_style.scale, style.scale);
  // A little too wide: the same text, smaller, within the width.
  const int w = TextSize(short_text, style).width;
  auto [shrunk, shrunk_style] = FitText(short_text, style, w * 4 / 5);
  EXPECT_EQ(shrunk, short_text);
  EXPECT_LT(shrunk_style.scale, style.scale);
  EXPECT_GE(shrunk_style.scale, 0.6 * style.scale);
  EXPECT_LE(TextSize(shrunk, shrunk_style).width, w * 4 / 5);
  // Far too wide: 60 % of the scale and cut, ending in "...", within the width.
  const std::string long_text(200, 'x');
  auto [cut, cut_style] = FitText(long_text, style, 300);
  EXPECT_DOUBLE_EQ(cut_style.scale, 0.6 * style.scale);
  ASSERT_GE(cut.size(), 4u);
  EXPECT_EQ(cut.substr(cut.size() - 3), "...");
  EXPECT_LT(cut.size(), long_text.size());
  EXPECT_LE(TextSize(cut, cut_style).width, 300);
  EXPECT_GT(TextSize(cut + "x", cut_style).width, 300 - TextSize("...", cut_style).width - 1);
}

// UTF-8 labels are drawn in ASCII: the signs this project writes spelled out, any other sign one
// '?' (before, OpenCV drew one '?' per byte: "eps = 0.5" came out as "?? = 0.5").
TEST(AsciiTextTest, SpellsKnownSignsAndMarksOthersOnce) {
  EXPECT_EQ(AsciiText("pendulum, eps 0.5"), "pendulum, eps 0.5");
  EXPECT_EQ(AsciiText("\u03b5 = 0.5 (\u03b7\u2192\u221e)"), "eps = 0.5 (eta->inf)");
  EXPECT_EQ(AsciiText("\u2212" "19.3 \u00b1 2.9, \u03b8\u0307"), "-19.3 +- 2.9, theta?");
  EXPECT_EQ(AsciiText("caf\u00e9 \U0001F600!"), "caf? ?!");
  EXPECT_EQ(AsciiText("\xff\xfe"), "??");  // stray bytes: one '?' each, nothing dropped
  // Measured and drawn as the ASCII text: the same width.
  const TextStyle style;
  EXPECT_EQ(TextSize("\u03b5 = 0.5", style).width, TextSize("eps = 0.5", style).width);
}

TEST(EllipsizeTest, CutsOnlyWhatDoesNotFit) {
  const TextStyle style;
  EXPECT_EQ(Ellipsize("short", style, 400), "short");
  const std::string cut = Ellipsize(std::string(100, 'x'), style, 200);
  EXPECT_EQ(cut.substr(cut.size() - 3), "...");
  EXPECT_LE(TextSize(cut, style).width, 200);
  EXPECT_GT(TextSize(cut, style).width, 150);
}

TEST(NiceTicksTest, UnitRangeGetsSteps) {
  EXPECT_THAT(NiceTicks(0.0, 1.0, 6),
              Pointwise(DoubleNear(1e-12), std::vector<double>{0.0, 0.2, 0.4, 0.6, 0.8, 1.0}));
}

TEST(NiceTicksTest, NegativeRewardRangeUsesRoundSteps) {
  const std::vector<double> t = NiceTicks(-97.0, -12.0, 6);
  ASSERT_GE(t.size(), 4u);
  EXPECT_GE(t.front(), -97.0);
  EXPECT_LE(t.back(), -12.0);
  const double step = t[1] - t[0];
  EXPECT_DOUBLE_EQ(step, 20.0);
  for (double v : t) EXPECT_DOUBLE_EQ(std::fmod(v, 20.0), 0.0);
}

TEST(NiceTicksTest, IntegerAxesGetIntegerSteps) {
  // An iteration axis 1..15 padded: the plain step is 2.5 (ticks 2.5, 7.5, 12.5), the
  // integer one the next integer step, 5.
  const std::vector<double> plain = NiceTicks(0.3, 15.7, 8);
  ASSERT_GE(plain.size(), 2u);
  EXPECT_DOUBLE_EQ(plain[1] - plain[0], 2.5);
  const std::vector<double> t = NiceTicks(0.3, 15.7, 8, true);
  EXPECT_THAT(t, ElementsAre(5.0, 10.0, 15.0));
  EXPECT_THAT(FormatTicks(t), ElementsAre("5", "10", "15"));
  // Ranges narrower than the smallest nice step: never a fractional tick.
  EXPECT_THAT(NiceTicks(1.0, 3.0, 6, true), ElementsAre(1.0, 2.0, 3.0));
  EXPECT_THAT(NiceTicks(0.7, 1.6, 6, true), ElementsAre(1.0));
  EXPECT_THAT(NiceTicks(-0.02, 0.04, 6, true), ElementsAre(0.0));
  // Large counts keep the usual 1-2-2.5-5 steps (25 is an integer).
  EXPECT_THAT(NiceTicks(0.0, 100.0, 5, true), ElementsAre(0.0, 25.0, 50.0, 75.0, 100.0));
}

TEST(NiceTicksTest, EmptyOrInvalidRangeGivesNoTicks) {
  EXPECT_TRUE(NiceTicks(1.0, 1.0, 5).empty());
  EXPECT_TRUE(NiceTicks(0.0, NAN, 5).empty());
}

TEST(FormatTicksTest, UsesFewestDecimalsAndNoNegativeZero) {
  EXPECT_THAT(FormatTicks({-0.5, 0.0, 0.5}), ElementsAre("-0.5", "0.0", "0.5"));
  EXPECT_THAT(FormatTicks({0, 50, 100}), ElementsAre("0", "50", "100"));
  EXPECT_THAT(FormatTicks({0.25, 0.5}), ElementsAre("0.25", "0.50"));
  EXPECT_THAT(FormatTicks({-1e-17, 1.0}), ElementsAre("0", "1"));
  // Large or tiny values: three significant digits, more where labels would repeat (before,
  // every tick of a narrow range around -1.23e8 read "-1.23e+08").
  EXPECT_THAT(FormatTicks({1e6, 2e6, 3e6}), ElementsAre("1e+06", "2e+06", "3e+06"));
  const std::vector<double> narrow = NiceTicks(-1.2302e8, -1.2298e8, 5, false);
  const std::vector<std::string> labels = FormatTicks(narrow);
  ASSERT_GE(labels.size(), 3u);
  for (size_t i = 1; i < labels.size(); ++i) EXPECT_NE(labels[i], labels[i - 1]) << i;
  EXPECT_THAT(FormatTicks({1e-5, 1.5e-5}), ElementsAre("1e-05", "1.5e-05"));
}

TEST(AxisLimitsTest, PadsDataAndHonoursFixedLimits) {
  AxisSpec spec;
  auto lim = AxisLimits(spec, 0.0, 10.0, 0.1);
  EXPECT_DOUBLE_EQ(lim.first, -1.0);
  EXPECT_DOUBLE_EQ(lim.second, 11.0);
  spec.min = 0.0;
  lim = AxisLimits(spec, 0.0, 10.0, 0.1);
  EXPECT_DOUBLE_EQ(lim.first, 0.0);
  EXPECT_DOUBLE_EQ(lim.second, 11.0);
}

TEST(AxisLimitsTest, WidensADegenerateRange) {
  const auto lim = AxisLimits(AxisSpec{}, 3.0, 3.0, 0.1);
  EXPECT_LT(lim.first, 3.0);
  EXPECT_GT(lim.second, 3.0);
}

TEST(AxisSpecTest, RejectsInvertedLimitsAndUnmatchedTickLabels) {
  AxisSpec spec;
  spec.min = 2.0;
  spec.max = 1.0;
  EXPECT_THAT(spec.Validate("x axis").message(), HasSubstr("x axis: min 2 must be below max 1"));
  AxisSpec ticks;
  ticks.ticks = {0, 1};
  ticks.tick_labels = {"a"};
  EXPECT_THAT(ticks.Validate("y axis").message(), HasSubstr("1 tick_labels for 2 ticks"));
}

TEST(AxesTest, MapsLimitsToTheAreaCorners) {
  absl::StatusOr<Axes> axes =
      Axes::Create(600, 400, 0, "t", Labelled("x"), {0.0, 10.0}, Labelled("y"), {-1.0, 1.0});
  ASSERT_TRUE(axes.ok()) << axes.status();
  const cv::Rect a = axes->area();
  EXPECT_NEAR(axes->ToPixel(0.0, -1.0).x, a.x, 1e-9);
  EXPECT_NEAR(axes->ToPixel(0.0, -1.0).y, a.br().y, 1e-9);
  EXPECT_NEAR(axes->ToPixel(10.0, 1.0).x, a.br().x, 1e-9);
  EXPECT_NEAR(axes->ToPixel(10.0, 1.0).y, a.y, 1e-9);
  EXPECT_TRUE(axes->Contains(5.0, 0.0));
  EXPECT_FALSE(axes->Contains(11.0, 0.0));
}

TEST(AxesTest, RejectsTinyFiguresAndBadLimits) {
  EXPECT_FALSE(Axes::Create(100, 100, 0, "", {}, {0, 1}, {}, {0, 1}).ok());
  EXPECT_THAT(Axes::Create(600, 400, 0, "", {}, {1, 1}, {}, {0, 1}).status().message(),
              HasSubstr("x limits [1, 1]"));
  EXPECT_THAT(Axes::Create(300, 200, 250, "", {}, {0, 1}, {}, {0, 1}).status().message(),
              HasSubstr("plot area"));
}

TEST(AxesTest, DrawsFrameTicksAndLabels) {
  absl::StatusOr<Axes> axes = Axes::Create(600, 400, 0, "Title", Labelled("roll-outs"),
                                           {0.0, 200.0}, Labelled("reward"), {-100.0, 0.0});
  ASSERT_TRUE(axes.ok());
  cv::Mat image = axes->NewImage();
  axes->DrawGrid(image);
  axes->DrawFrame(image);
  const cv::Rect a = axes->area();
  // The frame is drawn in the foreground colour; the inside stays background.
  EXPECT_EQ(testing_plot::ColorDistance(image, {a.x, a.y + a.height / 2}, {0, 0, 0}), 0);
  // Tick numbers below the area and the y label left of it put ink into the margins.
  EXPECT_GT(testing_plot::InkPixels(image(cv::Rect(0, a.br().y + 2, 600, 400 - a.br().y - 2))), 50);
  EXPECT_GT(testing_plot::InkPixels(image(cv::Rect(0, 0, a.x - 2, 400))), 50);
}

TEST(WritePngTest, WritesAFileThatReadsBack) {
  cv::Mat image(30, 40, CV_8UC3, cv::Scalar(10, 20, 30));
  const std::string path = testing_plot::OutputPath("plot_axes_write.png");
  ASSERT_TRUE(WritePng(image, path).ok());
  const cv::Mat back = cv::imread(path);
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.cols, 40);
  EXPECT_EQ(back.rows, 30);
  EXPECT_EQ(back.at<cv::Vec3b>(5, 5), cv::Vec3b(10, 20, 30));
}

TEST(WritePngTest, RejectsBadPathsAndImages) {
  cv::Mat image(30, 40, CV_8UC3, cv::Scalar(0));
  EXPECT_THAT(WritePng(image, "out.jpg").message(), HasSubstr("must end in .png"));
  EXPECT_THAT(WritePng(cv::Mat(), testing_plot::OutputPath("x.png")).message(),
              HasSubstr("non-empty"));
  // A missing directory names the file asked for (before: only its temporary "x.png.tmp").
  const absl::Status s = WritePng(image, "/nonexistent-dir/x.png");
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(),
              HasSubstr("cannot write '/nonexistent-dir/x.png': No such file or directory"));
}

TEST(WritePngTest, CheckWritableSaysWhatWritingWouldSayAndLeavesNothing) {
  EXPECT_EQ(CheckWritable("/nonexistent-dir/x.png").message(),
            WriteFileAtomically("/nonexistent-dir/x.png", "bytes").message());
  const std::string path = testing_plot::OutputPath("plot_axes_check_writable.csv");
  std::remove(path.c_str());
  EXPECT_TRUE(CheckWritable(path).ok());
  EXPECT_FALSE(std::ifstream(path).good());
  EXPECT_FALSE(std::ifstream(path + ".tmp").good());
  ASSERT_TRUE(WriteFileAtomically(path, "kept").ok());
  std::ofstream(path + ".tmp") << "another writer's";
  EXPECT_TRUE(CheckWritable(path).ok());
  const auto first_line = [](const std::string& file) {
    std::ifstream in(file);
    std::string text;
    std::getline(in, text);
    return text;
  };
  EXPECT_EQ(first_line(path), "kept");  // an existing file and a temporary are untouched
  EXPECT_EQ(first_line(path + ".tmp"), "another writer's");
  std::remove((path + ".tmp").c_str());
  std::remove(path.c_str());
  EXPECT_THAT(CheckWritablePng("/tmp/curve.jpg").message(), HasSubstr("must end in .png"));
  // A directory in the file's place: its rename would fail after the work (before, only then).
  EXPECT_EQ(CheckWritable("/tmp").message(), "cannot write '/tmp': Is a directory");
  EXPECT_THAT(CheckWritablePng("/nonexistent-dir/x.png").message(),
              HasSubstr("cannot write '/nonexistent-dir/x.png'"));
}

std::string Contents(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A symbolic link is written through: the file it names gets the bytes and the link stays
// (before, the rename replaced the link with a file and the linked file kept its old content).
TEST(WriteFileAtomicallyTest, WritesThroughSymbolicLinks) {
  const std::string dir = testing_plot::OutputPath("write_through_links");
  fs::remove_all(dir);
  fs::create_directories(dir + "/runs");
  std::ofstream(dir + "/runs/target.csv") << "old";
  fs::create_symlink("runs/target.csv", dir + "/latest.csv");  // relative to the link's folder
  EXPECT_TRUE(CheckWritable(dir + "/latest.csv").ok());
  ASSERT_TRUE(WriteFileAtomically(dir + "/latest.csv", "new").ok());
  EXPECT_TRUE(fs::is_symlink(dir + "/latest.csv"));
  EXPECT_EQ(Contents(dir + "/runs/target.csv"), "new");
  // A link to a file not there yet creates it; a chain of links is followed.
  fs::create_symlink(dir + "/runs/next.csv", dir + "/dangling.csv");
  fs::create_symlink("dangling.csv", dir + "/chain.csv");
  ASSERT_TRUE(WriteFileAtomically(dir + "/chain.csv", "first").ok());
  EXPECT_TRUE(fs::is_symlink(dir + "/chain.csv"));
  EXPECT_TRUE(fs::is_symlink(dir + "/dangling.csv"));
  EXPECT_EQ(Contents(dir + "/runs/next.csv"), "first");
  // A loop of links is refused, by the check and by the write.
  fs::create_symlink("loop-b", dir + "/loop-a");
  fs::create_symlink("loop-a", dir + "/loop-b");
  EXPECT_THAT(CheckWritable(dir + "/loop-a").message(), HasSubstr("Too many levels"));
  EXPECT_THAT(WriteFileAtomically(dir + "/loop-a", "x").message(), HasSubstr("Too many levels"));
  // Nothing else is left in the folders: no temporary, no probe.
  std::vector<std::string> names;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    names.push_back(e.path().lexically_relative(dir).string());
  }
  std::sort(names.begin(), names.end());
  EXPECT_THAT(names, ElementsAre("chain.csv", "dangling.csv", "latest.csv", "loop-a", "loop-b",
                                 "runs", "runs/next.csv", "runs/target.csv"));
  fs::remove_all(dir);
}

// Pipes and links to open file descriptors are refused before anything is written, by the check
// and by the write, and stay what they are (before, a FIFO became a regular file; and as root,
// --csv=/dev/full or --csv=/dev/stdout replaced the device or the link with one). Only files in
// the test's own folder are used, so that a regression cannot replace a system file.
TEST(WriteFileAtomicallyTest, RefusesWhatIsNotARegularFile) {
  const std::string dir = testing_plot::OutputPath("write_refuses_special");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string fifo = dir + "/pipe.csv";
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_EQ(CheckWritable(fifo).message(),
            "cannot write '" + fifo + "': a named pipe, not a regular file; give a file's path");
  EXPECT_EQ(WriteFileAtomically(fifo, "x").message(), CheckWritable(fifo).message());
  EXPECT_TRUE(fs::is_fifo(fifo));
  // A link to one names both.
  fs::create_symlink("pipe.csv", dir + "/to-pipe.csv");
  EXPECT_EQ(WriteFileAtomically(dir + "/to-pipe.csv", "x").message(),
            "cannot write '" + dir + "/to-pipe.csv': it links to '" + dir +
                "/pipe.csv', a named pipe, not a regular file; give a file's path");
  EXPECT_TRUE(fs::is_symlink(dir + "/to-pipe.csv"));
  // A link into /proc/self/fd, as /dev/stdout is: a descriptor, whatever it is open on.
  const std::string out = dir + "/stdout.csv";
  fs::create_symlink("/proc/self/fd/1", out);
  EXPECT_THAT(CheckWritable(out).message(), HasSubstr("an open file descriptor"));
  EXPECT_THAT(WriteFileAtomically(out, "x").message(),
              HasSubstr("cannot write '" + out + "': it links to '/proc/self/fd/1', an open file "
                        "descriptor, not a file"));
  EXPECT_TRUE(fs::is_symlink(out));
  // A descriptor reached through a folder that leads to /proc (as /dev/fd/N does), here one open
  // on a file of the test's: judged by the file system, not the name (before, the "/proc/"
  // prefix check let /dev/fd/3 through, and the rename replaced the file it was open on).
  const std::string log = dir + "/log.txt";
  std::ofstream(log) << "kept";
  const int fd = open(log.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
  ASSERT_GE(fd, 0);
  fs::create_symlink("/proc/self/fd", dir + "/fd");
  const std::string via = dir + "/fd/" + std::to_string(fd);
  EXPECT_THAT(CheckWritable(via).message(), HasSubstr("an open file descriptor"));
  EXPECT_EQ(WriteFileAtomically(via, "x").message(),
            "cannot write '" + via + "': an open file descriptor, not a file; give a file's path");
  close(fd);
  EXPECT_EQ(Contents(log), "kept");
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_THAT(names, ElementsAre("fd", "log.txt", "pipe.csv", "stdout.csv", "to-pipe.csv"));
  fs::remove_all(dir);
}

// The temporary's name does not grow with the target's (a 250-character name is written; before,
// "<name>.<pid>.<n>.tmp" passed the file system's 255), and a replaced file keeps its mode.
TEST(WriteFileAtomicallyTest, WritesLongNamesAndKeepsTheMode) {
  const std::string dir = testing_plot::OutputPath("write_long_names");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string name = dir + "/" + std::string(246, 'n') + ".csv";
  ASSERT_TRUE(CheckWritable(name).ok()) << CheckWritable(name);
  ASSERT_TRUE(WriteFileAtomically(name, "long").ok());
  EXPECT_EQ(Contents(name), "long");
  const std::string kept = dir + "/private.csv";
  std::ofstream(kept) << "old";
  fs::permissions(kept, fs::perms::owner_read | fs::perms::owner_write);
  ASSERT_TRUE(WriteFileAtomically(kept, "new").ok());
  EXPECT_EQ(fs::status(kept).permissions(), fs::perms::owner_read | fs::perms::owner_write);
  EXPECT_EQ(Contents(kept), "new");
  fs::remove_all(dir);
}

// The temporary is the writer's own: another writer's "<path>.tmp" is not touched.
TEST(WriteFileAtomicallyTest, LeavesAnotherWritersTemporaryAlone) {
  const std::string path = testing_plot::OutputPath("write_own_temporary.csv");
  std::ofstream(path + ".tmp") << "another writer's";
  ASSERT_TRUE(WriteFileAtomically(path, "mine").ok());
  EXPECT_EQ(Contents(path), "mine");
  EXPECT_EQ(Contents(path + ".tmp"), "another writer's");
  std::remove((path + ".tmp").c_str());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace plot
}  // namespace reps
