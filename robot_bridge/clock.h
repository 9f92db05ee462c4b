// The bridge's notion of time: a steady (monotonic) clock behind a small interface so the control
// loop, the cameras and the tests share one source of time. Instants are absl::Time values on the
// clock's own epoch — never compare them with absl::Now() (wall time). SteadyClock is the real one;
// ManualClock only moves when told to or when someone sleeps on it, which gives the tests exact,
// repeatable timing and the --lockstep mode its faster-than-real-time runs on the same code path.
// Both are thread-safe.
#ifndef REPS_ROBOT_BRIDGE_CLOCK_H_
#define REPS_ROBOT_BRIDGE_CLOCK_H_

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

namespace reps {

class Clock {
 public:
  virtual ~Clock() = default;
  // The current instant on this clock's monotonic time line.
  virtual absl::Time Now() const = 0;
  // Returns once Now() >= t (at once if t is already past).
  virtual void SleepUntil(absl::Time t) = 0;
  // True if time passes on its own (SteadyClock); false for a ManualClock. Components that wait
  // on other threads (OpenCvCamera) bound those waits in real time when this is false.
  virtual bool is_real_time() const = 0;
};

// std::chrono::steady_clock as absl::Time (epoch = the steady clock's, usually boot).
class SteadyClock : public Clock {
 public:
  absl::Time Now() const override;
  void SleepUntil(absl::Time t) override;
  bool is_real_time() const override { return true; }
};

// The process-wide SteadyClock (never destroyed).
Clock* RealClock();

// A clock that stands still until AdvanceBy/AdvanceTo or SleepUntil moves it: a sleeper moves
// time forward to its wake-up instant at once (time never goes backwards).
class ManualClock : public Clock {
 public:
  explicit ManualClock(absl::Time start = absl::UnixEpoch() + absl::Hours(1)) : now_(start) {}

  absl::Time Now() const override;
  void SleepUntil(absl::Time t) override { AdvanceTo(t); }
  bool is_real_time() const override { return false; }

  void AdvanceBy(absl::Duration d);
  // Moves to t if t is later than Now(); otherwise does nothing.
  void AdvanceTo(absl::Time t);

 private:
  mutable absl::Mutex mu_;
  absl::Time now_ ABSL_GUARDED_BY(mu_);
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_CLOCK_H_
