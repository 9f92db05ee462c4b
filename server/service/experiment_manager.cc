#include "server/service/experiment_manager.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <cmath>
#include <deque>
#include <limits>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
#include "client/rpc/convert.h"
#include "client/runtime/policy_divergence.h"
#include "client/runtime/status_macros.h"
#include "google/protobuf/repeated_field.h"
#include "google/protobuf/util/message_differencer.h"
#include "server/service/experiment_config.h"
#include "server/service/logging.h"

namespace reps {
namespace {

// How `given` differs from `stored`, MessageDifferencer's report ("modified: epsilon: 0.5 ->
// 0.8") on one line, its first three differences and a count of the rest.
std::string ConfigDifferences(const v1::ExperimentConfig& stored,
                              const v1::ExperimentConfig& given) {
  std::string report;
  {
    google::protobuf::util::MessageDifferencer differ;
    differ.ReportDifferencesToString(&report);  // flushed when `differ` goes
    differ.Compare(stored, given);
  }
  std::vector<absl::string_view> lines =
      absl::StrSplit(report, '\n', absl::SkipWhitespace());
  const size_t shown = std::min<size_t>(lines.size(), 3);
  if (lines.empty()) return "the differencer names no field";
  std::string text = absl::StrJoin(lines.begin(), lines.begin() + shown, "; ");
  if (lines.size() > shown) absl::StrAppend(&text, "; and ", lines.size() - shown, " more");
  return text;
}

int64_t NowUnixMs() { return absl::ToUnixMillis(absl::Now()); }

absl::Status Invalid(std::string message) { return absl::InvalidArgumentError(std::move(message)); }

// Upper bound on the encoded size of the largest roll-out a config admits.
// Upper bound of the encoded size of a roll-out of max_rollout_steps (with the most
// measurements a roll-out may carry; without observations when `observations` is false).
int64_t MaxRolloutBytes(const v1::ExperimentConfig& c, bool observations = true) {
  const int64_t t = c.max_rollout_steps();
  const int64_t obs = observations ? c.observation().dim() : 0;
  const int64_t act = c.action_bounds().low_size();
  const int64_t measurements = t * Rollout::kMaxMeasurements * 4 + Rollout::kMaxMeasurements * 70;
  return ((t + 1) * obs + t * act) * 4 + t * 9 + measurements + 1024;
}

// Upper bound of the encoded size of the largest GetPolicy answer: the policy with its feature
// matrices (Omega, L x transformed dims, and b), which a worker that does not regenerate maps
// receives.
int64_t PolicyBytes(const v1::ExperimentConfig& c) {
  const int64_t l = c.features().policy();
  const int64_t a = c.action_bounds().low_size();
  const int64_t matrices = l * (TransformedDim(PeriodicDims(c)) + 1) * 8 + 64;
  return (l * a + PackedTriangleSize(l)) * 8 + matrices + c.observation().dim() * 10 + 1024;
}

bool ValidId(const std::string& id) {
  if (id.empty() || id.size() > 128) return false;
  for (char ch : id) {
    if (ch < 0x21 || ch > 0x7e) return false;
  }
  return true;
}

std::string StatusLine(const v1::IterationMetrics& m) {
  return absl::StrFormat(
      "iteration %d: %s; window %d roll-outs / %d transitions; eta %.4g KL %.4g ESS %.1f%s; "
      "mean reward (new) %.4g; learner %.3f s (hyper %.3f embedding %.3f dual %.3f policy "
      "%.3f), service %.3f s",
      m.iteration(),
      m.policy_version() > 0 ? absl::StrCat("published version ", m.policy_version())
                             : absl::StrCat("no policy (", m.message(), ")"),
      m.num_rollouts(), m.num_transitions(), m.eta(), m.kl(), m.ess(),
      m.has_policy_kl() ? absl::StrFormat("; policy KL %.4g", m.policy_kl()) : "",
      m.mean_reward_new(),
      m.seconds().total(), m.seconds().hyperparameters(), m.seconds().embedding(), m.seconds().dual(), m.seconds().policy(),
      m.seconds().service_total());
}

std::string PromLabel(const std::string& v) {
  std::string out;
  for (char ch : v) {
    if (ch == '\\' || ch == '"') {
      out += '\\';
      out += ch;
    } else if (ch == '\n') {
      out += "\\n";
    } else {
      out += ch;
    }
  }
  return out;
}

}  // namespace

absl::Status ExperimentManagerOptions::Validate() const {
  if (idle_poll <= absl::ZeroDuration()) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.idle_poll is ",
                                absl::FormatDuration(idle_poll), "; expected > 0"));
  }
  if (retry_after_error < absl::ZeroDuration()) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.retry_after_error is ",
                                absl::FormatDuration(retry_after_error), "; expected >= 0"));
  }
  if (max_message_bytes < 1024) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.max_message_bytes is ",
                                max_message_bytes, "; expected >= 1024"));
  }
  if (max_workers_tracked < 1) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.max_workers_tracked is ",
                                max_workers_tracked, "; expected >= 1"));
  }
  if (active_worker_window <= absl::ZeroDuration()) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.active_worker_window is ",
                                absl::FormatDuration(active_worker_window), "; expected > 0"));
  }
  if (learner_nice < 0 || learner_nice > 19) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.learner_nice is ", learner_nice,
                                "; expected 0..19"));
  }
  if (max_batch_rollouts < 1) {
    return Invalid(absl::StrCat("ExperimentManagerOptions.max_batch_rollouts is ",
                                max_batch_rollouts, "; expected >= 1"));
  }
  return absl::OkStatus();
}

const v1::FeatureMatrices& PolicySnapshot::matrices() const {
  std::call_once(matrices_once_, [this] {
    absl::StatusOr<FeatureMap> map = FeatureMapFromProto(proto_.feature_map());
    if (map.ok()) {
      FeatureMatricesToProto(*map, &matrices_);
    } else {
      REPS_LOG(ERROR) << "cannot regenerate the feature map of policy version "
                      << proto_.version() << ": " << map.status();
    }
  });
  return matrices_;
}

// ------------------------------------------------------------------------------------------
// One experiment: its state, its validation and its learner thread.
class Experiment {
 public:
  Experiment(StoredExperiment stored, const ExperimentManagerOptions& options,
             std::shared_ptr<RolloutStore> store, std::unique_ptr<PolicyUpdater> updater,
             std::string updater_error)
      : stored_(std::move(stored)),
        options_(options),
        store_(std::move(store)),
        obs_dim_(static_cast<int>(stored_.config.observation().dim())),
        action_dim_(stored_.config.action_bounds().low_size()),
        updater_(std::move(updater)),
        updater_error_(std::move(updater_error)) {}

  ~Experiment() {
    if (thread_.joinable()) thread_.detach();  // only after an abandoning shutdown
  }

  const std::string& name() const { return stored_.name; }
  const StoredExperiment& stored() const { return stored_; }
  const v1::ExperimentConfig& config() const { return stored_.config; }

