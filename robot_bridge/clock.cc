#include "robot_bridge/clock.h"

#include <chrono>
#include <thread>

namespace reps {

absl::Time SteadyClock::Now() const {
  return absl::UnixEpoch() + absl::FromChrono(std::chrono::steady_clock::now().time_since_epoch());
}

void SteadyClock::SleepUntil(absl::Time t) {
  // Convert back onto steady_clock so the sleep itself is immune to wall-clock steps.
  const absl::Duration since_epoch = t - absl::UnixEpoch();
  const auto target = std::chrono::steady_clock::time_point(
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          absl::ToChronoNanoseconds(since_epoch)));
  std::this_thread::sleep_until(target);
}

Clock* RealClock() {
  static SteadyClock* const clock = new SteadyClock();
  return clock;
}

absl::Time ManualClock::Now() const {
  absl::MutexLock lock(&mu_);
  return now_;
}

void ManualClock::AdvanceBy(absl::Duration d) {
  absl::MutexLock lock(&mu_);
  if (d > absl::ZeroDuration()) now_ += d;
}

void ManualClock::AdvanceTo(absl::Time t) {
  absl::MutexLock lock(&mu_);
  if (t > now_) now_ = t;
}

}  // namespace reps
