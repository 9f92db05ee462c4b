// Simulator roll-out workers against a learner (what reps-sim runs): N threads, each with its
// own environment, Rng stream and PolicyCache, loop "refresh the policy, run one roll-out
// (sim/rollout_loop.h), hand it to the shared RolloutUploader".
//
// Pacing in time: rate_hz > 0 paces every control step on an absolute steady-clock schedule
// (next += period; a missed cycle is skipped and counted, never burst); 0 runs flat out.
// Pacing in data (Pace::kLearner, the default): a worker starts a roll-out only while the server
// still needs roll-outs for its next update (SubmitRolloutsResponse / GetStatus
// rollouts_until_update, minus what is queued here) or once a newer policy exists, so a fast
// simulator does not bury the learner in stale data or starve it of CPU; Pace::kFree keeps
// producing (load tests), throttled only by the bounded upload queue.
// Server outages: a worker keeps its policy while the server cannot be reached, the uploader
// keeps (and later resends) the roll-outs, and everything resumes when the server is back.
//
// Thread safety: Start/RequestStop/Join/TakeProgress/status may be called from any thread.
// The client and uploader are not owned and must outlive the pool.
#ifndef REPS_SIM_WORKER_H_
#define REPS_SIM_WORKER_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/rollout_uploader.h"
#include "reps/v1/experiment.pb.h"
#include "sim/environments.h"

namespace reps {

struct SimWorkerOptions {
  enum class Pace { kLearner, kFree };

  std::string environment = "pendulum";  // MakeEnvironment name
  std::string init;                      // its initial-state distribution ("" default)
  int workers = 1;                       // threads, 1..1024
  double rate_hz = 0.0;                  // control steps per second per worker; 0: flat out
  Pace pace = Pace::kLearner;
  // Seeds worker i's Rng stream (Rng(seed).Fork(i)): initial states, noise, resets.
  uint64_t seed = 1;
  // Roll-outs to run in total over all workers; 0: no limit. A roll-out counts when it is
  // handed to the uploader.
  int64_t max_rollouts = 0;
  // 0: no limit. A worker whose policy came from this learner iteration or a later one
  // (Policy.iteration) starts no more roll-outs, and until_iteration_reached() says so. Without
  // it, paced workers fed the next update within the second before the caller's status poll saw
  // the target (reps-sim --until_iteration=20 ended after 21 updates). Paced workers have no
  // roll-out running then (the update's last one was the last one asked for); with Pace::kFree
  // the running ones still finish and can start one more update. An update that publishes no
  // policy is seen only by that poll.
  int64_t until_iteration = 0;
  // Worker ids are "<prefix>/w<i>"; roll-out ids "<worker id>/<run>/<n>", where <run> is a
  // random tag chosen at Start (clock-seeded), so a restarted process never reuses an id.
  std::string worker_prefix = "reps-sim";
  // How long a worker waits for room in the upload queue before checking for stop again.
  absl::Duration enqueue_wait = absl::Milliseconds(500);
  // Pace::kLearner: how often a waiting worker pool asks the server for its status.
  absl::Duration demand_poll = absl::Milliseconds(100);

  absl::Status Validate() const;
};

// Counters since Start(), plus a window since the previous TakeProgress().
struct SimWorkerProgress {
  int64_t rollouts = 0;  // finished and handed to the uploader
  // Finished but never handed to it: the stop came while the worker waited for queue room (the
  // learner away long enough to fill it). Counted as unsent at the end (before, not at all).
  int64_t not_queued = 0;
  int64_t steps = 0;
  int64_t min_version = 0;  // policy versions the workers hold now (0: none yet)
  int64_t max_version = 0;
  int64_t overruns = 0;  // rate_hz: control cycles missed
  int64_t waiting = 0;   // workers waiting for the learner (demand or queue room) now
  // Pace::kLearner, the demand as the pool sees it: roll-outs the server still wants (-1:
  // unknown), roll-outs running or queued here, the newest version known.
  int64_t demand_until = -1;
  int64_t demand_here = 0;
  int64_t demand_latest = 0;
  // Since the previous TakeProgress():
  int64_t window_rollouts = 0;
  int64_t window_steps = 0;
  double window_reward = 0.0;  // sum of rewards
  int64_t window_newest_version = 0;  // newest version among the window's roll-outs
  std::string last_warning;    // e.g. "policy refresh: cannot reach ..." (cleared when taken)
  // It came from a call that could not reach the server (UNAVAILABLE, DEADLINE_EXCEEDED): stale
  // once the server answers again, so the progress line leaves it out then.
  bool last_warning_unreachable = false;
};

class SimWorkerPool {
 public:
  // Checks the environment against the experiment (observation dim, periodic dims, action
  // bounds inside the environment's) and starts the threads. InvalidArgument naming the
  // mismatch otherwise. `cancel` (not owned) is tripped by the caller to interrupt RPC waits.
  static absl::StatusOr<std::unique_ptr<SimWorkerPool>> Start(
      LearnerClient* client, RolloutUploader* uploader, const v1::ExperimentConfig& config,
      const SimWorkerOptions& options, Canceller* cancel);
  ~SimWorkerPool();  // RequestStop() and Join()

