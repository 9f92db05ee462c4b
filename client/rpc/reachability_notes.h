// One line when the learner goes away, a reminder now and then while it stays away, one line
// when it is back: for programs that keep retrying (reps-cli watch, reps-sim) and must not
// print a note per failed attempt. No I/O and no clock of its own: callers pass the time and
// print what it returns. Not thread-safe.
#ifndef REPS_CLIENT_RPC_REACHABILITY_NOTES_H_
#define REPS_CLIENT_RPC_REACHABILITY_NOTES_H_

#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace reps {

class ReachabilityNotes {
 public:
  enum class Kind { kLost, kStillLost, kBack };
  struct Note {
    Kind kind;
    std::string text;  // without a program prefix or a newline
  };

  // address: named in every note. remind_every: the least time between two notes while the
  // learner stays unreachable (absl::InfiniteDuration(): only the first).
  explicit ReachabilityNotes(std::string address,
                             absl::Duration remind_every = absl::Minutes(1));

  // A call failed with a retryable code (IsRetryable). The first failure after a success (or
  // after the start) gives kLost: "the learner at A is unreachable (<message>)"; later ones
  // give kStillLost, "the learner at A is still unreachable after <time> (<message>)", once
  // per remind_every, else nothing.
  std::optional<Note> Failed(const absl::Status& error, absl::Time now);
  // A call succeeded: kBack, "the learner at A answers again (after <time>)", when it ends an
  // outage, else nothing.
  std::optional<Note> Answered(absl::Time now);

  bool reachable() const { return !lost_since_.has_value(); }

 private:
  std::string address_;
  absl::Duration remind_every_;
  std::optional<absl::Time> lost_since_;
  absl::Time last_note_;
};

}  // namespace reps

#endif  // REPS_CLIENT_RPC_REACHABILITY_NOTES_H_
