// Finished roll-outs on local disk until the learner has them. RolloutBuffer is a directory of
// one file per roll-out, written to a hidden temporary name, fsync'ed, renamed to its final name
// and the directory fsync'ed: a crash at any instant leaves either no file or a complete one
// under the final name, and a restart finds every roll-out Put() acknowledged (DESIGN §8).
// Each file carries a checksum; one that fails it is moved to corrupt/ by Load(), not deleted.
// UploadPump moves buffered roll-outs to a RolloutSender (ClientRolloutSender, on the service
// client library), oldest first, removing each roll-out only once the learner acknowledged it
// as durable; one it refused for good is moved to refused/ with the reason beside it, never
// deleted. Ids make a resend after a crash harmless (the service treats a known id as a no-op).
// RolloutBuffer and UploadPump are thread-safe (one internal mutex each).
#ifndef REPS_ROBOT_BRIDGE_ROLLOUT_BUFFER_H_
#define REPS_ROBOT_BRIDGE_ROLLOUT_BUFFER_H_

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/runtime/rollout.h"
#include "robot_bridge/clock.h"

namespace reps {

// The on-disk encoding: "REPSROL1", a format version (5 now; 1-4 still read), the fields
// (little-endian), then an FNV-1a 64 checksum of everything before it. Decode rejects anything malformed with a message saying what.
std::string EncodeRollout(const Rollout& r);
absl::StatusOr<Rollout> DecodeRollout(std::string_view bytes);

class RolloutBuffer {
 public:
  // Creates the directory if needed, deletes leftover temporaries of an interrupted Put() (never
  // acknowledged), and indexes the finished files (read and checked lazily, by Load()).
  static absl::StatusOr<std::unique_ptr<RolloutBuffer>> Open(const std::string& directory);
  // The finished roll-out files in `directory` as Open() would index them, without opening it
  // as a buffer (nothing created or deleted; 0 for a missing directory).
  static int64_t CountFinished(const std::string& directory);

  // Durably stores r (its id: 1-200 chars of [A-Za-z0-9._-], not starting with '.'; unique in
  // the buffer). OK means it survives a crash.
  absl::Status Put(const Rollout& r);
  // Buffered ids, oldest Put() first (the order survives restarts).
  std::vector<std::string> Ids() const;
  // DataLoss if the file is unreadable; it is then moved to <directory>/corrupt/ and dropped from
  // the buffer (kept for a person to inspect, out of the upload path).
  absl::StatusOr<Rollout> Load(const std::string& id);
  absl::Status Remove(const std::string& id);
  // Moves the file out of the upload path to <directory>/refused/ and writes `reason` beside it
  // (<file>.reason.txt): a roll-out the learner refused is kept for a person to look at.
  absl::Status SetAside(const std::string& id, const std::string& reason);
  int64_t size() const;
  // Files moved to corrupt/ by Load().
  int quarantined() const;
  // Files moved to refused/ by SetAside().
  int set_aside() const;
  const std::string& directory() const { return dir_; }

 private:
  explicit RolloutBuffer(std::string dir) : dir_(std::move(dir)) {}

