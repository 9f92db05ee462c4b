#include "client/rpc/reachability_notes.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace reps {
namespace {

// "12.3 s" under a minute, else absl's "1m30s" (to the second).
std::string Elapsed(absl::Duration d) {
  if (d < absl::Minutes(1)) return absl::StrFormat("%.1f s", absl::ToDoubleSeconds(d));
  return absl::FormatDuration(absl::Trunc(d, absl::Seconds(1)));
}

}  // namespace

ReachabilityNotes::ReachabilityNotes(std::string address, absl::Duration remind_every)
    : address_(std::move(address)), remind_every_(remind_every) {}

std::optional<ReachabilityNotes::Note> ReachabilityNotes::Failed(const absl::Status& error,
                                                                 absl::Time now) {
  const std::string message(error.message());
  if (!lost_since_) {
    lost_since_ = now;
    last_note_ = now;
    return Note{Kind::kLost,
                absl::StrCat("the learner at ", address_, " is unreachable (", message, ")")};
  }
  if (now - last_note_ < remind_every_) return std::nullopt;
  last_note_ = now;
  return Note{Kind::kStillLost, absl::StrCat("the learner at ", address_,
                                             " is still unreachable after ",
                                             Elapsed(now - *lost_since_), " (", message, ")")};
}

std::optional<ReachabilityNotes::Note> ReachabilityNotes::Answered(absl::Time now) {
  if (!lost_since_) return std::nullopt;
  const absl::Duration away = now - *lost_since_;
  lost_since_.reset();
  return Note{Kind::kBack,
              absl::StrCat("the learner at ", address_, " answers again (after ", Elapsed(away), ")")};
}

}  // namespace reps
