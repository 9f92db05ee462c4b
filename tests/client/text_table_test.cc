#include "client/cli/text_table.h"

#include "gtest/gtest.h"

namespace reps {
namespace {

// Numbers that fit keep the fixed form; huge ones take the %g form in the same width (before,
// 1e95 printed 96 digits and shifted every column of `reps-cli curve`).
TEST(TableNumberTest, FixedWhereItFitsElseGInTheSameWidth) {
  EXPECT_EQ(TableNumber(-19.3125, 14, 4), "      -19.3125");
  EXPECT_EQ(TableNumber(0, 12, 2), "        0.00");
  for (double v : {1e95, -1e95, 123456789012.5, -3.5e300}) {
    const std::string s = TableNumber(v, 14, 4);
    EXPECT_EQ(s.size(), 14u) << s;
    EXPECT_NE(s.find('e'), std::string::npos) << s;
  }
  EXPECT_EQ(TableNumber(1e95, 12, 2), "       1e+95");
  EXPECT_EQ(TableNumber(-123456.789, 12, 2), "  -123456.79");
}

}  // namespace
}  // namespace reps
