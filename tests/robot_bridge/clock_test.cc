#include "robot_bridge/clock.h"

#include "gtest/gtest.h"

namespace reps {
namespace {

TEST(ManualClockTest, MovesOnlyForwardAndOnlyWhenTold) {
  ManualClock clock;
  const absl::Time t0 = clock.Now();
  EXPECT_EQ(clock.Now(), t0);
  clock.AdvanceBy(absl::Milliseconds(5));
  EXPECT_EQ(clock.Now(), t0 + absl::Milliseconds(5));
  clock.AdvanceTo(t0);  // the past: ignored
  EXPECT_EQ(clock.Now(), t0 + absl::Milliseconds(5));
  clock.AdvanceBy(-absl::Seconds(1));
  EXPECT_EQ(clock.Now(), t0 + absl::Milliseconds(5));
  EXPECT_FALSE(clock.is_real_time());
}

TEST(ManualClockTest, SleepingMovesTimeToTheWakeUpInstant) {
  ManualClock clock;
  const absl::Time wake = clock.Now() + absl::Seconds(3);
  clock.SleepUntil(wake);
  EXPECT_EQ(clock.Now(), wake);
}

TEST(SteadyClockTest, IsMonotonicAndSleepsAtLeastUntilTheTarget) {
  Clock* clock = RealClock();
  EXPECT_TRUE(clock->is_real_time());
  const absl::Time a = clock->Now();
  const absl::Time target = a + absl::Milliseconds(2);
  clock->SleepUntil(target);
  EXPECT_GE(clock->Now(), target);  // a lower bound only: never flaky
  clock->SleepUntil(a);             // the past returns at once
}

}  // namespace
}  // namespace reps
