#include "sim/worker.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "client/runtime/held_draw_policy.h"
#include "client/runtime/rng.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

using SteadyClock = std::chrono::steady_clock;

std::string RunTag() {
  const uint64_t seed =
      static_cast<uint64_t>(SteadyClock::now().time_since_epoch().count()) ^
      (static_cast<uint64_t>(absl::ToUnixNanos(absl::Now())) * 0x9e3779b97f4a7c15ull) ^
      (static_cast<uint64_t>(getpid()) << 40);
  Rng rng(seed);
  return absl::StrFormat("%08x", static_cast<uint32_t>(rng.NextU64()));
}

// Sleeps until `t` in slices, returning early (false) when `stop` turns true.
template <typename Stop>
bool SleepUntil(SteadyClock::time_point t, Stop stop) {
  for (;;) {
    if (stop()) return false;
    const SteadyClock::time_point now = SteadyClock::now();
    if (now >= t) return true;
    std::this_thread::sleep_until(std::min(t, now + std::chrono::milliseconds(100)));
  }
}

}  // namespace

absl::Status SimWorkerOptions::Validate() const {
  if (workers < 1 || workers > 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("workers = ", workers, ": must be in [1, 1024]"));
  }
  if (!(rate_hz >= 0.0) || !std::isfinite(rate_hz)) {
    return absl::InvalidArgumentError(
        absl::StrCat("rate_hz = ", rate_hz, ": must be >= 0 (0: as fast as possible)"));
  }
  if (max_rollouts < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_rollouts = ", max_rollouts, ": must be >= 0 (0: no limit)"));
  }
  if (until_iteration < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("until_iteration = ", until_iteration, ": must be >= 0 (0: no limit)"));
  }
  if (worker_prefix.empty() || worker_prefix.size() > 100) {
    return absl::InvalidArgumentError(absl::StrCat(
        "worker_prefix '", worker_prefix, "': must be 1-100 characters (ids are <= 128)"));
  }
  for (char c : worker_prefix) {
    if (c < 0x21 || c > 0x7e) {
      return absl::InvalidArgumentError(absl::StrCat(
          "worker_prefix '", worker_prefix, "': only printable ASCII without spaces"));
    }
  }
  if (enqueue_wait <= absl::ZeroDuration() || demand_poll <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("enqueue_wait and demand_poll must be > 0");
  }
  return absl::OkStatus();
}

absl::Status CheckEnvironmentMatchesExperiment(const Environment& env,
                                               const v1::ExperimentConfig& config) {
  const std::string what =
      absl::StrCat("environment '", env.name(), "' vs experiment '", config.name(), "'");
  if (static_cast<int>(config.observation().dim()) != env.observation_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, ": observation.dim is ", config.observation().dim(),
                     " but the environment observes ", env.observation_dim(), " numbers"));
  }
  std::set<int> periodic_env;
  const std::vector<bool> p = env.periodic();
  for (int d = 0; d < static_cast<int>(p.size()); ++d) {
    if (p[d]) periodic_env.insert(d);
  }
  std::set<int> periodic_config(config.observation().periodic_dims().begin(),
                                config.observation().periodic_dims().end());
  if (periodic_env != periodic_config) {
    std::string env_list, config_list;
    for (int d : periodic_env) absl::StrAppend(&env_list, env_list.empty() ? "" : ",", d);
    for (int d : periodic_config) absl::StrAppend(&config_list, config_list.empty() ? "" : ",", d);
    return absl::InvalidArgumentError(absl::StrCat(what, ": observation.periodic_dims is [",
                                                   config_list, "] but the environment's angles "
                                                   "are [", env_list, "]"));
  }
  const ActionBounds eb = env.action_bounds();
  const v1::ActionBounds& cb = config.action_bounds();
  if (cb.low_size() != eb.dim() || cb.high_size() != eb.dim()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": action_bounds has ", cb.low_size(),
                                                   " dims but the environment takes ", eb.dim()));
  }
  for (int d = 0; d < eb.dim(); ++d) {
    if (cb.low(d) < eb.low(d) || cb.high(d) > eb.high(d)) {
      return absl::InvalidArgumentError(absl::StrCat(
          what, ": action_bounds[", d, "] = [", cb.low(d), ", ", cb.high(d),
          "] is not inside the environment's [", eb.low(d), ", ", eb.high(d), "]"));
    }
  }
  return absl::OkStatus();
}