  // Sets the in-memory state from the store (before Start).
  absl::Status Restore(ExperimentState st) {
    absl::MutexLock lock(&mu_);
    if (!st.latest_policy.has_value()) {
      return absl::DataLossError(absl::StrCat("experiment '", name(), "' has no stored policy"));
    }
    policy_ = std::make_shared<const PolicySnapshot>(std::move(*st.latest_policy));
    for (const auto& [version, fp] : st.policy_fingerprints) fingerprints_[version] = fp;
    total_rollouts_ = st.total_rollouts;
    for (const RolloutSummary& s : st.window) {
      window_.push_back(s);
      window_transitions_ += s.steps;
    }
    if (!st.iterations.empty()) {
      const v1::IterationMetrics& last = st.iterations.back();
      iteration_ = last.iteration();
      consumed_seq_ = last.window_last_seq();
    }
    curve_ = std::move(st.iterations);
    for (const WorkerSummary& w : st.workers) {
      WorkerInfo& info = workers_[w.worker_id];
      info.last_rollout_version = w.last_policy_version;
      info.rollouts = w.rollouts;
      info.last_seen_unix_ms = w.last_received_unix_ms;
    }
    return absl::OkStatus();
  }

  void Start(std::shared_ptr<Experiment> self) {
    thread_ = std::thread([self = std::move(self)] { self->Run(); });
  }

  // Tells the learner thread to stop after its current update and ends every watch.
  void Stop(bool deleted) {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
    if (deleted) deleted_ = true;
  }
  // Drops the result of an update that is still running. After this returns the learner thread
  // no longer touches the store.
  void Abandon() {
    absl::MutexLock lock(&publish_mu_);
    abandoned_ = true;
  }
  bool WaitEnded(absl::Duration timeout) { return ended_.WaitForNotificationWithTimeout(timeout); }
  bool ended() const { return ended_.HasBeenNotified(); }
  void Join() {
    if (thread_.joinable()) thread_.join();
  }
  void Detach() {
    if (thread_.joinable()) thread_.detach();
  }
  bool update_running() {
    absl::MutexLock lock(&mu_);
    return update_running_;
  }

  absl::StatusOr<v1::SubmitRolloutsResponse> Submit(const v1::SubmitRolloutsRequest& req,
                                                    const std::string& prefix) {
    RETURN_IF_ERROR(ValidateBatch(req, prefix));
    std::vector<const v1::Rollout*> ptrs;
    ptrs.reserve(req.rollouts_size());
    for (const v1::Rollout& r : req.rollouts()) ptrs.push_back(&r);
    const int64_t now = NowUnixMs();
    absl::MutexLock ingest(&ingest_mu_);
    absl::StatusOr<InsertResult> inserted =
        store_->InsertRollouts(stored_.experiment_id, ptrs, now,
                               static_cast<int>(config().keep_rollout_data()));
    if (!inserted.ok()) {
      if (inserted.status().code() == absl::StatusCode::kNotFound) {
        return Invalid(absl::StrCat(prefix, "experiment '", name(), "' does not exist (deleted)"));
      }
      // The batch was valid and nothing of it is stored (one transaction, rolled back). A locked
      // database, a full disk or an I/O error is the learner's trouble, not the roll-outs':
      // UNAVAILABLE tells clients to keep them and retry (before, a full disk answered
      // RESOURCE_EXHAUSTED or INTERNAL, final refusals, and workers dropped the roll-outs).
      // One line per 10 s at most: with a full disk every worker retries every few seconds.
      ++store_failures_unlogged_;
      if (now - last_store_failure_log_ms_ >= 10000) {
        REPS_LOG(ERROR) << "experiment '" << name() << "': could not store a batch of "
                        << req.rollouts_size() << " roll-outs: " << inserted.status() << " ("
                        << store_failures_unlogged_
                        << " batch(es) failed since the last such line; clients retry them)";
        last_store_failure_log_ms_ = now;
        store_failures_unlogged_ = 0;
      }
      return absl::UnavailableError(absl::StrCat(
          "the learner could not store the batch (", inserted.status().message(),
          "); nothing of it is acknowledged: retry later"));
    }
    v1::SubmitRolloutsResponse resp;
    absl::MutexLock lock(&mu_);
    const int window = static_cast<int>(config().window_rollouts());
    for (int i = 0; i < req.rollouts_size(); ++i) {
      const int64_t seq = inserted->seqs[i];
      if (seq == 0) continue;
      const v1::Rollout& r = req.rollouts(i);
      RolloutSummary s;
      s.seq = seq;
      s.rollout_id = r.id();
      s.worker_id = r.worker_id();
      s.policy_version = r.policy_version();
      s.steps = r.rewards_size();
      s.received_unix_ms = now;
      window_transitions_ += s.steps;
      window_.push_back(std::move(s));
      while (static_cast<int>(window_.size()) > window) {
        window_transitions_ -= window_.front().steps;
        window_.pop_front();
      }
      WorkerInfo& w = TouchWorkerLocked(r.worker_id(), now);
      w.last_rollout_version = r.policy_version();
      ++w.rollouts;
    }
    total_rollouts_ = inserted->total_rollouts;
    resp.set_accepted(static_cast<uint32_t>(inserted->inserted));
    for (const std::string& id : inserted->duplicate_ids) resp.add_duplicate_ids(id);
    resp.set_latest_policy_version(policy_->version());
    resp.set_rollouts_until_update(static_cast<uint32_t>(RolloutsUntilUpdateLocked()));
    return resp;
  }

  absl::StatusOr<v1::GetPolicyResponse> GetPolicy(const v1::GetPolicyRequest& req,
                                                  const std::string& prefix) {
    RETURN_IF_ERROR(CheckPolicyQuery(req.if_newer_than(), req.worker_id(), prefix));
    std::shared_ptr<const PolicySnapshot> snap = Snapshot();
    std::vector<uint64_t> known(req.known_fingerprints().begin(), req.known_fingerprints().end());
    v1::GetPolicyResponse resp;
    FillResponse(*snap, req.if_newer_than(), req.worker_id(), req.regenerates_feature_maps(),
                 &known, &resp);
    return resp;
  }

  void FillResponse(const PolicySnapshot& snap, int64_t if_newer_than,
                    const std::string& worker_id, bool regenerates, std::vector<uint64_t>* known,
                    v1::GetPolicyResponse* resp) {
    resp->set_version(snap.version());
    if (Needs(if_newer_than, snap.version())) {
      v1::Policy* p = resp->mutable_policy();
      *p = snap.proto();
      if (!regenerates &&
          std::find(known->begin(), known->end(), snap.fingerprint()) == known->end()) {
        *p->mutable_feature_matrices() = snap.matrices();
        known->push_back(snap.fingerprint());
      }
    }
    if (!worker_id.empty()) {
      absl::MutexLock lock(&mu_);
      TouchWorkerLocked(worker_id, NowUnixMs()).last_fetched_version = snap.version();
    }
  }

  std::shared_ptr<const PolicySnapshot> Snapshot() {
    absl::MutexLock lock(&mu_);
    return policy_;
  }

  // Whether a client holding version `held` (0: none) needs the latest version: it is older,
  // or ahead of this server (its store was replaced), which GetPolicy and WatchPolicy answer
  // with the latest too.
  static bool Needs(int64_t held, int64_t latest) { return held != latest; }

