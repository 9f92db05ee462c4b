// The experiment manager: the service's state machine, independent of gRPC. It owns every
// experiment; each experiment has its own learner thread that waits until an update is due
// (initial_rollouts stored, then rollouts_per_update new ones since the last update's window),
// runs the PolicyUpdater on the newest window_rollouts roll-outs WITHOUT holding any lock the
// RPC paths need, stores the iteration and the new policy version durably, and only then
// publishes the version to GetPolicy / WatchPolicy. If an update yields no policy (the dual
// was infeasible) the previous policy stays and the status says why.
//
// Every request is validated before anything is stored; a bad request changes nothing.
// Errors: InvalidArgument naming the field and the expected shape (also for an unknown
// experiment), AlreadyExists, Unavailable during shutdown, and store errors as they come.
//
// Thread safety: all public methods are thread-safe. Locks: ExperimentManager::mu_ guards the
// name -> experiment map (held only for lookups); each experiment has mu_ (its state, held
// briefly) and ingest_mu_ (serialises its inserts so arrival order and in-memory counts agree).
// The learner thread holds neither while it computes.
#ifndef REPS_SERVER_SERVICE_EXPERIMENT_MANAGER_H_
#define REPS_SERVER_SERVICE_EXPERIMENT_MANAGER_H_

#include <cstdint>
#include <map>
#include <mutex>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "reps/v1/learner_service.pb.h"
#include "reps/v1/policy.pb.h"
#include "server/service/policy_updater.h"
#include "server/service/rollout_store.h"

namespace reps {

struct ExperimentManagerOptions {
  // How often an idle learner thread re-checks its stop flag (it is woken at once by new
  // roll-outs and by Stop; this only bounds every wait).
  absl::Duration idle_poll = absl::Seconds(1);
  // After a failed update store write, wait this long before trying again.
  absl::Duration retry_after_error = absl::Seconds(5);
  // The gRPC message limit: configs whose largest roll-out or policy would not fit are refused.
  int64_t max_message_bytes = 64 << 20;
  // Workers remembered per experiment for the policy lag (the least recently seen is dropped).
  int max_workers_tracked = 1024;
  // A worker seen (a submission or a fetch) within this long is active: the log's and
  // /metrics' policy lag count only those (a stopped worker's lag grows with every update).
  absl::Duration active_worker_window = absl::Minutes(2);
  // Roll-outs per SubmitRollouts batch.
  int max_batch_rollouts = 1000;
  // Nice value of the learner threads (Linux, 0..19): an update yields the CPU to RPC threads
  // whenever they are runnable, so GetPolicy latency stays flat during updates on few cores.
  int learner_nice = 10;

  absl::Status Validate() const;
};

// One published policy version. Immutable; shared by every request that serves it.
class PolicySnapshot {
 public:
  explicit PolicySnapshot(v1::Policy proto) : proto_(std::move(proto)) {}
  int64_t version() const { return proto_.version(); }
  int64_t iteration() const { return proto_.iteration(); }
  uint64_t fingerprint() const { return proto_.feature_map().fingerprint(); }
  // The policy without feature matrices.
  const v1::Policy& proto() const { return proto_; }
  // Omega and b of the policy's map, regenerated from the spec on first use (thread-safe).
  const v1::FeatureMatrices& matrices() const;

 private:
  v1::Policy proto_;
  mutable std::once_flag matrices_once_;
  mutable v1::FeatureMatrices matrices_;
};

class Experiment;

// The fields GetPolicy and WatchPolicy share: if_newer_than >= 0, worker_id of at most 128
// characters. InvalidArgument naming the field (after `field_prefix`) and the value.
absl::Status CheckPolicyQuery(int64_t if_newer_than, const std::string& worker_id,
                              const std::string& field_prefix = "");

// A WatchPolicy stream's hold on one experiment (it outlives a delete, which it then reports).
class PolicyWatch {
 public:
  explicit PolicyWatch(std::shared_ptr<Experiment> experiment)
      : experiment_(std::move(experiment)) {}
  // Returns the latest version once it differs from `after` (a newer one is published, or at
  // once when `after` is ahead of it: the store was replaced, as GetPolicy answers), or null
  // when `deadline` passes. NotFound once the experiment is deleted; Unavailable during
  // shutdown.
  absl::StatusOr<std::shared_ptr<const PolicySnapshot>> Next(int64_t after, absl::Time deadline);
  // The response for one snapshot, recording the worker's fetch; `known` gains the fingerprint
  // when matrices are sent.
  void Fill(const PolicySnapshot& snapshot, const std::string& worker_id, bool regenerates,
            std::vector<uint64_t>* known, v1::GetPolicyResponse* out);

