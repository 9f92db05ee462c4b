// RolloutUploader: a background thread that sends a worker's finished roll-outs to the learner
// in batches (SubmitRollouts), so the control loop never waits for the network.
//
// Contract:
// - Bounded queue, blocking producers: Enqueue() waits while `queue_capacity` roll-outs are
//   queued (back-pressure: a simulator should not outrun a learner it cannot reach, and nothing
//   is dropped silently); it gives up after its timeout with RESOURCE_EXHAUSTED, and the caller
//   decides (reps-sim waits again while it runs; the robot bridge keeps its own buffer).
// - No duplicates, no loss on transient failures: a batch keeps its roll-outs and their ids
//   until the server acknowledges it; UNAVAILABLE / DEADLINE_EXCEEDED (server down,
//   restarting) are retried without end, with the client's jittered backoff between rounds.
//   Resubmitting ids the server already stored is a no-op there (counted as duplicates here).
// - Refusals are final: a batch refused as INVALID_ARGUMENT / RESOURCE_EXHAUSTED is split and
//   its roll-outs are sent one by one, so one bad roll-out does not take the others with it;
//   a roll-out still refused (or any batch refused with another final code, e.g. NOT_FOUND,
//   PERMISSION_DENIED) is counted in `refused` and its error kept in `last_error`. With
//   `keep_refusals` its id and error are kept for TakeRefusals() too, so a caller with its own
//   copy (the robot bridge's disk buffer) can set exactly those roll-outs aside instead of
//   deleting them.
// - Close(drain) stops accepting, keeps sending for up to `drain`, then cancels what is left
//   (reported as `unsent`).
// Thread safety: every method may be called from any thread. The LearnerClient is not owned
// and must outlive the uploader. Lock order: close_mu_, then mu_; the RPC runs without either.
#ifndef REPS_CLIENT_RPC_ROLLOUT_UPLOADER_H_
#define REPS_CLIENT_RPC_ROLLOUT_UPLOADER_H_

#include <cstdint>
#include <deque>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/rpc/learner_client.h"
#include "client/runtime/rollout.h"
#include "reps/v1/rollout.pb.h"

namespace reps {

struct RolloutUploaderOptions {
  // The experiment the roll-outs belong to. Required.
  std::string experiment;
  // Roll-outs queued (not yet sent) at most; Enqueue() blocks beyond. >= 1.
  int queue_capacity = 256;
  // A batch holds at most this many roll-outs ... (>= 1)
  int max_batch_rollouts = 32;
  // ... and at most this many encoded bytes (a single larger roll-out is sent alone). Keep it
  // well below the server's --max_message_bytes (64 MiB). >= 1 KiB.
  int64_t max_batch_bytes = int64_t{8} << 20;
  // After the first roll-out of a batch arrives, wait this long for more before sending
  // (fewer, larger transactions). 0: send at once.
  absl::Duration linger = absl::Milliseconds(2);
  // Deadline of each SubmitRollouts attempt (a batch is stored in one SQLite transaction).
  absl::Duration rpc_timeout = absl::Seconds(30);
  // Keep each refusal's id for TakeRefusals(), at most kMaxKeptRefusals between two calls (the
  // oldest beyond are dropped and counted in refusals_dropped). A caller that keeps its own copy
  // of the roll-outs and takes them at least once per kMaxKeptRefusals roll-outs loses none.
  bool keep_refusals = false;

  absl::Status Validate() const;
};

struct RolloutUploaderStats {
  int64_t enqueued = 0;    // roll-outs accepted by Enqueue()
  int64_t accepted = 0;    // stored by the server as new
  int64_t duplicates = 0;  // the server already had them (a resubmit after a lost answer)
  int64_t refused = 0;     // refused with a final error (see last_error)
  int64_t refusals_dropped = 0;  // with keep_refusals: ids dropped before TakeRefusals() came
  int64_t unsent = 0;      // given up by Close() (drain expired)
  int64_t batches = 0;     // acknowledged SubmitRollouts calls
  int64_t failed_rounds = 0;  // rounds of a batch that ended UNAVAILABLE / DEADLINE_EXCEEDED
  int64_t queued = 0;      // waiting now
  int64_t in_flight = 0;   // in the batch being sent now
  bool retrying = false;   // the current batch's last round failed and is being retried
  // The server's latest policy version as of the last acknowledgement (lower than before after
  // its store was replaced; 0: no acknowledgement yet).
  int64_t latest_policy_version = 0;
  // From the last acknowledgement (number `batches`): roll-outs the server still needs before
  // its next update (0: due or running; -1: no acknowledgement yet).
  int64_t rollouts_until_update = -1;
  std::string last_error;  // last final refusal or transient failure, empty if none
};

class RolloutUploader {
 public:
  // Starts the sending thread. Call options.Validate() first; invalid options make every
  // Enqueue() fail with the validation error.
  RolloutUploader(LearnerClient* client, RolloutUploaderOptions options);
  ~RolloutUploader();  // Close(ZeroDuration()) if not closed