  // The latest version once a client holding `held` needs it (see Needs), or null at
  // `deadline`.
  absl::StatusOr<std::shared_ptr<const PolicySnapshot>> WaitNeeded(int64_t held,
                                                                   absl::Time deadline) {
    absl::MutexLock lock(&mu_);
    const auto ready = [this, held]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      return stopping_ || Needs(held, policy_->version());
    };
    mu_.AwaitWithDeadline(absl::Condition(&ready), deadline);
    if (deleted_) {
      return absl::NotFoundError(absl::StrCat("experiment '", name(), "' was deleted"));
    }
    if (stopping_) return absl::UnavailableError("the server is shutting down");
    if (Needs(held, policy_->version())) return policy_;
    return std::shared_ptr<const PolicySnapshot>();
  }

  v1::ExperimentStatus Status(bool include_curve) {
    absl::MutexLock lock(&mu_);
    v1::ExperimentStatus s;
    s.set_experiment(name());
    s.set_iteration(iteration_);
    s.set_policy_version(policy_->version());
    s.set_rollouts_total(total_rollouts_);
    s.set_window_rollouts(static_cast<uint32_t>(window_.size()));
    s.set_window_transitions(static_cast<uint64_t>(window_transitions_));
    s.set_rollouts_waiting(total_rollouts_ - consumed_seq_);
    s.set_rollouts_until_update(RolloutsUntilUpdateLocked());
    s.set_update_running(update_running_);
    s.set_state(StateLocked());
    if (!curve_.empty()) *s.mutable_last_update() = curve_.back();
    std::vector<std::pair<std::string, const WorkerInfo*>> workers;
    const int64_t now = NowUnixMs();
    for (const auto& [id, w] : workers_) workers.emplace_back(id, &w);
    std::sort(workers.begin(), workers.end(), [](const auto& a, const auto& b) {
      return a.second->last_seen_unix_ms > b.second->last_seen_unix_ms;
    });
    for (const auto& [id, w] : workers) {
      v1::WorkerStatus* ws = s.add_workers();
      ws->set_worker_id(id);
      ws->set_last_rollout_policy_version(w->last_rollout_version);
      ws->set_policy_lag(PolicyLagLocked(*w));
      ws->set_last_fetched_version(w->last_fetched_version);
      ws->set_rollouts(w->rollouts);
      ws->set_last_seen_unix_ms(w->last_seen_unix_ms);
      ws->set_active(ActiveLocked(*w, now));
    }
    if (include_curve) {
      for (const v1::IterationMetrics& m : curve_) *s.add_curve() = m;
    }
    return s;
  }

  void RenderMetrics(std::string* out) {
    absl::MutexLock lock(&mu_);
    const std::string e = absl::StrCat("experiment=\"", PromLabel(name()), "\"");
    absl::StrAppend(out, "reps_iteration{", e, "} ", iteration_, "\n");
    absl::StrAppend(out, "reps_policy_version{", e, "} ", policy_->version(), "\n");
    absl::StrAppend(out, "reps_rollouts_total{", e, "} ", total_rollouts_, "\n");
    absl::StrAppend(out, "reps_window_rollouts{", e, "} ", window_.size(), "\n");
    absl::StrAppend(out, "reps_window_transitions{", e, "} ", window_transitions_, "\n");
    absl::StrAppend(out, "reps_rollouts_waiting{", e, "} ", total_rollouts_ - consumed_seq_, "\n");
    absl::StrAppend(out, "reps_update_running{", e, "} ", update_running_ ? 1 : 0, "\n");
    if (!curve_.empty()) {
      const v1::IterationMetrics& m = curve_.back();
      absl::StrAppend(out, "reps_last_update_feasible{", e, "} ", m.feasible() ? 1 : 0, "\n");
      absl::StrAppend(out, "reps_last_update_eta{", e, "} ", m.eta(), "\n");
      absl::StrAppend(out, "reps_last_update_kl{", e, "} ", m.kl(), "\n");
      absl::StrAppend(out, "reps_last_update_ess{", e, "} ", m.ess(), "\n");
      if (m.has_policy_kl()) {
        absl::StrAppend(out, "reps_last_update_policy_kl{", e, "} ", m.policy_kl(), "\n");
      }
      absl::StrAppend(out, "reps_last_update_mean_reward{", e, "} ", m.mean_reward_new(), "\n");
      const v1::PhaseSeconds& t = m.seconds();
      const std::pair<const char*, double> phases[] = {
          {"hyperparameters", t.hyperparameters()}, {"search_embedding", t.search_embedding()},
          {"search_value", t.search_value()},       {"search_policy", t.search_policy()},
          {"embedding", t.embedding()},
          {"dual", t.dual()},                       {"policy", t.policy()},
          {"learner_total", t.total()},             {"service_total", t.service_total()}};
      for (const auto& [phase, sec] : phases) {
        absl::StrAppend(out, "reps_last_update_seconds{", e, ",phase=\"", phase, "\"} ", sec, "\n");
      }
    }
    const int64_t now = NowUnixMs();
    int active = 0;
    for (const auto& [id, w] : workers_) {
      if (!ActiveLocked(w, now)) continue;
      ++active;
      if (w.last_rollout_version <= 0) continue;  // no roll-out yet: no lag to report
      absl::StrAppend(out, "reps_worker_policy_lag{", e, ",worker=\"", PromLabel(id), "\"} ",
                      PolicyLagLocked(w), "\n");
    }
    absl::StrAppend(out, "reps_active_workers{", e, "} ", active, "\n");
  }

 private:
  struct WorkerInfo {
    int64_t last_rollout_version = 0;
    int64_t last_fetched_version = 0;
    int64_t rollouts = 0;
    int64_t last_seen_unix_ms = 0;
  };

  // Seen within the window; or, while an update runs, within the window before it started:
  // workers that pace themselves on the learner (reps-sim's default, the bridge in --lockstep)
  // make no call that names them while they wait for it.
  bool ActiveLocked(const WorkerInfo& w, int64_t now) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const int64_t window = absl::ToInt64Milliseconds(options_.active_worker_window);
    if (now - w.last_seen_unix_ms <= window) return true;
    return update_running_ && absl::ToUnixMillis(update_started_) - w.last_seen_unix_ms <= window;
  }

  // Versions the served policy is ahead of the worker's last roll-out (0 before its first).
  int64_t PolicyLagLocked(const WorkerInfo& w) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return w.last_rollout_version > 0 ? policy_->version() - w.last_rollout_version : 0;
  }

  WorkerInfo& TouchWorkerLocked(const std::string& id, int64_t now)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    auto it = workers_.find(id);
    if (it == workers_.end()) {
      if (static_cast<int>(workers_.size()) >= options_.max_workers_tracked) {
        auto oldest = std::min_element(workers_.begin(), workers_.end(), [](const auto& a,
                                                                             const auto& b) {
          return a.second.last_seen_unix_ms < b.second.last_seen_unix_ms;
        });
        workers_.erase(oldest);
      }
      it = workers_.emplace(id, WorkerInfo()).first;
    }
    it->second.last_seen_unix_ms = now;
    return it->second;
  }

  bool UpdateDueLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (update_running_ || updater_ == nullptr || absl::Now() < retry_not_before_) return false;
    return RolloutsUntilUpdateLocked() == 0;
  }

  int64_t RolloutsUntilUpdateLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (update_running_) return 0;
    const int64_t need = iteration_ == 0
                             ? static_cast<int64_t>(config().initial_rollouts()) - total_rollouts_
                             : static_cast<int64_t>(config().rollouts_per_update()) -
                                   (total_rollouts_ - consumed_seq_);
    return std::max<int64_t>(0, need);
  }

  std::string StateLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (deleted_) return "deleted";
    if (stopping_) return update_running_ ? "stopping (finishing the running update)" : "stopped";
    if (updater_ == nullptr) return absl::StrCat("learner unavailable: ", updater_error_);
    if (update_running_) {
      return absl::StrFormat("updating (iteration %d, running for %.1f s)", iteration_ + 1,
                             absl::ToDoubleSeconds(absl::Now() - update_started_));
    }
    std::string prefix;
    if (!store_error_.empty()) prefix = absl::StrCat("last update could not be stored: ", store_error_, "; ");
    if (!curve_.empty() && curve_.back().policy_version() == 0) {
      prefix = absl::StrCat(prefix, "last update (iteration ", curve_.back().iteration(),
                            ") published no policy: ", curve_.back().message(), "; version ",
                            policy_->version(), " stays; ");
    }
    if (iteration_ == 0) {
      return absl::StrCat(prefix, "collecting initial roll-outs (", total_rollouts_, " of ",
                          config().initial_rollouts(), ")");
    }
    return absl::StrCat(prefix, "collecting roll-outs for iteration ", iteration_ + 1, " (",
                        total_rollouts_ - consumed_seq_, " of ", config().rollouts_per_update(),
                        ")");
  }

  absl::Status ValidateBatch(const v1::SubmitRolloutsRequest& req, const std::string& prefix) {
    const int n = req.rollouts_size();
    if (n == 0) {
      return Invalid(absl::StrCat(prefix, "rollouts is empty; a batch holds 1 to ",
                                  options_.max_batch_rollouts, " roll-outs"));
    }
    if (n > options_.max_batch_rollouts) {
      return Invalid(absl::StrCat(prefix, "rollouts has ", n, " roll-outs; at most ",
                                  options_.max_batch_rollouts, " per batch"));
    }
    int64_t latest = 0;
    std::map<int64_t, uint64_t> fingerprints;
    {
      absl::MutexLock lock(&mu_);
      latest = policy_->version();
      fingerprints = fingerprints_;
    }
    std::map<std::string, int> ids;
    const int max_steps = static_cast<int>(config().max_rollout_steps());
    for (int i = 0; i < n; ++i) {
      const v1::Rollout& r = req.rollouts(i);
      const std::string at = absl::StrCat(prefix, "rollouts[", i, "]");
      if (!ValidId(r.id())) {
        return Invalid(absl::StrCat(at, ".id '", r.id(),
                                    "' is not valid; expected 1-128 printable ASCII characters "
                                    "without spaces, chosen by the client"));
      }
      auto [it, fresh] = ids.emplace(r.id(), i);
      if (!fresh) {
        return Invalid(absl::StrCat(at, ".id '", r.id(), "' repeats ", prefix, "rollouts[",
                                    it->second, "].id; ids in a batch must be distinct"));
      }
      if (r.worker_id().size() > 128) {
        return Invalid(absl::StrCat(at, ".worker_id has ", r.worker_id().size(),
                                    " characters; expected at most 128"));
      }
      if (r.policy_version() < 0 || r.policy_version() > latest) {
        return Invalid(absl::StrCat(at, ".policy_version is ", r.policy_version(),
                                    "; expected 0 (unknown) or a published version 1..", latest,
                                    " of experiment '", name(), "'"));
      }
      if (r.feature_map_fingerprint() != 0) {
        bool match = false;
        uint64_t expected = 0;
        if (r.policy_version() > 0) {
          auto f = fingerprints.find(r.policy_version());
          expected = f != fingerprints.end() ? f->second : 0;
          match = expected == r.feature_map_fingerprint();
        } else {
          for (const auto& [v, fp] : fingerprints) match = match || fp == r.feature_map_fingerprint();
        }
        if (!match) {
          return Invalid(absl::StrFormat(
              "%s.feature_map_fingerprint is %016x but policy version %d of experiment '%s' has "
              "%016x; the worker's feature map (observation layout, bandwidths, L, seed) does not "
              "match the policy it claims",
              at, r.feature_map_fingerprint(), r.policy_version(), name(), expected));
        }
      }
      absl::StatusOr<Rollout> rollout = RolloutFromProto(r, obs_dim_, action_dim_);
      if (!rollout.ok()) return Invalid(absl::StrCat(at, ": ", rollout.status().message()));
      if (absl::Status s = rollout->Validate(obs_dim_, action_dim_, max_steps); !s.ok()) {
        return Invalid(absl::StrCat(at, ": ", s.message()));
      }
      // The learner fits the actions as applied: a worker records them clipped to the bounds (its
      // draws go in raw_actions). One outside was not applied as recorded; before, it was stored
      // and learned from. The slack covers the float the action travels as.
      const v1::ActionBounds& bounds = config().action_bounds();
      for (Eigen::Index k = 0; k < rollout->actions.rows(); ++k) {
        for (int d = 0; d < action_dim_; ++d) {
          const double a = rollout->actions(k, d), lo = bounds.low(d), hi = bounds.high(d);
          const double slack = 1e-6 * std::max({1.0, std::abs(lo), std::abs(hi)});
          if (a < lo - slack || a > hi + slack) {
            return Invalid(absl::StrCat(at, ".actions: step ", k, ", dim ", d, " is ", a,
                                        ", outside the experiment's action_bounds [", lo, ", ",
                                        hi, "]; record the action clipped to the bounds"));
          }
        }
      }
    }
    return absl::OkStatus();
  }

  void Run() {
    // Lower this thread's priority only (on Linux a thread id names a schedulable entity).
    if (options_.learner_nice > 0 &&
        setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), options_.learner_nice) != 0) {
      REPS_LOG(WARNING) << "experiment '" << name() << "': cannot lower the learner thread's "
                        << "priority: " << std::strerror(errno);
    }
    while (true) {
      int64_t last_seq = 0;
      int64_t prev_consumed = 0;
      int64_t iteration = 0;
      int64_t version = 0;
      {
        absl::MutexLock lock(&mu_);
        const auto wake = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
          return stopping_ || UpdateDueLocked();
        };
        mu_.AwaitWithTimeout(absl::Condition(&wake), options_.idle_poll);
        if (stopping_) break;
        if (!UpdateDueLocked()) continue;
        update_running_ = true;
        update_started_ = absl::Now();
        last_seq = total_rollouts_;
        prev_consumed = consumed_seq_;
        iteration = iteration_ + 1;
        version = policy_->version();
      }
      RunUpdate(iteration, version, last_seq, prev_consumed);
    }
    ended_.Notify();
  }

  // One update; called by the learner thread with update_running_ set. Holds no lock while it
  // reads the window or computes.
  void RunUpdate(int64_t iteration, int64_t version, int64_t last_seq, int64_t prev_consumed) {
    const absl::Time start = absl::Now();
    v1::IterationMetrics m;
    m.set_iteration(iteration);
    std::optional<v1::Policy> policy;
    absl::Status failure;  // a store failure: the update is not recorded and is retried
    absl::StatusOr<std::vector<std::pair<int64_t, v1::Rollout>>> rows =
        store_->NewestRollouts(stored_.experiment_id, last_seq,
                               static_cast<int>(config().window_rollouts()));
    if (!rows.ok()) {
      failure = rows.status();
    } else {
      std::vector<Rollout> window;
      window.reserve(rows->size());
      double new_reward = 0;
      int64_t new_steps = 0;
      int new_rollouts = 0;
      for (const auto& [seq, proto] : *rows) {
        absl::StatusOr<Rollout> r = RolloutFromProto(proto, obs_dim_, action_dim_);
        if (!r.ok()) {
          failure = absl::DataLossError(absl::StrCat("stored roll-out seq ", seq, ": ",
                                                     r.status().message()));
          break;
        }
        if (seq > prev_consumed) {
          new_reward += r->rewards.sum();
          new_steps += r->steps();
          ++new_rollouts;
        }
        window.push_back(*std::move(r));
      }
      if (failure.ok()) {
        m.set_num_rollouts(static_cast<uint32_t>(window.size()));
        m.set_num_transitions(static_cast<uint64_t>(CountTransitions(window)));
        m.set_window_first_seq(rows->empty() ? 0 : rows->front().first);
        m.set_window_last_seq(last_seq);
        m.set_mean_reward_new(new_steps > 0 ? new_reward / static_cast<double>(new_steps) : 0);
        m.set_mean_return_new(new_rollouts > 0 ? new_reward / new_rollouts : 0);
        absl::StatusOr<UpdateResult> result = updater_->Update(window);
        if (!result.ok()) {
          m.set_update_failed(true);
          m.set_message(absl::StrCat("update failed: ", result.status().ToString()));
        } else {
          FillDiagnostics(result->diagnostics, &m);
          if (result->feature_policy.has_value() &&
              result->feature_policy->state_dim() == obs_dim_ &&
              result->feature_policy->action_dim() == action_dim_) {
            policy.emplace();
            PolicyToProto(*result->feature_policy,
                          {name(), version + 1, iteration, NowUnixMs()},
                          /*include_feature_matrices=*/false, &*policy);
            m.set_policy_version(version + 1);
            m.set_feasible(true);
            SetPolicyKl(*result->feature_policy, window, &m);
          } else if (result->feature_policy.has_value()) {
            m.set_feasible(false);  // nothing published (IterationMetrics.feasible)
            m.set_message(absl::StrCat("the learner's policy has ", result->feature_policy->state_dim(),
                                       " state / ", result->feature_policy->action_dim(),
                                       " action dims; the experiment has ", obs_dim_, " / ",
                                       action_dim_));
          } else if (result->policy != nullptr) {
            m.set_feasible(false);
            m.set_message(absl::StrCat("the learner produced no feature policy (",
                                       v1::Method_Name(config().method()),
                                       "); workers keep the previous version"));
          } else if (m.message().empty()) {
            m.set_message("the dual had no usable solution");
          }
        }
      }
    }
    m.mutable_seconds()->set_service_total(absl::ToDoubleSeconds(absl::Now() - start));
    m.set_finished_unix_ms(NowUnixMs());
    if (failure.ok()) {
      absl::MutexLock publish(&publish_mu_);
      if (abandoned_) {
        MarkIdle(absl::StrCat("update of iteration ", iteration, " abandoned"));
        return;
      }
      failure = store_->RecordIteration(stored_.experiment_id, m, policy ? &*policy : nullptr);
    }
    if (!failure.ok()) {
      REPS_LOG(ERROR) << "experiment '" << name() << "' iteration " << iteration
                      << " not stored, retrying in "
                      << absl::FormatDuration(options_.retry_after_error) << ": " << failure;
      absl::MutexLock lock(&mu_);
      update_running_ = false;
      store_error_ = failure.ToString();
      retry_not_before_ = absl::Now() + options_.retry_after_error;
      return;
    }
    std::shared_ptr<const PolicySnapshot> snap;
    if (policy) snap = std::make_shared<const PolicySnapshot>(*std::move(policy));
    std::string workers;
    {
      absl::MutexLock lock(&mu_);
      iteration_ = iteration;
      consumed_seq_ = last_seq;
      if (snap) {
        fingerprints_[snap->version()] = snap->fingerprint();
        policy_ = std::move(snap);  // watchers wake when mu_ is released
      }
      curve_.push_back(m);
      store_error_.clear();
      workers = WorkersLineLocked();  // while the update still counts as running (ActiveLocked)
      update_running_ = false;
    }
    if (m.policy_version() > 0) {
      REPS_LOG(INFO) << "experiment '" << name() << "' " << StatusLine(m) << "; " << workers;
    } else {
      REPS_LOG(WARNING) << "experiment '" << name() << "' " << StatusLine(m) << "; version "
                        << version << " stays; " << workers;
    }
  }

  // "3 active workers of 5 seen, policy lag max 1 (w1 1, w2 0, w3 0)", at most 8 named; only
  // the active ones count (a stopped worker's lag grows with every update).
  std::string WorkersLineLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    const int64_t now = NowUnixMs();
    int64_t max_lag = 0;
    int active = 0;
    std::vector<std::string> named;
    for (const auto& [id, w] : workers_) {
      if (!ActiveLocked(w, now)) continue;
      ++active;
      const int64_t lag = PolicyLagLocked(w);
      max_lag = std::max(max_lag, lag);
      if (named.size() < 8) named.push_back(absl::StrCat(id.empty() ? "(unnamed)" : id, " ", lag));
    }
    if (active == 0) return absl::StrCat("no active workers (", workers_.size(), " seen)");
    return absl::StrCat(active, " active workers of ", workers_.size(), " seen, policy lag max ",
                        max_lag, " (", absl::StrJoin(named, ", "), active > 8 ? ", ..." : "", ")");
  }

  void MarkIdle(const std::string& why) {
    REPS_LOG(WARNING) << "experiment '" << name() << "': " << why;
    absl::MutexLock lock(&mu_);
    update_running_ = false;
  }

  // m.policy_kl: the new policy's KL from the one served now, over the window's states. The
  // served policy cannot change during an update (only this thread publishes).
  void SetPolicyKl(const GaussianPolicy& next, const std::vector<Rollout>& window,
                   v1::IterationMetrics* m) {
    std::shared_ptr<const PolicySnapshot> served;
    {
      absl::MutexLock lock(&mu_);
      served = policy_;
    }
    absl::StatusOr<GaussianPolicy> previous = PolicyFromProto(served->proto());
    absl::StatusOr<double> kl = previous.ok()
                                    ? MeanPolicyKl(next, *previous, WindowActionStates(window))
                                    : absl::StatusOr<double>(previous.status());
    if (kl.ok()) {
      m->set_policy_kl(*kl);
    } else {
      REPS_LOG(WARNING) << "experiment '" << name() << "' iteration " << m->iteration()
                        << ": no policy KL from version " << served->version() << ": "
                        << kl.status();
    }
  }

  static void FillDiagnostics(const UpdateDiagnostics& d, v1::IterationMetrics* m) {
    m->set_feasible(d.dual.feasible);
    m->set_message(d.update_basis_fallback
                       ? absl::StrCat(UpdateDiagnostics::kUpdateBasisFallbackNote,
                                      d.dual.message.empty() ? "" : "; ", d.dual.message)
                       : d.dual.message);
    m->set_eta(d.dual.eta);
    m->set_kl(d.dual.kl);
    m->set_ess(d.dual.ess);
    m->set_dual_iterations(d.dual.iterations);
    m->set_dual_dimension(d.dual_dimension);
    m->set_mean_reward(d.mean_reward);
    v1::PhaseSeconds* t = m->mutable_seconds();
    t->set_hyperparameters(d.seconds.hyperparameters);
    t->set_embedding(d.seconds.embedding);
    t->set_dual(d.seconds.dual);
    t->set_policy(d.seconds.policy);
    t->set_total(d.seconds.total);
    t->set_search_embedding(d.seconds.search_embedding);
    t->set_search_value(d.seconds.search_value);
    t->set_search_policy(d.seconds.search_policy);
    m->set_search_evaluations(d.search_evaluations);
    v1::HyperParameterValues* h = m->mutable_hyper();
    for (double v : d.hyper.value_bandwidths) h->add_value_bandwidths(v);
    for (double v : d.hyper.action_bandwidths) h->add_action_bandwidths(v);
    h->set_embedding_regularizer(d.hyper.embedding_regularizer);
    for (double v : d.hyper.policy_bandwidths) h->add_policy_bandwidths(v);
    h->set_policy_prior_variance(d.hyper.policy_prior_variance);
    h->set_policy_noise_variance(d.hyper.policy_noise_variance);
  }

  const StoredExperiment stored_;
  const ExperimentManagerOptions options_;
  const std::shared_ptr<RolloutStore> store_;
  const int obs_dim_;
  const int action_dim_;

  absl::Mutex ingest_mu_ ABSL_ACQUIRED_BEFORE(mu_);
  // Batches the store could not take since the last log line about it, and that line's time.
  int64_t store_failures_unlogged_ ABSL_GUARDED_BY(ingest_mu_) = 0;
  int64_t last_store_failure_log_ms_ ABSL_GUARDED_BY(ingest_mu_) = 0;

  absl::Mutex mu_;
  std::shared_ptr<const PolicySnapshot> policy_ ABSL_GUARDED_BY(mu_);
  std::map<int64_t, uint64_t> fingerprints_ ABSL_GUARDED_BY(mu_);  // version -> fingerprint
  int64_t iteration_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t total_rollouts_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t consumed_seq_ ABSL_GUARDED_BY(mu_) = 0;  // newest roll-out of the last update's window
  std::deque<RolloutSummary> window_ ABSL_GUARDED_BY(mu_);
  int64_t window_transitions_ ABSL_GUARDED_BY(mu_) = 0;
  std::map<std::string, WorkerInfo> workers_ ABSL_GUARDED_BY(mu_);
  std::vector<v1::IterationMetrics> curve_ ABSL_GUARDED_BY(mu_);
  std::string store_error_ ABSL_GUARDED_BY(mu_);
  bool update_running_ ABSL_GUARDED_BY(mu_) = false;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  bool deleted_ ABSL_GUARDED_BY(mu_) = false;
  absl::Time retry_not_before_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
  absl::Time update_started_ ABSL_GUARDED_BY(mu_);

  // Held while an update's result is written; Abandon() takes it to fence the learner thread
  // off the store.
  absl::Mutex publish_mu_;
  bool abandoned_ ABSL_GUARDED_BY(publish_mu_) = false;

  // Used only by the learner thread (and constructed before it starts).
  const std::unique_ptr<PolicyUpdater> updater_;
  const std::string updater_error_;
  std::thread thread_;
  absl::Notification ended_;
};