  // put order -> (id, file name)
  using Entries = std::map<int64_t, std::pair<std::string, std::string>>;
  // The entry of roll-out `id`, or entries_.end().
  Entries::iterator FindLocked(const std::string& id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const std::string dir_;
  mutable absl::Mutex mu_;
  int quarantined_ ABSL_GUARDED_BY(mu_) = 0;
  int set_aside_ ABSL_GUARDED_BY(mu_) = 0;
  Entries entries_ ABSL_GUARDED_BY(mu_);
  int64_t next_order_ ABSL_GUARDED_BY(mu_) = 1;
};

// What the learner said of a batch Upload() returned for.
struct UploadOutcome {
  // The batch's roll-outs it refused for good (id -> the reason); it acknowledged every other
  // one as durable.
  std::map<std::string, std::string> refused;
};

class RolloutSender {
 public:
  virtual ~RolloutSender() = default;
  // Sends a batch; returns only once the learner has acknowledged every roll-out in it as
  // durable or refused it for good (named in the outcome). An error otherwise (the learner is
  // away, the deadline came): the batch stays buffered. Must return by `deadline` (on the
  // pump's clock).
  virtual absl::StatusOr<UploadOutcome> Upload(const std::vector<Rollout>& batch,
                                               absl::Time deadline) = 0;
  // Makes an Upload() in progress return soon, with an error (the batch stays buffered); later
  // calls are unaffected. Thread-safe. Default: nothing (Upload() runs to its deadline).
  virtual void Interrupt() {}
};

struct UploadPumpOptions {
  int batch_size = 10;
  absl::Duration upload_timeout = absl::Seconds(10);  // deadline of one Upload()
  absl::Duration initial_backoff = absl::Milliseconds(200);
  absl::Duration max_backoff = absl::Seconds(10);
  absl::Duration idle_poll = absl::Seconds(1);  // background thread: recheck an empty buffer
  // Told each buffered roll-out found unreadable and moved to corrupt/ (optional).
  std::function<void(std::string_view)> log;
  // batch_size >= 1; durations > 0; initial_backoff <= max_backoff.
  absl::Status Validate() const;
};

struct UploadStats {
  int64_t uploaded = 0;         // roll-outs acknowledged and removed
  int64_t refused = 0;          // roll-outs refused for good and moved to refused/
  std::string last_refusal;     // the learner's reason for the last of them
  int64_t failed_attempts = 0;  // Upload() calls that failed
  std::string last_error;
  // The message of the last buffered roll-out found unreadable and moved to corrupt/ (the
  // buffer counts them: RolloutBuffer::quarantined()).
  std::string last_quarantine;
  absl::Time last_success = absl::InfinitePast();
};

class UploadPump {
 public:
  // buffer, uploader and clock must outlive the pump.
  static absl::StatusOr<std::unique_ptr<UploadPump>> Create(RolloutBuffer* buffer,
                                                            RolloutSender* uploader,
                                                            Clock* clock,
                                                            const UploadPumpOptions& options);
  ~UploadPump();  // Stop()

  // One attempt on the oldest batch_size roll-outs; the number that left the buffer, uploaded
  // or refused and set aside (0 if the buffer is empty), or the uploader's error (the roll-outs
  // stay buffered), or INTERNAL when a file could not be removed or moved to refused/ (those
  // stay buffered too, and are counted once that works). A roll-out that cannot be
  // loaded any more is skipped and reported in last_error. The upload's deadline is
  // options.upload_timeout from now, or `deadline` (on the pump's clock) when that is sooner:
  // a drain bounded by --drain_timeout passes its end.
  absl::StatusOr<int> PumpOnce(absl::Time deadline = absl::InfiniteFuture());

  // A background thread that calls PumpOnce() while the buffer is non-empty, backing off
  // exponentially after failures; Notify() wakes it (after a Put). Stop() joins it: an upload
  // in flight runs to its own deadline (options.upload_timeout) unless `give_up_after` (real
  // time, from the call) passes first; then the sender is interrupted, again every 10 ms until
  // the thread has left (an interrupt before the upload waits is not the upload's), a stop
  // bounded by --drain_timeout.
  void Start();
  void Notify();
  void Stop(absl::Duration give_up_after = absl::InfiniteDuration());
  UploadStats stats() const;

 private:
  UploadPump(RolloutBuffer* buffer, RolloutSender* uploader, Clock* clock,
             const UploadPumpOptions& options)
      : buffer_(buffer), uploader_(uploader), clock_(clock), options_(options) {}
  void Loop();

  RolloutBuffer* const buffer_;
  RolloutSender* const uploader_;
  Clock* const clock_;
  const UploadPumpOptions options_;

  absl::Mutex pump_mu_;  // serialises PumpOnce() (caller thread vs. background thread)
  mutable absl::Mutex mu_;
  UploadStats stats_ ABSL_GUARDED_BY(mu_);
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  bool notified_ ABSL_GUARDED_BY(mu_) = false;
  bool loop_done_ ABSL_GUARDED_BY(mu_) = false;  // the background thread has left Loop()
  std::thread thread_;
};

}  // namespace reps

#endif  // REPS_ROBOT_BRIDGE_ROLLOUT_BUFFER_H_