struct SimWorkerPool::WorkerState {
  std::unique_ptr<Environment> env;
  std::string worker_id;
  std::atomic<int64_t> version{0};
  std::atomic<bool> waiting{false};
};

SimWorkerPool::SimWorkerPool(LearnerClient* client, RolloutUploader* uploader,
                             v1::ExperimentConfig config, SimWorkerOptions options,
                             Canceller* cancel)
    : client_(client),
      uploader_(uploader),
      config_(std::move(config)),
      options_(std::move(options)),
      cancel_(cancel),
      run_tag_(RunTag()) {}

absl::StatusOr<std::unique_ptr<SimWorkerPool>> SimWorkerPool::Start(
    LearnerClient* client, RolloutUploader* uploader, const v1::ExperimentConfig& config,
    const SimWorkerOptions& options, Canceller* cancel) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  EnvironmentOptions env_options;
  env_options.init = options.init;
  std::unique_ptr<SimWorkerPool> pool(
      new SimWorkerPool(client, uploader, config, options, cancel));
  for (int i = 0; i < options.workers; ++i) {
    absl::StatusOr<std::unique_ptr<Environment>> env =
        MakeEnvironment(options.environment, env_options);
    if (!env.ok()) return env.status();
    if (i == 0) {
      if (absl::Status s = CheckEnvironmentMatchesExperiment(**env, config); !s.ok()) return s;
    }
    auto state = std::make_unique<WorkerState>();
    state->env = *std::move(env);
    state->worker_id = absl::StrCat(options.worker_prefix, "/w", i);
    pool->states_.push_back(std::move(state));
  }
  pool->running_ = options.workers;
  for (int i = 0; i < options.workers; ++i) {
    pool->threads_.emplace_back([p = pool.get(), i] { p->RunWorker(i); });
  }
  return pool;
}

SimWorkerPool::~SimWorkerPool() {
  RequestStop();
  Join(absl::InfiniteDuration());
}

void SimWorkerPool::RequestStop() { stop_.store(true, std::memory_order_release); }

bool SimWorkerPool::done() const { return running_.load(std::memory_order_acquire) == 0; }

bool SimWorkerPool::Join(absl::Duration timeout) {
  absl::MutexLock join(&join_mu_);
  {
    absl::MutexLock lock(&mu_);
    const auto finished = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return done(); };
    if (!mu_.AwaitWithTimeout(absl::Condition(&finished), timeout)) return false;
  }
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
  return true;
}

absl::Status SimWorkerPool::status() const {
  absl::MutexLock lock(&mu_);
  return status_;
}

void SimWorkerPool::Fail(const absl::Status& s) {
  {
    absl::MutexLock lock(&mu_);
    if (status_.ok()) status_ = s;
  }
  RequestStop();
}

void SimWorkerPool::Warn(const std::string& warning, bool unreachable) {
  absl::MutexLock lock(&mu_);
  progress_.last_warning = warning;
  progress_.last_warning_unreachable = unreachable;
}