  RolloutUploader(const RolloutUploader&) = delete;
  RolloutUploader& operator=(const RolloutUploader&) = delete;

  // Converts `rollout` (its id must be set: 1-128 printable characters, stable across retries)
  // with the fingerprint of the policy that produced it (0: none) and queues it, waiting up to
  // `timeout` for room. RESOURCE_EXHAUSTED if the queue stayed full, FAILED_PRECONDITION after
  // Close(), INVALID_ARGUMENT for a missing id.
  absl::Status Enqueue(const Rollout& rollout, uint64_t feature_map_fingerprint,
                       absl::Duration timeout);

  // Waits until everything enqueued so far has been acknowledged or refused, up to `timeout`
  // (DEADLINE_EXCEEDED otherwise; CANCELLED when InterruptFlush() ends the wait).
  absl::Status Flush(absl::Duration timeout);
  // Ends the Flush() calls waiting now (they return CANCELLED); the queue is untouched and sends
  // on, and later Flush() calls wait as usual. For a caller whose own deadline came first.
  void InterruptFlush();

  // Stops accepting roll-outs, keeps sending for up to `drain`, then cancels the rest and joins
  // the thread. Returns the number of roll-outs not acknowledged (also in stats().unsent).
  // Idempotent (later calls return the same number).
  int64_t Close(absl::Duration drain);

  RolloutUploaderStats stats() const;

  // One roll-out refused for good: its id and the server's error.
  struct Refusal {
    std::string rollout_id;
    absl::Status status;
  };
  // With options.keep_refusals: the refusals since the last call, oldest first, and forgets
  // them (stats().refused counts all; see keep_refusals for the bound). Empty otherwise.
  static constexpr int kMaxKeptRefusals = 10000;
  std::vector<Refusal> TakeRefusals();

 private:
  void Run();
  // Sends one batch until it is acknowledged, refused or the uploader is aborted.
  void SendBatch(std::vector<v1::Rollout> batch);
  // One SubmitRollouts with the client's finite retries; retries rounds while transient.
  // Returns the final status (OK, a refusal, or CANCELLED when aborted).
  absl::Status SubmitUntilDone(const std::vector<v1::Rollout>& batch);
  // Counts the refusal of `rollouts` with `s` (their ids kept for TakeRefusals()).
  void NoteRefusedLocked(const std::vector<const v1::Rollout*>& rollouts, const absl::Status& s)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  LearnerClient* const client_;
  const RolloutUploaderOptions options_;
  const absl::Status options_status_;
  Canceller cancel_;  // tripped when Close()'s drain expires

  absl::Mutex close_mu_;  // serialises Close(); taken before mu_
  mutable absl::Mutex mu_;
  std::deque<v1::Rollout> queue_ ABSL_GUARDED_BY(mu_);
  bool closing_ ABSL_GUARDED_BY(mu_) = false;  // no more Enqueue()
  bool aborted_ ABSL_GUARDED_BY(mu_) = false;  // stop sending (drain over)
  bool closed_ ABSL_GUARDED_BY(mu_) = false;   // thread joined
  int64_t flush_interrupts_ ABSL_GUARDED_BY(mu_) = 0;  // InterruptFlush() calls
  RolloutUploaderStats stats_ ABSL_GUARDED_BY(mu_);
  std::deque<Refusal> refusals_ ABSL_GUARDED_BY(mu_);  // for TakeRefusals()
  std::thread thread_;
};

}  // namespace reps

#endif  // REPS_CLIENT_RPC_ROLLOUT_UPLOADER_H_
