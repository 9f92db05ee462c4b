#include "robot_bridge/learner_link.h"

#include <algorithm>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"

namespace reps {

CachedPolicySource::~CachedPolicySource() { Stop(); }

PolicySource::Current CachedPolicySource::GetPolicy() {
  std::shared_ptr<const CachedPolicy> p = cache_->current();
  Current c;
  if (p == nullptr) return c;
  // Aliasing: the Policy lives inside the CachedPolicy and shares its lifetime.
  c.policy = std::shared_ptr<const Policy>(p, &p->policy);
  c.version = p->version;
  c.fingerprint = p->fingerprint;
  c.exploratory = p->exploratory;
  return c;
}

absl::Time CachedPolicySource::LastContact() {
  // Frozen with a policy (an evaluation), the loop needs nothing more from the learner: it is
  // never "unreachable" (in --lockstep nothing else would note contact between roll-outs).
  if (freeze_once_held_ && cache_->version() > 0) return clock_->Now();
  absl::MutexLock lock(&mu_);
  if (last_contact_ == absl::InfinitePast()) return last_contact_;
  if (contact_clock_ == clock_) return last_contact_;
  return clock_->Now() - (contact_clock_->Now() - last_contact_);  // its age, on the loop clock
}

void CachedPolicySource::NoteContact() {
  const absl::Time now = contact_clock_->Now();
  absl::MutexLock lock(&mu_);
  last_contact_ = std::max(last_contact_, now);
}

absl::StatusOr<bool> CachedPolicySource::RefreshNow(const CallOptions& call) {
  if (freeze_once_held_ && cache_->version() > 0) return false;
  absl::StatusOr<bool> r = cache_->Refresh(call);
  if (r.ok()) {
    NoteContact();
    absl::MutexLock lock(&mu_);
    last_error_.clear();
  } else {
    // A refused policy (wrong layout) still means the learner answered.
    if (r.status().code() == absl::StatusCode::kInvalidArgument) NoteContact();
    absl::MutexLock lock(&mu_);
    last_error_ = std::string(r.status().message());
  }
  return r;
}

void CachedPolicySource::Start(absl::Duration poll, absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  if (thread_.joinable() || stop_) return;
  thread_ = std::thread([this, poll, timeout] {
    for (;;) {
      CallOptions call;
      call.max_attempts = 1;
      call.timeout = timeout;
      call.cancel = &cancel_;
      (void)RefreshNow(call);
      absl::MutexLock l(&mu_);
      auto stopped = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stop_; };
      if (mu_.AwaitWithTimeout(absl::Condition(&stopped), poll)) return;
    }
  });
}

void CachedPolicySource::Stop() {
  {
    absl::MutexLock lock(&mu_);
    stop_ = true;
  }
  cancel_.Cancel();
  if (thread_.joinable()) thread_.join();
}

std::string CachedPolicySource::last_error() const {
  absl::MutexLock lock(&mu_);
  return last_error_;
}

absl::StatusOr<UploadOutcome> ClientRolloutSender::Upload(const std::vector<Rollout>& batch,
                                                          absl::Time deadline) {
  // UploadPump serialises Upload(); mu_ guards the bookkeeping only, never the wait.
  for (const Rollout& r : batch) {
    {
      absl::MutexLock lock(&mu_);
      if (with_uploader_.count(r.id) > 0) continue;
    }
    const absl::Duration left = std::max(deadline - clock_->Now(), absl::ZeroDuration());
    // The server checks the fingerprint against the map of r's policy version (0, from a file
    // an older bridge buffered: not checked).
    if (absl::Status s = uploader_->Enqueue(r, r.feature_map_fingerprint, left); !s.ok()) {
      return absl::UnavailableError(
          absl::StrCat("could not queue roll-out ", r.id, " for upload: ", s.message()));
    }
    absl::MutexLock lock(&mu_);
    with_uploader_.insert(r.id);
  }
  const absl::Duration left = std::max(deadline - clock_->Now(), absl::ZeroDuration());
  if (absl::Status s = uploader_->Flush(left); !s.ok()) {
    const RolloutUploaderStats st = uploader_->stats();
    return absl::UnavailableError(absl::StrCat(
        "the learner has not acknowledged ", st.queued + st.in_flight, " roll-out(s) yet",
        st.last_error.empty() ? "" : absl::StrCat(" (", st.last_error, ")")));
  }
  // Everything handed over so far is acknowledged or refused for good. The refusals are taken
  // by id, also those that came while no Upload() waited (an earlier one's Flush gave up and the
  // uploader went on): each is reported with the batch that holds its roll-out.
  UploadOutcome outcome;
  {
    absl::MutexLock lock(&mu_);
    for (RolloutUploader::Refusal& r : uploader_->TakeRefusals()) {
      refusals_[r.rollout_id] = std::string(r.status.message());
    }
    with_uploader_.clear();
    for (const Rollout& r : batch) {
      auto it = refusals_.find(r.id);
      if (it == refusals_.end()) continue;
      last_refusal_ = it->second;
      outcome.refused.insert(refusals_.extract(it));
    }
    refused_ += static_cast<int64_t>(outcome.refused.size());
  }
  if (on_ack_) on_ack_();
  return outcome;
}

int64_t ClientRolloutSender::refused() const {
  absl::MutexLock lock(&mu_);
  return refused_;
}

std::string ClientRolloutSender::last_refusal() const {
  absl::MutexLock lock(&mu_);
  return last_refusal_;
}

}  // namespace reps