// ------------------------------------------------------------------------------------------

absl::StatusOr<std::shared_ptr<const PolicySnapshot>> PolicyWatch::Next(int64_t after,
                                                                       absl::Time deadline) {
  return experiment_->WaitNeeded(after, deadline);
}

void PolicyWatch::Fill(const PolicySnapshot& snapshot, const std::string& worker_id,
                       bool regenerates, std::vector<uint64_t>* known,
                       v1::GetPolicyResponse* out) {
  experiment_->FillResponse(snapshot, /*if_newer_than=*/snapshot.version() - 1, worker_id,
                            regenerates, known, out);
}

ExperimentManager::ExperimentManager(ExperimentManagerOptions options,
                                     std::shared_ptr<RolloutStore> store,
                                     PolicyUpdaterFactory factory)
    : options_(std::move(options)),
      store_(std::move(store)),
      factory_(std::move(factory)),
      started_(absl::Now()) {}

absl::StatusOr<std::unique_ptr<ExperimentManager>> ExperimentManager::Create(
    ExperimentManagerOptions options, std::shared_ptr<RolloutStore> store,
    PolicyUpdaterFactory factory) {
  RETURN_IF_ERROR(options.Validate());
  if (store == nullptr) return Invalid("ExperimentManager: store is null");
  if (!factory) return Invalid("ExperimentManager: updater factory is empty");
  std::unique_ptr<ExperimentManager> m(
      new ExperimentManager(std::move(options), std::move(store), std::move(factory)));
  ASSIGN_OR_RETURN(std::vector<StoredExperiment> stored, m->store_->ListExperiments());
  for (StoredExperiment& e : stored) {
    // Stored with the defaults of its day filled in; fields added since are unset in it, so
    // today's defaults fill them (every reader, and CreateExperiment's comparison, sees them).
    e.config = WithDefaults(std::move(e.config));
    const int window = static_cast<int>(e.config.window_rollouts());
    ASSIGN_OR_RETURN(ExperimentState st,
                     m->store_->LoadState(e.experiment_id, window, m->options_.max_workers_tracked));
    std::unique_ptr<PolicyUpdater> updater;
    std::string updater_error;
    absl::StatusOr<std::unique_ptr<PolicyUpdater>> made = m->factory_(e.config);
    if (made.ok()) {
      updater = *std::move(made);
    } else {
      updater_error = made.status().ToString();
      REPS_LOG(ERROR) << "experiment '" << e.name << "': cannot create its learner ("
                      << updater_error << "); it serves its stored policy but will not update";
    }
    const int64_t iterations = st.iterations.empty() ? 0 : st.iterations.back().iteration();
    const int64_t version = st.latest_policy ? st.latest_policy->version() : 0;
    const int64_t rollouts = st.total_rollouts;
    auto exp = std::make_shared<Experiment>(e, m->options_, m->store_, std::move(updater),
                                            updater_error);
    RETURN_IF_ERROR(exp->Restore(std::move(st)));
    REPS_LOG(INFO) << "experiment '" << e.name << "' resumed: iteration " << iterations
                   << ", policy version " << version << ", " << rollouts << " roll-outs stored";
    exp->Start(exp);
    absl::MutexLock lock(&m->mu_);
    m->experiments_[e.name] = std::move(exp);
  }
  return m;
}

