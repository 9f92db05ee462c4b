#include "sim/experiment_csv.h"

#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

std::vector<IterationRecord> TwoRows() {
  IterationRecord a;
  a.trial = 0;
  a.iteration = 0;
  a.eval_mean_reward = -87.625;
  IterationRecord b;
  b.trial = 0;
  b.iteration = 1;
  b.rollouts = 30;
  b.transitions = 1470;
  b.eval_mean_reward = -80.2123456789012345;
  b.eta = 27.3;
  b.kl = 0.5;
  b.ess = 639.25;
  b.update_seconds = 15.3912;
  b.policy_updated = true;
  return {a, b};
}

TEST(ExperimentCsvTest, HeaderIsExactlyTheProtocolsColumns) {
  EXPECT_STREQ(kExperimentCsvHeader,
               "trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,ess,update_seconds");
  EXPECT_THAT(ExperimentCsv({}),
              "trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,"
              "ess,update_seconds\n");
}

TEST(ExperimentCsvTest, RowsHaveNineFieldsAndNanWhereThereWasNoUpdate) {
  const std::vector<IterationRecord> rows = TwoRows();
  EXPECT_EQ(ExperimentCsvRow(rows[0]), "0,0,0,0,-87.625,nan,nan,nan,0.0000");
  EXPECT_EQ(ExperimentCsvRow(rows[1]),
            "0,1,30,1470,-80.212345678901229,27.300000000000001,0.5,639.25,15.3912");
}

TEST(ExperimentCsvTest, WriteThenReadGivesTheSameNumbers) {
  const std::string path = ::testing::TempDir() + "/experiment_csv_roundtrip.csv";
  ASSERT_TRUE(WriteExperimentCsv(path, TwoRows()).ok());
  absl::StatusOr<std::vector<IterationRecord>> back = ReadExperimentCsv(path);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), 2u);
  const IterationRecord& b = (*back)[1];
  EXPECT_EQ(b.rollouts, 30);
  EXPECT_EQ(b.transitions, 1470);
  EXPECT_EQ(b.eval_mean_reward, TwoRows()[1].eval_mean_reward);  // bit for bit
  EXPECT_EQ(b.eta, 27.3);
  EXPECT_TRUE(b.policy_updated);
  EXPECT_TRUE(std::isnan((*back)[0].eta));
  EXPECT_FALSE((*back)[0].policy_updated);
  std::ifstream in(path);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, kExperimentCsvHeader);
}

TEST(ExperimentCsvTest, RejectsAWrongHeader) {
  const auto r = ParseExperimentCsv("trial,iteration,reward\n0,0,-1\n", "x.csv");
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(r.status().message()),
              StartsWith("x.csv:1: header is 'trial,iteration,reward'"));
  EXPECT_THAT(ParseExperimentCsv("", "e.csv").status().message(), HasSubstr("empty file"));
}

TEST(ExperimentCsvTest, RejectsMalformedRowsNamingLineAndColumn) {
  const std::string header = std::string(kExperimentCsvHeader) + "\n";
  EXPECT_THAT(ParseExperimentCsv(header + "0,0,0\n", "a.csv").status().message(),
              HasSubstr("a.csv:2: 3 fields, expected 9"));
  EXPECT_THAT(ParseExperimentCsv(header + "0,0,0,0,-1,nan,nan,nan,0\n0,x,0,0,-1,1,1,1,0\n", "b.csv")
                  .status()
                  .message(),
              HasSubstr("b.csv:3: column iteration: 'x' is not a valid number"));
  EXPECT_THAT(
      ParseExperimentCsv(header + "0,0,0,0,nan,nan,nan,nan,0\n", "c.csv").status().message(),
      HasSubstr("column eval_mean_reward"));
}

TEST(ExperimentCsvTest, AcceptsWindowsLineEndings) {
  const std::string text = std::string(kExperimentCsvHeader) + "\r\n0,0,0,0,-1.5,nan,nan,nan,0\r\n";
  absl::StatusOr<std::vector<IterationRecord>> r = ParseExperimentCsv(text, "crlf.csv");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ((*r)[0].eval_mean_reward, -1.5);
}

// A row that repeats a (trial, iteration) is refused, naming both lines (before, it counted as
// one more trial: a two-trial CSV plus a rerun of trial 1 summarised as three trials).
TEST(ExperimentCsvTest, RejectsARepeatedTrialAndIteration) {
  const std::string header = std::string(kExperimentCsvHeader) + "\n";
  const std::string rows = "0,0,0,0,-1,nan,nan,nan,0\n1,0,0,0,-2,nan,nan,nan,0\n";
  const auto r = ParseExperimentCsv(header + rows + "1,0,0,0,-3,nan,nan,nan,0\n", "d.csv");
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(r.status().message()),
              StartsWith("d.csv:4: trial 1, iteration 0 is already on line 3"));
  // The same trial at another iteration, or another trial, is fine.
  EXPECT_TRUE(ParseExperimentCsv(header + rows + "1,1,0,0,-3,1,1,1,0\n", "e.csv").ok());
}

// Counts cannot be negative; a byte order mark and a repeated header (CSVs joined with cat) are
// read as the file without them (before, a BOM gave a header message that looked right).
TEST(ExperimentCsvTest, RefusesNegativeCountsAndReadsJoinedFilesWithABom) {
  const std::string header = std::string(kExperimentCsvHeader) + "\n";
  EXPECT_THAT(ParseExperimentCsv(header + "-1,0,0,0,-1,nan,nan,nan,0\n", "n.csv").status().message(),
              HasSubstr("n.csv:2: column trial: -1 is negative"));
  EXPECT_THAT(ParseExperimentCsv(header + "0,0,-30,0,-1,nan,nan,nan,0\n", "n.csv").status().message(),
              HasSubstr("column rollouts: -30 is negative"));
  const std::string joined = "\xEF\xBB\xBF" + header + "0,0,0,0,-1,nan,nan,nan,0\n" +
                             "\xEF\xBB\xBF" + header + "1,0,0,0,-2,nan,nan,nan,0\n";
  absl::StatusOr<std::vector<IterationRecord>> r = ParseExperimentCsv(joined, "j.csv");
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->size(), 2u);
  EXPECT_EQ((*r)[1].trial, 1);
  EXPECT_EQ((*r)[1].eval_mean_reward, -2);
}

TEST(ExperimentCsvTest, ReportsMissingAndUnwritableFiles) {
  EXPECT_EQ(ReadExperimentCsv("/nonexistent-dir/a.csv").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(WriteExperimentCsv("/nonexistent-dir/a.csv", TwoRows()).code(),
            absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace reps