SimWorkerProgress SimWorkerPool::TakeProgress() {
  absl::MutexLock lock(&mu_);
  SimWorkerProgress p = progress_;
  p.min_version = 0;
  p.max_version = 0;
  p.waiting = 0;
  bool first = true;
  for (const auto& s : states_) {
    const int64_t v = s->version.load();
    if (first || v < p.min_version) p.min_version = v;
    if (first || v > p.max_version) p.max_version = v;
    first = false;
    p.waiting += s->waiting.load() ? 1 : 0;
  }
  const RolloutUploaderStats u = uploader_->stats();
  const ServerView view = ServerViewLocked(u);
  p.demand_latest = view.latest;
  p.demand_until = view.until;
  p.demand_here = u.queued + u.in_flight + in_progress_.load();
  progress_.window_rollouts = 0;
  progress_.window_steps = 0;
  progress_.window_reward = 0.0;
  progress_.window_newest_version = 0;
  progress_.last_warning.clear();
  progress_.last_warning_unreachable = false;
  return p;
}

SimWorkerPool::ServerView SimWorkerPool::ServerViewLocked(const RolloutUploaderStats& u) const {
  // The newer of the two: an acknowledgement after the last status poll, or the poll (before,
  // the larger version of the two, which after a store replacement was the old store's).
  if (u.batches > status_after_batches_) return {u.latest_policy_version, u.rollouts_until_update};
  return {status_version_, status_until_update_};
}

SimWorkerPool::Demand SimWorkerPool::WaitForDemand(int64_t version, int64_t ignored_latest,
                                                   int64_t* latest_seen) {
  for (;;) {
    if (stopping()) return Demand::kStop;
    {
      absl::MutexLock reserve(&demand_mu_);
      // in_progress_ before the uploader's counts: a roll-out handed over in between (queued,
      // then in_progress_ decremented) is then counted twice, never not at all.
      const int64_t running = in_progress_.load();
      const RolloutUploaderStats u = uploader_->stats();
      ServerView view;
      {
        absl::MutexLock lock(&mu_);
        view = ServerViewLocked(u);
      }
      if (view.latest > version && view.latest != ignored_latest) {  // the caller refreshes
        *latest_seen = view.latest;
        return Demand::kNewerPolicy;
      }
      // Roll-outs queued here or still running count toward the server's demand. Before the
      // reservation, every worker that saw the last slot between this check and its roll-out's
      // start took it (the fake learner of the tests, asking 3 per update of 4 workers, got 16
      // where 15 were due now and then, and another update).
      const int64_t here = u.queued + u.in_flight + running;
      if (view.until >= 0 && view.until - here > 0) {
        ++in_progress_;
        return Demand::kGo;
      }
    }
    // No demand known: one worker at a time asks the server, at most every demand_poll.
    bool poll = false;
    {
      absl::MutexLock lock(&mu_);
      if (!status_polling_ && SteadyClock::now() - status_time_ >=
                                  absl::ToChronoNanoseconds(options_.demand_poll)) {
        status_polling_ = true;
        poll = true;
      }
    }
    if (!poll) {
      absl::SleepFor(std::min(options_.demand_poll / 4, absl::Milliseconds(20)));
      continue;
    }
    v1::GetStatusRequest req;
    req.set_experiment(config_.name());
    CallOptions call;
    call.max_attempts = 1;
    call.timeout = absl::Seconds(10);
    call.cancel = cancel_;
    const int64_t batches_before = uploader_->stats().batches;
    absl::StatusOr<v1::GetStatusResponse> st = client_->GetStatus(req, call);
    {
      absl::MutexLock lock(&mu_);
      status_polling_ = false;
      status_time_ = SteadyClock::now();
      status_after_batches_ = batches_before;
      if (st.ok() && st->experiments_size() == 1) {
        status_version_ = st->experiments(0).policy_version();
        status_until_update_ = st->experiments(0).rollouts_until_update();
      } else if (!st.ok()) {
        status_until_update_ = -1;  // unknown while the server cannot be asked
        progress_.last_warning = absl::StrCat("waiting for the learner: ", st.status().message());
        progress_.last_warning_unreachable = IsRetryable(st.status().code());
      }
    }
    // The experiment is gone: the server says INVALID_ARGUMENT "does not exist" for a name it
    // does not know (before, only NOT_FOUND ended the wait, so the workers of a deleted
    // experiment polled forever). CANCELLED, from a stopping pool, is not a failure.
    if (!st.ok() && (st.status().code() == absl::StatusCode::kNotFound ||
                     st.status().code() == absl::StatusCode::kInvalidArgument)) {
      Fail(st.status());
      return Demand::kStop;
    }
  }
}