ExperimentManager::~ExperimentManager() { Shutdown(absl::ZeroDuration()); }

absl::StatusOr<std::shared_ptr<Experiment>> ExperimentManager::Find(const std::string& name,
                                                                    const std::string& field) {
  absl::MutexLock lock(&mu_);
  auto it = experiments_.find(name);
  if (it != experiments_.end()) return it->second;
  std::vector<std::string> names;
  for (const auto& [n, e] : experiments_) {
    if (names.size() < 20) names.push_back(n);
  }
  return Invalid(absl::StrCat(field, " '", name, "' does not exist; known experiments: [",
                              absl::StrJoin(names, ", "), "]"));
}

absl::StatusOr<v1::CreateExperimentResponse> ExperimentManager::CreateExperiment(
    const v1::ExperimentConfig& raw) {
  ASSIGN_OR_RETURN(v1::ExperimentConfig config, NormalizeExperimentConfig(raw));
  absl::MutexLock admin(&admin_mu_);
  if (shut_down_) return absl::UnavailableError("the server is shutting down");
  ReapRetired();
  if (half_deleted_.count(config.name()) > 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("experiment '", config.name(), "' is half deleted (the store could not "
                     "delete it); delete it again first"));
  }
  {
    absl::MutexLock lock(&mu_);
    auto it = experiments_.find(config.name());
    if (it != experiments_.end()) {
      if (google::protobuf::util::MessageDifferencer::Equals(it->second->config(), config)) {
        v1::CreateExperimentResponse resp;
        *resp.mutable_config() = config;
        resp.set_created(false);
        return resp;
      }
      return absl::AlreadyExistsError(
          absl::StrCat("experiment '", config.name(),
                       "' already exists with a different config (stored -> given: ",
                       ConfigDifferences(it->second->config(), config),
                       "); delete it first or choose another name"));
    }
  }
  if (config.method() == v1::METHOD_EXACT) {
    // Its policy is an exact-kernel GP (Eq. 16-17) over the window's states, which no worker can
    // run: the experiment would serve its exploratory policy for ever. Checked after the lookup
    // above, like the size checks below, so an experiment stored before these refusals is still
    // found (created = false) when a server restarts with the file that made it.
    return Invalid(
        "method is METHOD_EXACT: its policy is a kernel GP over the window's states that workers "
        "cannot run, so the experiment would never publish a policy; use "
        "METHOD_FEATURES_EXACT_DUAL (exact kernels for each update's dual, a feature policy for "
        "the workers) or METHOD_FOURIER_FEATURES; exact kernels throughout are for offline runs "
        "(reps-experiment --method=exact)");
  }
  if (MaxRolloutBytes(config) > options_.max_message_bytes) {
    return Invalid(absl::StrCat(
        "max_rollout_steps is ", config.max_rollout_steps(), ": a roll-out of that length with ",
        config.observation().dim(), " observation dims is about ", MaxRolloutBytes(config),
        " bytes, over the server's message limit of ", options_.max_message_bytes,
        " bytes; lower max_rollout_steps or raise --max_message_bytes"));
  }
  if (PolicyBytes(config) > options_.max_message_bytes) {
    return Invalid(absl::StrCat("features.policy is ", config.features().policy(),
                                ": its policy message (with the feature matrices a worker "
                                "that does not regenerate maps receives) is about ",
                                PolicyBytes(config),
                                " bytes, over the server's message limit of ",
                                options_.max_message_bytes, " bytes; raise --max_message_bytes"));
  }
  absl::StatusOr<std::unique_ptr<PolicyUpdater>> updater = factory_(config);
  if (!updater.ok()) {
    return Invalid(absl::StrCat("the learner refuses this config: ", updater.status().message()));
  }
  ASSIGN_OR_RETURN(GaussianPolicy exploratory,
                   GaussianPolicy::Exploratory(static_cast<int>(config.observation().dim()),
                                               ConfigActionBounds(config), config.exploration_std()));
  const int64_t now = NowUnixMs();
  v1::Policy initial;
  PolicyToProto(exploratory, {config.name(), 1, 0, now}, false, &initial);
  ASSIGN_OR_RETURN(StoredExperiment stored, store_->CreateExperiment(config, initial, now));
  ExperimentState st;
  st.latest_policy = initial;
  st.policy_fingerprints.emplace_back(1, initial.feature_map().fingerprint());
  auto exp = std::make_shared<Experiment>(std::move(stored), options_, store_,
                                          *std::move(updater), "");
  RETURN_IF_ERROR(exp->Restore(std::move(st)));
  exp->Start(exp);
  {
    absl::MutexLock lock(&mu_);
    experiments_[config.name()] = exp;
  }
  REPS_LOG(INFO) << "experiment '" << config.name() << "' created: " << config.observation().dim()
                 << " observation dims, " << config.action_bounds().low_size()
                 << " action dims, first update after " << config.initial_rollouts()
                 << " roll-outs, then every " << config.rollouts_per_update() << " on the newest "
                 << config.window_rollouts();
  v1::CreateExperimentResponse resp;
  *resp.mutable_config() = config;
  resp.set_created(true);
  return resp;
}