  // Workers cut their current roll-out after the step in progress (ended_by_reset = false),
  // hand it to the uploader and exit.
  void RequestStop();
  // Waits up to `timeout` for every worker to exit; true if they did.
  bool Join(absl::Duration timeout);
  // True once every worker has exited (max_rollouts reached, stop, or a fatal error).
  bool done() const;
  // True once a worker has held a policy of iteration >= options.until_iteration (> 0).
  bool until_iteration_reached() const { return until_reached_.load(); }
  // The first fatal error (a policy that does not fit the environment, ...), OK otherwise.
  absl::Status status() const;

  SimWorkerProgress TakeProgress();
  const std::string& run_tag() const { return run_tag_; }

 private:
  struct WorkerState;
  SimWorkerPool(LearnerClient* client, RolloutUploader* uploader, v1::ExperimentConfig config,
                SimWorkerOptions options, Canceller* cancel);
  void RunWorker(int index);
  // The server's latest policy version and the roll-outs it still wants (-1: unknown), as the
  // newer of the last acknowledgement (`u`) and the last status poll says them.
  struct ServerView {
    int64_t latest = 0;
    int64_t until = -1;
  };
  ServerView ServerViewLocked(const RolloutUploaderStats& u) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  enum class Demand { kStop, kNewerPolicy, kGo };
  // Pace::kLearner: waits until the server reports a policy version above `version` other than
  // `ignored_latest` (kNewerPolicy, the version in *latest_seen: the caller refreshes and asks
  // again) or wants more roll-outs than are running, queued or in flight here (kGo: one slot is
  // reserved in in_progress_ for the caller's roll-out, so two workers cannot both take the last
  // one). kStop when stopping.
  Demand WaitForDemand(int64_t version, int64_t ignored_latest, int64_t* latest_seen);
  void Fail(const absl::Status& s);
  void Warn(const std::string& warning, bool unreachable = false);
  bool stopping() const { return stop_.load(std::memory_order_acquire); }

  LearnerClient* const client_;
  RolloutUploader* const uploader_;
  const v1::ExperimentConfig config_;
  const SimWorkerOptions options_;
  Canceller* const cancel_;
  std::string run_tag_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> claimed_{0};  // roll-out slots taken (max_rollouts)
  std::atomic<bool> until_reached_{false};
  std::atomic<int> running_{0};
  std::atomic<int64_t> in_progress_{0};  // roll-outs running or waiting for queue room
  // Held from reading the demand to reserving a slot in in_progress_ (WaitForDemand), so the
  // check and the reservation are one step for the workers. Taken before mu_, never inside it.
  absl::Mutex demand_mu_;
  std::vector<std::thread> threads_;
  std::vector<std::unique_ptr<WorkerState>> states_;

  mutable absl::Mutex mu_;
  absl::Status status_ ABSL_GUARDED_BY(mu_);
  SimWorkerProgress progress_ ABSL_GUARDED_BY(mu_);
  // The server's demand as last seen by GetStatus (Pace::kLearner).
  int64_t status_version_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t status_until_update_ ABSL_GUARDED_BY(mu_) = -1;
  // When the last poll finished (steady clock) and how many acknowledgements the uploader had
  // received before it was sent (later acknowledgements are newer information).
  std::chrono::steady_clock::time_point status_time_ ABSL_GUARDED_BY(mu_);
  int64_t status_after_batches_ ABSL_GUARDED_BY(mu_) = 0;
  bool status_polling_ ABSL_GUARDED_BY(mu_) = false;
  absl::Mutex join_mu_;  // serialises Join(); taken before mu_
};

// Compares an environment with an experiment's layout; InvalidArgument naming the field.
absl::Status CheckEnvironmentMatchesExperiment(const Environment& env,
                                               const v1::ExperimentConfig& config);

}  // namespace reps

#endif  // REPS_SIM_WORKER_H_