void SimWorkerPool::RunWorker(int index) {
  WorkerState& state = *states_[index];
  Environment& env = *state.env;
  Rng rng = Rng(options_.seed).Fork(static_cast<uint64_t>(index));
  PolicyCache cache(client_, {config_.name(), state.worker_id, env.observation_dim(),
                              env.action_bounds().dim()});
  CallOptions call;
  call.cancel = cancel_;
  const double period_s = options_.rate_hz > 0 ? 1.0 / options_.rate_hz : 0.0;
  const auto period = std::chrono::duration_cast<SteadyClock::duration>(
      std::chrono::duration<double>(period_s));
  RolloutOptions ro;
  ro.max_steps = config_.max_rollout_steps() > 0 ? static_cast<int>(config_.max_rollout_steps())
                                                 : 2000;
  // The experiment's resets, not the environment's: exactly fixed_rollout_steps, or a reset
  // with probability 1 - gamma after every step (before, reps-sim used the environment's
  // constants, so an experiment's gamma of 0.5 or its fixed steps were ignored).
  if (config_.fixed_rollout_steps() > 0) {
    ro.max_steps = std::min(ro.max_steps, static_cast<int>(config_.fixed_rollout_steps()));
    ro.fixed_steps = static_cast<int>(config_.fixed_rollout_steps());
  } else if (config_.gamma() > 0.0 && config_.gamma() < 1.0) {
    ro.gamma = config_.gamma();
  }
  SteadyClock::time_point next;
  int64_t overruns = 0;
  ro.on_step = [&](const StepInfo&) {
    if (period_s > 0) {
      next += period;
      if (!SleepUntil(next, [&] { return stopping(); })) return false;
      const SteadyClock::time_point now = SteadyClock::now();
      if (now > next + period) {  // missed whole cycles: skip them, do not burst
        const int64_t missed = static_cast<int64_t>((now - next) / period);
        overruns += missed;
        next += missed * period;
      }
    }
    return !stopping();
  };
  int64_t sequence = 0;
  int failures = 0;
  while (!stopping()) {
    absl::StatusOr<bool> refreshed = cache.Refresh(call);
    if (!refreshed.ok()) {
      const absl::Status& s = refreshed.status();
      if (stopping() || s.code() == absl::StatusCode::kCancelled) break;
      if (!IsRetryable(s.code())) {
        Fail(absl::Status(s.code(), absl::StrCat(state.worker_id, ": ", s.message())));
        break;
      }
      Warn(absl::StrCat("policy refresh: ", s.message()), /*unreachable=*/true);  // retryable
      if (cache.current() == nullptr) {  // nothing to run yet: wait and ask again
        const absl::Duration wait = client_->Backoff(std::min(++failures, 10));
        SleepUntil(SteadyClock::now() + absl::ToChronoNanoseconds(wait),
                   [&] { return stopping(); });
        continue;
      }
      // Otherwise keep running the held policy while the server is away.
    } else {
      failures = 0;
    }
    std::shared_ptr<const CachedPolicy> policy = cache.current();
    state.version = policy->version;
    bool reserved = false;  // a slot in in_progress_ taken by WaitForDemand for this roll-out
    const auto at_target = [&] {
      return options_.until_iteration > 0 && policy->iteration >= options_.until_iteration;
    };
    if (options_.pace == SimWorkerOptions::Pace::kLearner && !at_target()) {
      state.waiting = true;
      int64_t latest = 0;
      Demand demand = WaitForDemand(policy->version, /*ignored_latest=*/-1, &latest);
      // A newer policy: fetch it and wait for demand under it (before, every waiting worker ran
      // at once, whatever the server still wanted). A worker that receives the target
      // iteration's policy stops without waiting.
      while (demand == Demand::kNewerPolicy) {
        int64_t ignored = -1;
        if (cache.Refresh(call).value_or(false)) {
          policy = cache.current();
          state.version = policy->version;
          if (at_target()) break;
        } else {
          // Nothing newer to fetch although `latest` said so: the server's store was replaced
          // (an acknowledgement from the old store said `latest`) or GetPolicy failed. Wait for
          // demand under the held policy, woken by any other version, instead of running
          // unpaced (before, until the new store's versions passed the old one's).
          ignored = latest;
        }
        demand = WaitForDemand(policy->version, ignored, &latest);
      }
      state.waiting = false;
      if (demand == Demand::kStop) break;
      reserved = demand == Demand::kGo;
    }
    const auto release = [&] {
      if (reserved) --in_progress_;
      reserved = false;
    };
    if (stopping()) {  // a stop during the refresh: no one-step roll-out (before, one was sent)
      release();
      break;
    }
    if (at_target()) {
      release();
      until_reached_ = true;
      break;
    }
    if (options_.max_rollouts > 0 && claimed_.fetch_add(1) >= options_.max_rollouts) {
      release();
      break;
    }
    next = SteadyClock::now();
    overruns = 0;
    // Held exploration (ExperimentConfig.exploration_hold_steps): the exploratory policy's
    // draws are kept for that many steps, from a seed of the worker's stream.
    std::unique_ptr<HeldDrawPolicy> held;
    if (policy->exploratory && config_.exploration_hold_steps() > 1) {
      absl::StatusOr<std::unique_ptr<HeldDrawPolicy>> h = HeldDrawPolicy::Create(
          std::shared_ptr<const Policy>(policy, &policy->policy),
          static_cast<int>(config_.exploration_hold_steps()), rng.NextU64());
      if (!h.ok()) {
        release();
        Fail(absl::Status(h.status().code(),
                          absl::StrCat(state.worker_id, ": ", h.status().message())));
        break;
      }
      held = *std::move(h);
    }
    if (!reserved) ++in_progress_;  // the slot this roll-out holds until it is queued
    absl::StatusOr<Rollout> rollout =
        RunRollout(env, held ? static_cast<const Policy&>(*held) : policy->policy, rng, ro);
    if (!rollout.ok()) {
      --in_progress_;
      Fail(absl::Status(rollout.status().code(),
                        absl::StrCat(state.worker_id, ": ", rollout.status().message())));
      break;
    }
    rollout->id = absl::StrCat(state.worker_id, "/", run_tag_, "/", sequence++);
    rollout->worker_id = state.worker_id;
    rollout->policy_version = policy->version;
    rollout->finished_unix_ms = absl::ToUnixMillis(absl::Now());
    bool queued = false;
    for (;;) {
      absl::Status s = uploader_->Enqueue(*rollout, policy->fingerprint, options_.enqueue_wait);
      if (s.ok()) {
        queued = true;
        break;
      }
      if (s.code() != absl::StatusCode::kResourceExhausted) {
        if (!stopping()) Warn(std::string(s.message()));
        break;
      }
      state.waiting = true;
      Warn(std::string(s.message()));
      if (stopping()) break;
    }
    state.waiting = false;
    --in_progress_;
    absl::MutexLock lock(&mu_);
    progress_.overruns += overruns;
    if (!queued) {
      ++progress_.not_queued;
      continue;
    }
    ++progress_.rollouts;
    progress_.steps += rollout->steps();
    ++progress_.window_rollouts;
    progress_.window_steps += rollout->steps();
    progress_.window_reward += rollout->rewards.sum();
    progress_.window_newest_version = std::max(progress_.window_newest_version, policy->version);
  }
  absl::MutexLock lock(&mu_);
  running_.fetch_sub(1, std::memory_order_acq_rel);
}

}  // namespace reps