absl::StatusOr<v1::GetExperimentResponse> ExperimentManager::GetExperiment(
    const std::string& name) {
  ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e, Find(name, "experiment"));
  v1::GetExperimentResponse resp;
  *resp.mutable_config() = e->config();
  resp.set_created_unix_ms(e->stored().created_unix_ms);
  return resp;
}

v1::ListExperimentsResponse ExperimentManager::ListExperiments() {
  v1::ListExperimentsResponse resp;
  absl::MutexLock lock(&mu_);
  for (const auto& [name, e] : experiments_) {
    v1::GetExperimentResponse* r = resp.add_experiments();
    *r->mutable_config() = e->config();
    r->set_created_unix_ms(e->stored().created_unix_ms);
  }
  return resp;
}

absl::Status ExperimentManager::DeleteExperiment(const std::string& name) {
  absl::MutexLock admin(&admin_mu_);
  if (shut_down_) return absl::UnavailableError("the server is shutting down");
  int64_t experiment_id = 0;
  if (auto h = half_deleted_.find(name); h != half_deleted_.end()) {
    experiment_id = h->second;  // stopped and out of service already: only the store is left
  } else {
    ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e, Find(name, "experiment"));
    {
      absl::MutexLock lock(&mu_);
      experiments_.erase(name);
    }
    e->Stop(/*deleted=*/true);
    e->Abandon();
    experiment_id = e->stored().experiment_id;
    retired_.push_back(std::move(e));
    ReapRetired();
  }
  // Before, a store that failed here (locked, full) left the experiment out of service but
  // stored: a retry answered "does not exist", and a restart resumed it. It is kept as
  // half-deleted instead, so that a retry finishes the delete.
  if (absl::Status s = store_->DeleteExperiment(experiment_id); !s.ok()) {
    half_deleted_[name] = experiment_id;
    REPS_LOG(ERROR) << "experiment '" << name << "': stopped, but the store could not delete it: "
                    << s;
    return absl::Status(
        s.code(), absl::StrCat("experiment '", name, "' is stopped and no longer served, but the "
                               "store could not delete it (", s.message(), "); delete it again "
                               "(a restart before that resumes it)"));
  }
  half_deleted_.erase(name);
  REPS_LOG(INFO) << "experiment '" << name << "' deleted";
  return absl::OkStatus();
}

