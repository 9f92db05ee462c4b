// The learner's durable state in one SQLite file (WAL mode, synchronous=FULL): experiments,
// roll-outs (every summary row; the data of the newest ones, or of all), policy versions and
// per-iteration metrics. Every mutating call is one transaction: when it returns OK the change
// is durable, and after a crash (kill -9, power loss) at any instant the file holds either all
// of it or none of it. Roll-out ids are unique per experiment; inserting a stored id is a
// no-op reported as a duplicate.
//
// Thread-safe: writes are serialised on one connection (write_mu_); reads use a pool of
// read-only connections (pool_mu_) and run concurrently with writes (WAL snapshots). Every
// query that returns roll-outs is bounded by a LIMIT. After Close() every call fails with
// FailedPrecondition (used by shutdown while a learner thread may still be running).
//
// Schema version 1 (PRAGMA user_version). Tables, for people reading with `sqlite3 learner.db`:
//   experiments(experiment_id, name, created_unix_ms, config_text, config)
//   rollouts(experiment_id, seq, rollout_id, worker_id, policy_version, steps, total_reward,
//            ended_by_reset, clipped_steps, received_unix_ms, data)
//   policies(experiment_id, version, iteration, fingerprint, num_features, noise_variance,
//            exploratory, created_unix_ms, data)
//   iterations(experiment_id, iteration, policy_version, feasible, message, num_rollouts,
//              num_transitions, window_first_seq, window_last_seq, eta, kl, ess, ...,
//              mean_reward, mean_reward_new, seconds_*, finished_unix_ms, metrics)
// and views with experiment names: rollouts_view, policies_view, learning_curve.
#ifndef REPS_SERVER_SERVICE_ROLLOUT_STORE_H_
#define REPS_SERVER_SERVICE_ROLLOUT_STORE_H_

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "reps/v1/experiment.pb.h"
#include "reps/v1/learner_service.pb.h"
#include "reps/v1/policy.pb.h"
#include "reps/v1/rollout.pb.h"

struct sqlite3;

namespace reps {

inline constexpr int kStoreSchemaVersion = 1;

struct RolloutStoreOptions {
  std::string path;                              // the database file (created if missing)
  bool synchronous_full = true;                  // fsync the WAL on every commit (power-loss safe)
  absl::Duration busy_timeout = absl::Seconds(10);  // wait for a lock at most this long
  int max_readers = 8;                           // read connections kept open
  // 0: no limit. Otherwise the database may grow to this many pages (SQLite's max_page_count,
  // never below its size at open): writes beyond fail as on a full disk (tests fill it so).
  int64_t max_pages = 0;

  absl::Status Validate() const;
};

struct StoredExperiment {
  int64_t experiment_id = 0;  // never reused, even after a delete
  std::string name;
  int64_t created_unix_ms = 0;
  v1::ExperimentConfig config;
};

// Summary of one stored roll-out (no data).
struct RolloutSummary {
  int64_t seq = 0;  // arrival number within the experiment: 1, 2, ...
  std::string rollout_id;
  std::string worker_id;
  int64_t policy_version = 0;
  int steps = 0;
  double total_reward = 0;
  int64_t received_unix_ms = 0;
};

struct InsertResult {
  // Per input roll-out, its new arrival number, or 0 when the id was already stored.
  std::vector<int64_t> seqs;
  int inserted = 0;
  std::vector<std::string> duplicate_ids;
  int64_t total_rollouts = 0;  // stored roll-outs of the experiment after the insert
};

// Per worker: its stored roll-out count and its newest roll-out.
struct WorkerSummary {
  std::string worker_id;
  int64_t rollouts = 0;
  int64_t last_policy_version = 0;
  int64_t last_received_unix_ms = 0;
};

// What a restart needs to resume an experiment.
struct ExperimentState {
  int64_t total_rollouts = 0;
  std::optional<v1::Policy> latest_policy;
  std::vector<std::pair<int64_t, uint64_t>> policy_fingerprints;  // (version, fingerprint)
  std::vector<v1::IterationMetrics> iterations;                  // oldest first
  std::vector<RolloutSummary> window;  // the newest `window` summaries, oldest first
  std::vector<WorkerSummary> workers;
};

class RolloutStore {
 public:
  static absl::StatusOr<std::unique_ptr<RolloutStore>> Open(RolloutStoreOptions options);
  ~RolloutStore();
  RolloutStore(const RolloutStore&) = delete;
  RolloutStore& operator=(const RolloutStore&) = delete;