 private:
  std::shared_ptr<Experiment> experiment_;
};

class ExperimentManager {
 public:
  // Loads every stored experiment (its latest policy, iteration count, window and workers) and
  // starts its learner thread. `store` is shared with the learner threads, which may outlive a
  // Shutdown that abandoned them.
  static absl::StatusOr<std::unique_ptr<ExperimentManager>> Create(
      ExperimentManagerOptions options, std::shared_ptr<RolloutStore> store,
      PolicyUpdaterFactory factory);
  ~ExperimentManager();  // Shutdown(0) if not done

  // Validates, fills defaults, stores the experiment with its exploratory policy (version 1)
  // and starts its learner. An existing experiment with an identical config answers OK with
  // created = false; a different one AlreadyExists.
  absl::StatusOr<v1::CreateExperimentResponse> CreateExperiment(const v1::ExperimentConfig& config);
  absl::StatusOr<v1::GetExperimentResponse> GetExperiment(const std::string& name);
  v1::ListExperimentsResponse ListExperiments();
  // Stops its learner (a running update is abandoned) and deletes everything stored. If the
  // store's delete fails, the experiment stays stopped and unserved ("half deleted"): the error
  // says so, a second call retries the store's delete, and a Create of the name is refused
  // until then (a restart before that resumes it from the store).
  absl::Status DeleteExperiment(const std::string& name);

  // Validates the whole batch, then stores its new roll-outs in one transaction.
  // Field names in errors are prefixed with `field_prefix` (SubmitAndGetPolicy passes
  // "submit." and "policy.").
  absl::StatusOr<v1::SubmitRolloutsResponse> SubmitRollouts(const v1::SubmitRolloutsRequest& req,
                                                            const std::string& field_prefix = "");
  absl::StatusOr<v1::GetPolicyResponse> GetPolicy(const v1::GetPolicyRequest& req,
                                                  const std::string& field_prefix = "");
  // A watch on one experiment for WatchPolicy. InvalidArgument if it does not exist.
  absl::StatusOr<std::unique_ptr<PolicyWatch>> Watch(const std::string& name);
  absl::StatusOr<v1::GetStatusResponse> GetStatus(const v1::GetStatusRequest& req);
  // The newest stored roll-outs (ListRollouts). InvalidArgument for an unknown experiment or
  // `newest` outside 1..kMaxListedRollouts.
  absl::StatusOr<v1::ListRolloutsResponse> ListRollouts(const v1::ListRolloutsRequest& req);
  static constexpr int kMaxListedRollouts = 1000;

  // Prometheus text exposition of every experiment's gauges.
  std::string RenderMetrics();

  // Stops starting updates and ends every WatchPolicy wait (they answer Unavailable). Cheap and
  // immediate; RPCs other than waits keep working until Shutdown.
  void BeginShutdown();
  // BeginShutdown, then waits up to `grace` for running updates to finish and their results to
  // be stored; updates still running then are abandoned (their result is dropped and the
  // update reruns after a restart). Returns true if every learner thread ended; false if some
  // were abandoned (still computing; they touch nothing after this returns, but the process
  // should exit rather than unload the code).
  bool Shutdown(absl::Duration grace);

  int num_experiments();

 private:
  ExperimentManager(ExperimentManagerOptions options, std::shared_ptr<RolloutStore> store,
                    PolicyUpdaterFactory factory);
  // InvalidArgument naming `field` when there is no such experiment.
  absl::StatusOr<std::shared_ptr<Experiment>> Find(const std::string& name,
                                                   const std::string& field);
  // Joins retired (deleted) experiments' threads that have ended.
  void ReapRetired() ABSL_EXCLUSIVE_LOCKS_REQUIRED(admin_mu_);

  const ExperimentManagerOptions options_;
  const std::shared_ptr<RolloutStore> store_;
  const PolicyUpdaterFactory factory_;
  const absl::Time started_;

  // Serialises CreateExperiment / DeleteExperiment / Shutdown against each other.
  absl::Mutex admin_mu_ ABSL_ACQUIRED_BEFORE(mu_);
  std::vector<std::shared_ptr<Experiment>> retired_ ABSL_GUARDED_BY(admin_mu_);
  // Deleted experiments the store has not deleted yet (its delete failed): name -> stored id.
  std::map<std::string, int64_t> half_deleted_ ABSL_GUARDED_BY(admin_mu_);
  bool shut_down_ ABSL_GUARDED_BY(admin_mu_) = false;

  absl::Mutex mu_;
  std::map<std::string, std::shared_ptr<Experiment>> experiments_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_EXPERIMENT_MANAGER_H_