void ExperimentManager::ReapRetired() {
  auto it = retired_.begin();
  while (it != retired_.end()) {
    if ((*it)->ended()) {
      (*it)->Join();
      it = retired_.erase(it);
    } else {
      ++it;
    }
  }
}

absl::StatusOr<v1::SubmitRolloutsResponse> ExperimentManager::SubmitRollouts(
    const v1::SubmitRolloutsRequest& req, const std::string& field_prefix) {
  ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e,
                   Find(req.experiment(), absl::StrCat(field_prefix, "experiment")));
  return e->Submit(req, field_prefix);
}

absl::StatusOr<v1::GetPolicyResponse> ExperimentManager::GetPolicy(
    const v1::GetPolicyRequest& req, const std::string& field_prefix) {
  ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e,
                   Find(req.experiment(), absl::StrCat(field_prefix, "experiment")));
  return e->GetPolicy(req, field_prefix);
}

absl::Status CheckPolicyQuery(int64_t if_newer_than, const std::string& worker_id,
                              const std::string& field_prefix) {
  if (if_newer_than < 0) {
    return Invalid(absl::StrCat(field_prefix, "if_newer_than is ", if_newer_than,
                                "; expected a version >= 0"));
  }
  if (worker_id.size() > 128) {
    return Invalid(absl::StrCat(field_prefix, "worker_id has ", worker_id.size(),
                                " characters; expected at most 128"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<PolicyWatch>> ExperimentManager::Watch(const std::string& name) {
  {
    absl::MutexLock lock(&mu_);
    if (stopping_) return absl::UnavailableError("the server is shutting down");
  }
  ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e, Find(name, "experiment"));
  return std::make_unique<PolicyWatch>(std::move(e));
}

absl::StatusOr<v1::GetStatusResponse> ExperimentManager::GetStatus(
    const v1::GetStatusRequest& req) {
  std::vector<std::shared_ptr<Experiment>> list;
  if (!req.experiment().empty()) {
    ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e, Find(req.experiment(), "experiment"));
    list.push_back(std::move(e));
  } else {
    absl::MutexLock lock(&mu_);
    for (const auto& [name, e] : experiments_) list.push_back(e);
  }
  v1::GetStatusResponse resp;
  for (const auto& e : list) *resp.add_experiments() = e->Status(req.include_curve());
  resp.set_uptime_seconds(absl::ToDoubleSeconds(absl::Now() - started_));
  resp.set_server_version(absl::StrCat("reps-server ", REPS_VERSION));  // CMakeLists.txt
  return resp;
}

absl::StatusOr<v1::ListRolloutsResponse> ExperimentManager::ListRollouts(
    const v1::ListRolloutsRequest& req) {
  if (req.experiment().empty()) {
    return Invalid("experiment is empty; name the experiment whose roll-outs to list");
  }
  ASSIGN_OR_RETURN(std::shared_ptr<Experiment> e, Find(req.experiment(), "experiment"));
  if (req.newest() < 1 || req.newest() > static_cast<uint32_t>(kMaxListedRollouts)) {
    return Invalid(absl::StrCat("newest is ", req.newest(), "; expected 1 to ",
                                kMaxListedRollouts, " roll-outs"));
  }
  if (req.min_policy_version() < 0) {
    return Invalid(absl::StrCat("min_policy_version is ", req.min_policy_version(),
                                "; expected 0 (any) or a policy version >= 1"));
  }
  const int64_t id = e->stored().experiment_id;
  // The answer must fit the message limit: keep the newest roll-outs that fit at their actual
  // size. They are read newest first in pages of as many as could fit at their largest with
  // their observations (the store reads those either way), so no page holds more than the limit
  // whatever the roll-outs' lengths (before, one page was all that was read: a config whose
  // longest roll-out is 40 times its usual one answered with a fortieth of what fits, flagged
  // as truncated). Dropped observations free their memory at once.
  const int64_t budget = options_.max_message_bytes - (int64_t{64} << 10);
  const int64_t largest = MaxRolloutBytes(e->config(), /*observations=*/true);
  const int64_t newest = req.newest();
  const int page = static_cast<int>(
      std::clamp<int64_t>(budget / std::max<int64_t>(largest, 1), 1, newest));
  std::vector<std::pair<int64_t, v1::Rollout>> kept;  // newest first
  int64_t used = 0;
  int64_t max_seq = std::numeric_limits<int64_t>::max();
  bool full = false;  // a roll-out did not fit
  while (!full && static_cast<int64_t>(kept.size()) < newest) {
    const int want = static_cast<int>(
        std::min<int64_t>(page, newest - static_cast<int64_t>(kept.size())));
    ASSIGN_OR_RETURN(auto rows,
                     store_->NewestRollouts(id, max_seq, want, req.min_policy_version()));
    for (auto it = rows.rbegin(); it != rows.rend(); ++it) {
      if (req.omit_observations()) {
        google::protobuf::RepeatedField<float>().Swap(it->second.mutable_observations());
      }
      const int64_t size = static_cast<int64_t>(it->second.ByteSizeLong()) + 16;
      if (used + size > budget) {
        full = true;
        break;
      }
      used += size;
      kept.push_back(std::move(*it));
    }
    if (static_cast<int>(rows.size()) < want) break;  // nothing older is kept
    max_seq = rows.front().first - 1;
  }
  v1::ListRolloutsResponse resp;
  ASSIGN_OR_RETURN(int64_t total, store_->CountRollouts(id));
  resp.set_rollouts_total(total);
  // Fewer than asked for although more are stored: the next one did not fit.
  resp.set_truncated(full);
  for (auto it = kept.rbegin(); it != kept.rend(); ++it) {
    resp.add_seqs(it->first);
    *resp.add_rollouts() = std::move(it->second);
  }
  return resp;
}

std::string ExperimentManager::RenderMetrics() {
  std::vector<std::shared_ptr<Experiment>> list;
  {
    absl::MutexLock lock(&mu_);
    for (const auto& [name, e] : experiments_) list.push_back(e);
  }
  std::string out;
  out +=
      "# HELP reps_iteration Completed learner updates.\n# TYPE reps_iteration gauge\n"
      "# HELP reps_policy_version Latest published policy version.\n"
      "# TYPE reps_policy_version gauge\n"
      "# HELP reps_rollouts_total Roll-outs stored.\n# TYPE reps_rollouts_total counter\n"
      "# HELP reps_window_rollouts Roll-outs in the current window.\n"
      "# TYPE reps_window_rollouts gauge\n"
      "# HELP reps_window_transitions Transitions in the current window.\n"
      "# TYPE reps_window_transitions gauge\n"
      "# HELP reps_rollouts_waiting Roll-outs newer than the last update's window.\n"
      "# TYPE reps_rollouts_waiting gauge\n"
      "# HELP reps_update_running 1 while an update runs.\n# TYPE reps_update_running gauge\n"
      "# HELP reps_last_update_feasible 1 if the last update published a policy.\n"
      "# TYPE reps_last_update_feasible gauge\n"
      "# HELP reps_last_update_eta Dual temperature of the last update.\n"
      "# TYPE reps_last_update_eta gauge\n"
      "# HELP reps_last_update_kl Achieved KL of the last update.\n"
      "# TYPE reps_last_update_kl gauge\n"
      "# HELP reps_last_update_ess Effective sample size of the last update.\n"
      "# TYPE reps_last_update_ess gauge\n"
      "# HELP reps_last_update_policy_kl KL of the last published policy from the one before, "
      "averaged over the window's states.\n# TYPE reps_last_update_policy_kl gauge\n"
      "# HELP reps_last_update_mean_reward Mean reward per step of the roll-outs new to the "
      "last update.\n# TYPE reps_last_update_mean_reward gauge\n"
      "# HELP reps_last_update_seconds Wall time of the last update by phase.\n"
      "# TYPE reps_last_update_seconds gauge\n"
      "# HELP reps_worker_policy_lag Latest version minus the version of the worker's newest "
      "roll-out (active workers only).\n# TYPE reps_worker_policy_lag gauge\n"
      "# HELP reps_active_workers Workers seen within the active-worker window (2 minutes).\n"
      "# TYPE reps_active_workers gauge\n";
  for (const auto& e : list) e->RenderMetrics(&out);
  return out;
}

void ExperimentManager::BeginShutdown() {
  std::vector<std::shared_ptr<Experiment>> list;
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
    for (const auto& [name, e] : experiments_) list.push_back(e);
  }
  for (const auto& e : list) e->Stop(/*deleted=*/false);
}

bool ExperimentManager::Shutdown(absl::Duration grace) {
  absl::MutexLock admin(&admin_mu_);
  if (shut_down_) return true;
  shut_down_ = true;
  BeginShutdown();
  std::vector<std::shared_ptr<Experiment>> list = retired_;
  {
    absl::MutexLock lock(&mu_);
    for (const auto& [name, e] : experiments_) list.push_back(e);
  }
  const absl::Time deadline = absl::Now() + grace;
  bool clean = true;
  for (const auto& e : list) {
    if (e->update_running()) {
      REPS_LOG(INFO) << "experiment '" << e->name() << "': waiting up to "
                     << absl::FormatDuration(std::max(deadline - absl::Now(), absl::ZeroDuration()))
                     << " for the running update";
    }
    if (e->WaitEnded(std::max(deadline - absl::Now(), absl::ZeroDuration()) +
                     absl::Milliseconds(1))) {
      e->Join();
    } else {
      e->Abandon();
      e->Detach();
      clean = false;
      REPS_LOG(WARNING) << "experiment '" << e->name()
                        << "': update abandoned at shutdown; it reruns after a restart";
    }
  }
  retired_.clear();
  return clean;
}

int ExperimentManager::num_experiments() {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(experiments_.size());
}

}  // namespace reps