  const std::string& path() const { return options_.path; }

  // Creates the experiment and its first policy in one transaction. AlreadyExists if the name
  // is taken. `initial_policy.version` must be 1.
  absl::StatusOr<StoredExperiment> CreateExperiment(const v1::ExperimentConfig& config,
                                                    const v1::Policy& initial_policy,
                                                    int64_t now_unix_ms);
  absl::StatusOr<std::vector<StoredExperiment>> ListExperiments();
  // Deletes the experiment and everything it owns. NotFound if the id is unknown.
  absl::Status DeleteExperiment(int64_t experiment_id);

  // Stores the new roll-outs of `rollouts` (all or none), skipping stored ids. The caller has
  // validated them. If keep_data > 0, roll-outs older than the newest keep_data lose their data
  // (their summary row stays, so their ids are still recognised). NotFound if the experiment
  // no longer exists.
  absl::StatusOr<InsertResult> InsertRollouts(int64_t experiment_id,
                                              const std::vector<const v1::Rollout*>& rollouts,
                                              int64_t now_unix_ms, int keep_data = 0);

  // The data of the newest `limit` roll-outs with seq <= max_seq and a policy version >=
  // min_policy_version whose data is still kept, oldest first (bounded).
  absl::StatusOr<std::vector<std::pair<int64_t, v1::Rollout>>> NewestRollouts(
      int64_t experiment_id, int64_t max_seq, int limit, int64_t min_policy_version = 0);
  // Summary of one roll-out by id, if stored.
  absl::StatusOr<std::optional<RolloutSummary>> FindRollout(int64_t experiment_id,
                                                            const std::string& rollout_id);
  absl::StatusOr<int64_t> CountRollouts(int64_t experiment_id);

  // Records one learner update: the iteration row and, if `policy` is given, the new policy
  // version, in one transaction. NotFound if the experiment was deleted meanwhile;
  // AlreadyExists if the iteration or version is already stored.
  absl::Status RecordIteration(int64_t experiment_id, const v1::IterationMetrics& metrics,
                               const v1::Policy* policy);

  // The newest policy (largest version).
  absl::StatusOr<std::optional<v1::Policy>> LatestPolicy(int64_t experiment_id);
  // Everything needed to resume the experiment, with the newest `window` roll-out summaries.
  absl::StatusOr<ExperimentState> LoadState(int64_t experiment_id, int window, int max_workers);

  // Checkpoints the WAL and closes every connection; later calls fail. Idempotent.
  void Close();

 private:
  explicit RolloutStore(RolloutStoreOptions options) : options_(std::move(options)) {}
  absl::Status Init();

  class ReaderLease;  // a pooled read connection, returned on destruction
  absl::StatusOr<sqlite3*> AcquireReader();
  void ReleaseReader(sqlite3* db);

  const RolloutStoreOptions options_;

  absl::Mutex write_mu_;
  sqlite3* writer_ ABSL_GUARDED_BY(write_mu_) = nullptr;
  // Per experiment id: every roll-out with seq <= this has had its data pruned (InsertRollouts
  // with keep_data). Each prune then scans only the roll-outs that newly fell out of the kept
  // ones; before, it rescanned every older row, so an insert took 27 times longer with 100 000
  // roll-outs stored than with 1000. Empty after Open: the first prune per experiment scans all.
  std::map<int64_t, int64_t> pruned_through_ ABSL_GUARDED_BY(write_mu_);

  absl::Mutex pool_mu_;
  std::vector<sqlite3*> idle_readers_ ABSL_GUARDED_BY(pool_mu_);
  int open_readers_ ABSL_GUARDED_BY(pool_mu_) = 0;
  bool closed_ ABSL_GUARDED_BY(pool_mu_) = false;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_ROLLOUT_STORE_H_
