// The bridge's side of the service client library (client/rpc): the control loop's PolicySource
// over a PolicyCache, and the UploadPump's RolloutSender over the background RolloutUploader.
// Kept out of reps_robot_bridge so that the loop, the cameras and the robot build without gRPC.
//
// CachedPolicySource: the loop takes GetPolicy() at the start of each roll-out only, so a policy
// installed by Refresh() (from a background thread every `poll`, or called directly between
// roll-outs in --lockstep) is used from the next roll-out on. LastContact() is the instant on
// the loop's clock of the last answer from the learner (a Refresh, or NoteContact() after any
// other successful call), which the loop's learner_timeout is measured against.
//
// ClientRolloutSender: Upload() hands the batch's roll-outs that are not already with the
// uploader to RolloutUploader::Enqueue and waits (in real time, until the deadline) for
// RolloutUploader::Flush. While the learner is unreachable the uploader keeps retrying the
// roll-outs it holds and a later Upload() of the same ids only waits again: nothing is queued
// twice. A roll-out the server refuses for good is named, with the server's reason, in the
// UploadOutcome of the Upload() whose batch holds it (also when the refusal came while no
// Upload() waited), so the pump moves it to the buffer's refused/ instead of blocking the buffer.
// The uploader must keep refusals (RolloutUploaderOptions.keep_refusals); refused() counts them.
// Both classes are thread-safe; the client objects are borrowed and must outlive them.
#ifndef REPS_ROBOT_BRIDGE_LEARNER_LINK_H_
#define REPS_ROBOT_BRIDGE_LEARNER_LINK_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/rollout_uploader.h"
#include "robot_bridge/clock.h"
#include "robot_bridge/control_loop.h"
#include "robot_bridge/rollout_buffer.h"

namespace reps {

class CachedPolicySource : public PolicySource {
 public:
  // `clock` is the control loop's (LastContact is on it). The age of the last contact is
  // measured on `contact_clock` (default: `clock`): a --lockstep bridge, whose loop clock runs
  // faster than real time while the learner answers in real time, measures it in real time
  // (before, 4 s of simulated time without a contact note held the loop "learner unreachable"
  // while the learner was answering).
  CachedPolicySource(PolicyCache* cache, Clock* clock, Clock* contact_clock = nullptr)
      : cache_(cache), clock_(clock), contact_clock_(contact_clock ? contact_clock : clock) {}
  ~CachedPolicySource() override;  // Stop()

  Current GetPolicy() override;
  absl::Time LastContact() override ABSL_LOCKS_EXCLUDED(mu_);

  // One PolicyCache::Refresh with `call`; records the contact on success. Returns whether a new
  // version was installed. The error of a failed refresh is also kept in last_error().
  absl::StatusOr<bool> RefreshNow(const CallOptions& call) ABSL_LOCKS_EXCLUDED(mu_);
  // The learner answered some other call (a status poll, an upload).
  void NoteContact() ABSL_LOCKS_EXCLUDED(mu_);

  // A background thread calling RefreshNow every `poll` (real time), each attempt bounded by
  // `timeout`. Stop() joins it. Start() twice is a no-op.
  void Start(absl::Duration poll, absl::Duration timeout) ABSL_LOCKS_EXCLUDED(mu_);
  void Stop() ABSL_LOCKS_EXCLUDED(mu_);

  std::string last_error() const ABSL_LOCKS_EXCLUDED(mu_);
  int64_t version() const { return cache_->version(); }

  // From the first policy held on, RefreshNow asks for no newer one: an evaluation scores one
  // version throughout (before, a version published mid-evaluation took over its later
  // roll-outs and the verdict credited it with all of them). Call before Start().
  void FreezeOnceHeld() { freeze_once_held_ = true; }

 private:
  std::atomic<bool> freeze_once_held_{false};
  PolicyCache* const cache_;
  Clock* const clock_;
  Clock* const contact_clock_;
  Canceller cancel_;
  mutable absl::Mutex mu_;
  absl::Time last_contact_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();  // on contact_clock_
  std::string last_error_ ABSL_GUARDED_BY(mu_);
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

class ClientRolloutSender : public RolloutSender {
 public:
  // `clock` is the UploadPump's (deadlines are on it; the wait itself is real time).
  // `on_ack` (optional) runs after each acknowledged Upload (e.g. NoteContact).
  ClientRolloutSender(RolloutUploader* uploader, Clock* clock,
                      std::function<void()> on_ack = nullptr)
      : uploader_(uploader), clock_(clock), on_ack_(std::move(on_ack)) {}

  absl::StatusOr<UploadOutcome> Upload(const std::vector<Rollout>& batch,
                                       absl::Time deadline) override ABSL_LOCKS_EXCLUDED(mu_);
  // Ends the uploader's Flush() that Upload() waits in.
  void Interrupt() override { uploader_->InterruptFlush(); }

  // Roll-outs the server refused for good (reported to the pump, which sets them aside), and the
  // last refusal.
  int64_t refused() const ABSL_LOCKS_EXCLUDED(mu_);
  std::string last_refusal() const ABSL_LOCKS_EXCLUDED(mu_);

 private:
  RolloutUploader* const uploader_;
  Clock* const clock_;
  const std::function<void()> on_ack_;
  mutable absl::Mutex mu_;
  std::set<std::string> with_uploader_ ABSL_GUARDED_BY(mu_);  // enqueued, not yet flushed
  // Refusals taken from the uploader whose roll-out no Upload() has reported yet: id -> reason.
  std::map<std::string, std::string> refusals_ ABSL_GUARDED_BY(mu_);
  int64_t refused_ ABSL_GUARDED_BY(mu_) = 0;
  std::string last_refusal_ ABSL_GUARDED_BY(mu_);
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_LEARNER_LINK_H_
