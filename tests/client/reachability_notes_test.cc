// ReachabilityNotes: one note when the learner is lost, reminders at most once per period, one
// note when it is back, and the times in them.
#include "client/rpc/reachability_notes.h"

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using Kind = ReachabilityNotes::Kind;

TEST(ReachabilityNotesTest, OneNoteWhenLostRemindersPerPeriodAndOneWhenBack) {
  ReachabilityNotes notes("127.0.0.1:9", absl::Seconds(60));
  const absl::Time t0 = absl::FromUnixSeconds(1000);
  const absl::Status down = absl::UnavailableError("connection refused");
  EXPECT_TRUE(notes.reachable());
  EXPECT_FALSE(notes.Answered(t0).has_value());  // nothing to say while all is well

  auto n = notes.Failed(down, t0);
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->kind, Kind::kLost);
  EXPECT_EQ(n->text, "the learner at 127.0.0.1:9 is unreachable (connection refused)");
  EXPECT_FALSE(notes.reachable());
  // Failed attempts inside the period: silent.
  for (int s = 1; s < 60; s += 7) EXPECT_FALSE(notes.Failed(down, t0 + absl::Seconds(s)));
  n = notes.Failed(down, t0 + absl::Seconds(61));
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->kind, Kind::kStillLost);
  EXPECT_EQ(n->text,
            "the learner at 127.0.0.1:9 is still unreachable after 1m1s (connection refused)");
  // The period counts from the last note, not from the loss.
  EXPECT_FALSE(notes.Failed(down, t0 + absl::Seconds(120)));
  n = notes.Failed(down, t0 + absl::Seconds(121));
  ASSERT_TRUE(n.has_value());
  EXPECT_THAT(n->text, HasSubstr("after 2m1s"));

  n = notes.Answered(t0 + absl::Seconds(125));
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->kind, Kind::kBack);
  EXPECT_EQ(n->text, "the learner at 127.0.0.1:9 answers again (after 2m5s)");
  EXPECT_TRUE(notes.reachable());
  EXPECT_FALSE(notes.Answered(t0 + absl::Seconds(126)).has_value());

  // A second outage starts afresh: a lost note at once, its time from the new loss.
  n = notes.Failed(down, t0 + absl::Seconds(130));
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->kind, Kind::kLost);
  n = notes.Answered(t0 + absl::Seconds(130) + absl::Milliseconds(2340));
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->text, "the learner at 127.0.0.1:9 answers again (after 2.3 s)");
}

TEST(ReachabilityNotesTest, AnInfinitePeriodGivesOnlyTheFirstNote) {
  ReachabilityNotes notes("h:1", absl::InfiniteDuration());
  const absl::Time t0 = absl::FromUnixSeconds(0);
  ASSERT_TRUE(notes.Failed(absl::UnavailableError("x"), t0).has_value());
  EXPECT_FALSE(notes.Failed(absl::UnavailableError("x"), t0 + absl::Hours(10)).has_value());
  EXPECT_TRUE(notes.Answered(t0 + absl::Hours(11)).has_value());
}

}  // namespace
}  // namespace reps
