// reps-sim: simulator roll-out workers against a reps-server (sim/worker.h). N worker threads of
// one environment fetch the experiment's current policy, run roll-outs (in real time with
// --rate_hz, or as fast as possible), and upload them in the background; a progress line shows
// roll-outs sent, the policy versions in use and the mean reward. Stops on --max_rollouts,
// --until_iteration, --max_seconds or SIGINT/SIGTERM (a second signal exits at once), after
// uploading what is queued. With --evaluate it instead evaluates the current policy's mean.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <utility>

#include "absl/flags/flag.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "client/cli/connection_flags.h"
#include "client/cli/help_flags.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/reachability_notes.h"
#include "client/rpc/rollout_uploader.h"
#include "client/runtime/rng.h"
#include "sim/environments.h"
#include "sim/worker.h"
#include "sim/worker_eval.h"

ABSL_FLAG(std::string, experiment, "pendulum", "The experiment (reps-cli experiments list).");
ABSL_FLAG(std::string, env, "",
          "Environment: pendulum | reaching | puddle. Empty: the experiment's name when it is "
          "one of these.");
ABSL_FLAG(std::string, init, "",
          "Initial-state distribution of the environment (pendulum: uniform | down). Empty: the "
          "environment's default.");
ABSL_FLAG(int, workers, 1, "Worker threads, each with its own simulator (1..1024).");
ABSL_FLAG(double, rate_hz, 0.0,
          "Control steps per second per worker: 10 runs in real time at the robot's rate; 0 "
          "runs as fast as possible.");
ABSL_FLAG(std::string, pace, "learner",
          "learner: start exactly the roll-outs the server still needs for its next update "
          "(under each new policy, its demand again), so fast simulators do not flood it; free: "
          "produce continuously (load tests), limited only by the upload queue.");
ABSL_FLAG(uint64_t, seed, 0,
          "Seeds the workers' roll-outs (worker i uses stream i). 0: a fresh seed from the "
          "system's entropy, printed in the start line, so separate runs and replicas do not "
          "replay the same noise; give it to repeat a run. Roll-out ids stay unique across "
          "runs either way.");
ABSL_FLAG(int64_t, max_rollouts, 0, "Stop after this many roll-outs in total (0: no limit).");
ABSL_FLAG(int64_t, until_iteration, 0,
          "Stop once the server has completed this many learner updates (0: no limit): the "
          "workers stop on receiving that iteration's policy (with --pace=free, roll-outs "
          "still running are cut and uploaded and can start one more update).");
ABSL_FLAG(double, max_seconds, 0.0, "Stop after this many seconds (0: no limit).");
ABSL_FLAG(double, progress_seconds, 2.0, "Seconds between progress lines (0: none).");
ABSL_FLAG(std::string, worker_prefix, "",
          "Worker ids are <prefix>/w<i> (the server's per-worker policy lag). Empty: "
          "<hostname>/<pid>.");
ABSL_FLAG(int, queue_capacity, 256,
          "Finished roll-outs buffered for upload; workers wait when it is full.");
ABSL_FLAG(absl::Duration, connect_timeout, absl::Seconds(60),
          "How long to keep trying to reach the server at start.");
ABSL_FLAG(absl::Duration, drain_timeout, absl::Seconds(15),
          "On stop: how long to keep uploading queued roll-outs before giving up on them.");
ABSL_FLAG(bool, evaluate, false,
          "Instead of running workers: evaluate the experiment's current policy's mean action "
          "in the environment (pendulum: does it swing up from hanging?) and exit.");
ABSL_FLAG(int, eval_episodes, 20, "--evaluate: noisy episodes.");
ABSL_FLAG(int, eval_steps, 200, "--evaluate: steps per episode (pendulum: 0.05 s each).");
ABSL_FLAG(uint64_t, eval_seed, 12345, "--evaluate: seed of the episodes.");
ABSL_FLAG(double, eval_radius, 0.3,
          "--evaluate, pendulum: within this many radians of upright counts as swung up.");

namespace reps {
namespace {

std::atomic<int> g_signal{0};

int Fail(const absl::Status& s, int code = 1) {
  std::fprintf(stderr, "reps-sim: %s\n", std::string(s.message()).c_str());
  return code;
}

// Blocks SIGINT/SIGTERM in every thread (call before any thread starts); a watcher thread
// takes them with sigtimedwait, so the first one requests a clean stop and a second one exits
// at once.
class SignalWatcher {
 public:
  SignalWatcher() {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set_, nullptr);
    signal(SIGPIPE, SIG_IGN);
    thread_ = std::thread([this] {
      const timespec tick{0, 200 * 1000 * 1000};
      while (!done_.load()) {
        const int sig = sigtimedwait(&set_, nullptr, &tick);
        if (sig <= 0) continue;
        if (g_signal.exchange(sig) != 0) {
          static const char kMsg[] = "reps-sim: second signal, exiting now\n";
          (void)!write(STDERR_FILENO, kMsg, sizeof(kMsg) - 1);
          _exit(130);
        }
      }
    });
  }
  ~SignalWatcher() {
    done_ = true;
    thread_.join();
  }

 private:
  sigset_t set_;
  std::atomic<bool> done_{false};
  std::thread thread_;
};

std::string DefaultPrefix() {
  char host[256] = {0};
  if (gethostname(host, sizeof(host) - 1) != 0 || host[0] == '\0') std::strcpy(host, "host");
  std::string h(host);
  if (h.size() > 60) h.resize(60);
  return absl::StrCat(h, "/", getpid());
}

absl::StatusOr<std::string> EnvironmentName(const std::string& experiment) {
  std::string env = absl::GetFlag(FLAGS_env);
  if (!env.empty()) return env;
  for (const std::string& name : EnvironmentNames()) {
    if (name == experiment) return name;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "--env is empty and the experiment name '", experiment, "' is not an environment; give "
      "--env=", absl::StrJoin(EnvironmentNames(), "|")));
}

constexpr double kMaxSeconds = 1e9;  // about 31 years

int Evaluate(LearnerClient& client, const std::string& experiment, const std::string& env) {
  EvaluationOptions o;
  o.environment = env;
  o.init = absl::GetFlag(FLAGS_init);
  o.episodes = absl::GetFlag(FLAGS_eval_episodes);
  o.steps = absl::GetFlag(FLAGS_eval_steps);
  o.seed = absl::GetFlag(FLAGS_eval_seed);
  o.upright_radius = absl::GetFlag(FLAGS_eval_radius);
  if (absl::Status s = o.Validate(); !s.ok()) {  // named as flags, before asking the server
    const std::string message(s.message());
    const std::pair<std::string, std::string> flags[] = {
        {"episodes", "eval_episodes"}, {"steps", "eval_steps"}, {"upright_radius", "eval_radius"}};
    for (const auto& [field, flag] : flags) {
      if (absl::StartsWith(message, field + " =")) {
        return Fail(absl::InvalidArgumentError(
                        absl::StrCat("--", flag, message.substr(field.size()))),
                    2);
      }
    }
    return Fail(s, 2);
  }
  // No worker id: an evaluation submits nothing, so it stays out of the status's worker list.
  PolicyCache cache(&client, {experiment, "", -1, -1});
  CallOptions call;
  call.max_attempts = 0;
  call.total_timeout = absl::GetFlag(FLAGS_connect_timeout);
  absl::StatusOr<bool> got = cache.Refresh(call);
  if (!got.ok()) return Fail(got.status());
  std::shared_ptr<const CachedPolicy> p = cache.current();
  absl::StatusOr<EvaluationResult> r = EvaluateMeanPolicy(p->policy, o);
  if (!r.ok()) return Fail(r.status());
  std::printf("evaluation of '%s' policy version %lld (iteration %lld%s), mean action:\n",
              experiment.c_str(), static_cast<long long>(p->version),
              static_cast<long long>(p->iteration), p->exploratory ? ", exploratory" : "");
  std::printf("  mean reward per step over %d noisy episodes of %d steps: %.3f\n", r->episodes,
              r->steps, r->mean_reward_per_step);
  if (r->is_pendulum) {
    const double seconds = r->steps * 0.05;
    std::printf("  noise-free, from hanging at rest, after %.1f s: %.3f rad from upright", seconds,
                r->final_angle_from_upright);
    if (r->first_upright_seconds >= 0) {
      std::printf(" (first within %.2f rad after %.2f s)\n", o.upright_radius,
                  r->first_upright_seconds);
    } else {
      std::printf(" (never within %.2f rad)\n", o.upright_radius);
    }
    // The noisy episodes start from --init (hanging when it is empty), the noise-free run always
    // from hanging; before, this line said "from hanging" whatever --init was.
    const std::string starts =
        o.init.empty() || o.init == "down" ? "from hanging" : absl::StrCat("from --init=", o.init);
    std::printf("  noisy episodes %s ending within %.2f rad of upright: %d of %d\n",
                starts.c_str(), o.upright_radius, r->noisy_swing_ups, r->episodes);
    std::printf("  swing-up: %s\n",
                r->swings_up ? "YES - the mean policy swings the pendulum up and holds it"
                             : "NO - the mean policy does not end upright");
  }
  std::fflush(stdout);
  return 0;
}

int Run() {
  absl::StatusOr<LearnerClientOptions> co = ClientOptionsFromFlags();
  if (!co.ok()) return Fail(co.status(), 2);
  const std::string experiment = absl::GetFlag(FLAGS_experiment);
  absl::StatusOr<std::string> env = EnvironmentName(experiment);
  if (!env.ok()) return Fail(env.status(), 2);

  SimWorkerOptions wo;
  wo.environment = *env;
  wo.init = absl::GetFlag(FLAGS_init);
  wo.workers = absl::GetFlag(FLAGS_workers);
  wo.rate_hz = absl::GetFlag(FLAGS_rate_hz);
  const std::string pace = absl::GetFlag(FLAGS_pace);
  if (pace == "learner") {
    wo.pace = SimWorkerOptions::Pace::kLearner;
  } else if (pace == "free") {
    wo.pace = SimWorkerOptions::Pace::kFree;
  } else {
    return Fail(absl::InvalidArgumentError(
                    absl::StrCat("--pace '", pace, "' is not valid; valid: learner, free")),
                2);
  }
  wo.seed = absl::GetFlag(FLAGS_seed);
  if (wo.seed == 0) wo.seed = FreshSeed();
  wo.max_rollouts = absl::GetFlag(FLAGS_max_rollouts);
  wo.worker_prefix = absl::GetFlag(FLAGS_worker_prefix);
  if (wo.worker_prefix.empty()) wo.worker_prefix = DefaultPrefix();
  if (absl::Status s = wo.Validate(); !s.ok()) return Fail(s, 2);
  const int64_t until_iteration = absl::GetFlag(FLAGS_until_iteration);
  const double max_seconds = absl::GetFlag(FLAGS_max_seconds);
  const double progress_seconds = absl::GetFlag(FLAGS_progress_seconds);
  if (until_iteration < 0) {
    return Fail(absl::InvalidArgumentError(
                    absl::StrCat("--until_iteration is ", until_iteration, "; must be >= 0")),
                2);
  }
  wo.until_iteration = until_iteration;  // workers stop on the target policy itself
  // Seconds become steady-clock durations: beyond about 9e9 s that overflows (before, inf or
  // 1e300 stopped at once, and --progress_seconds=inf printed a line every 50 ms).
  for (const auto& [flag, v] : {std::pair<const char*, double>{"max_seconds", max_seconds},
                                {"progress_seconds", progress_seconds}}) {
    if (!(v >= 0 && v <= kMaxSeconds)) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("--", flag, " is ", v, "; must be 0..",
                                                          kMaxSeconds, " (0: none)")),
                  2);
    }
  }
  for (const auto& [flag, d] : {std::pair<const char*, absl::Duration>{
                                    "connect_timeout", absl::GetFlag(FLAGS_connect_timeout)},
                                {"drain_timeout", absl::GetFlag(FLAGS_drain_timeout)}}) {
    if (d < absl::ZeroDuration()) {
      return Fail(absl::InvalidArgumentError(
                      absl::StrCat("--", flag, " is ", absl::FormatDuration(d), "; must be >= 0")),
                  2);
    }
  }

  SignalWatcher signals;  // before the channel's threads exist
  absl::StatusOr<std::unique_ptr<LearnerClient>> client = LearnerClient::Connect(*co);
  if (!client.ok()) return Fail(client.status(), 2);
  if (absl::GetFlag(FLAGS_evaluate)) return Evaluate(**client, experiment, *env);

  CallOptions patient;
  patient.max_attempts = 0;
  patient.total_timeout = absl::GetFlag(FLAGS_connect_timeout);
  // One attempt first, so that a learner that is not up (or a TLS mismatch) is said at once,
  // not after --connect_timeout of silence.
  // It counts in --connect_timeout, and waits no longer than it.
  const absl::Time connect_start = absl::Now();
  CallOptions once;
  once.max_attempts = 1;
  once.timeout = std::min(co->rpc_timeout, patient.total_timeout);
  absl::StatusOr<v1::GetExperimentResponse> config = (*client)->GetExperiment(experiment, once);
  if (!config.ok() && IsRetryable(config.status().code())) {
    std::printf("reps-sim: waiting for the learner, up to --connect_timeout=%s: %s\n",
                absl::FormatDuration(patient.total_timeout).c_str(),
                std::string(config.status().message()).c_str());
    std::fflush(stdout);
    patient.total_timeout -= absl::Now() - connect_start;
    if (patient.total_timeout > absl::ZeroDuration()) {
      config = (*client)->GetExperiment(experiment, patient);
    }
  }
  if (!config.ok()) return Fail(config.status());

  RolloutUploaderOptions uo;
  uo.experiment = experiment;
  uo.queue_capacity = absl::GetFlag(FLAGS_queue_capacity);
  if (absl::Status s = uo.Validate(); !s.ok()) return Fail(s, 2);
  RolloutUploader uploader(client->get(), uo);
  Canceller cancel;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool =
      SimWorkerPool::Start(client->get(), &uploader, config->config(), wo, &cancel);
  if (!pool.ok()) return Fail(pool.status(), 2);
  std::printf("reps-sim: %d %s worker%s on experiment '%s' at %s (%s, pace %s, seed %llu, run "
              "%s)\n",
              wo.workers, wo.environment.c_str(), wo.workers == 1 ? "" : "s", experiment.c_str(),
              co->address.c_str(),
              wo.rate_hz > 0 ? absl::StrFormat("%g Hz", wo.rate_hz).c_str() : "as fast as possible",
              pace.c_str(), static_cast<unsigned long long>(wo.seed), (*pool)->run_tag().c_str());
  std::fflush(stdout);

  // Elapsed times on the steady clock (a wall-clock step must not stop or extend a run).
  using Steady = std::chrono::steady_clock;
  const auto seconds = [](double s) {
    return std::chrono::duration_cast<Steady::duration>(std::chrono::duration<double>(s));
  };
  const Steady::time_point start = Steady::now();
  const auto since = [&](Steady::time_point t) {
    return std::chrono::duration<double>(Steady::now() - t).count();
  };
  Steady::time_point next_progress = start + seconds(progress_seconds);
  Steady::time_point next_status = start;
  int64_t iteration = -1;
  // The progress lines say "unreachable" while it lasts, so no reminders.
  ReachabilityNotes outage(co->address, absl::InfiniteDuration());
  std::string server_state;
  absl::Time answered_again = absl::InfinitePast();  // the server's last "answers again"
  const absl::Duration stale_after = std::max(absl::Seconds(30), 3 * co->rpc_timeout);
  std::string stop_reason;
  while (stop_reason.empty()) {
    absl::SleepFor(absl::Milliseconds(50));
    const Steady::time_point now = Steady::now();
    if (const int sig = g_signal.load(); sig != 0) {
      stop_reason = sig == SIGINT ? "SIGINT" : "SIGTERM";
      break;
    }
    if (!(*pool)->status().ok()) {
      stop_reason = "error";
      break;
    }
    if ((*pool)->until_iteration_reached()) {
      // No break: the progress line below is printed once more with the final counts, as when
      // the status poll sees the target.
      stop_reason = absl::StrCat("--until_iteration=", until_iteration, " reached");
    } else if ((*pool)->done()) {
      stop_reason = absl::StrCat("--max_rollouts=", wo.max_rollouts, " reached");
      break;
    }
    if (stop_reason.empty() && max_seconds > 0 && now - start >= seconds(max_seconds)) {
      stop_reason = absl::StrCat("--max_seconds=", max_seconds, " reached");
      break;
    }
    // Also once more at the stop by --until_iteration, so the last progress line has the
    // server's iteration.
    if ((until_iteration > 0 || progress_seconds > 0) &&
        (now >= next_status || !stop_reason.empty())) {
      next_status = now + seconds(1);
      v1::GetStatusRequest req;
      req.set_experiment(experiment);
      CallOptions once;
      once.max_attempts = 1;
      once.timeout = absl::Seconds(5);
      once.cancel = &cancel;
      absl::StatusOr<v1::GetStatusResponse> st = (*client)->GetStatus(req, once);
      if (st.ok() && st->experiments_size() == 1) {
        iteration = st->experiments(0).iteration();
        server_state = st->experiments(0).state();
        if (auto n = outage.Answered(absl::Now())) {
          std::printf("reps-sim: %s\n", n->text.c_str());
          answered_again = absl::Now();
        }
        if (until_iteration > 0 && iteration >= until_iteration) {
          stop_reason = absl::StrCat("--until_iteration=", until_iteration, " reached");
        }
      } else if (!st.ok() && IsRetryable(st.status().code())) {
        if (auto n = outage.Failed(st.status(), absl::Now())) {
          std::printf("reps-sim: %s; workers keep their policy and finished roll-outs stay queued "
                      "for upload\n",
                      n->text.c_str());
        }
      } else if (!st.ok()) {
        server_state = absl::StrCat("status error: ", st.status().message());
      }
    }
    if (progress_seconds > 0 && (now >= next_progress || !stop_reason.empty())) {
      next_progress = now + seconds(progress_seconds);
      const SimWorkerProgress p = (*pool)->TakeProgress();
      const RolloutUploaderStats u = uploader.stats();
      std::string line = absl::StrFormat(
          "[%6.1fs] roll-outs %lld run, %lld sent (%lld queued) | policy v%lld",
          since(start), static_cast<long long>(p.rollouts),
          static_cast<long long>(u.accepted + u.duplicates),
          static_cast<long long>(u.queued + u.in_flight), static_cast<long long>(p.max_version));
      if (p.min_version != p.max_version) {
        absl::StrAppend(&line, " (workers v", p.min_version, "-v", p.max_version, ")");
      }
      if (iteration >= 0) absl::StrAppend(&line, " | iteration ", iteration);
      if (p.window_steps > 0) {
        absl::StrAppend(&line, absl::StrFormat(" | mean reward/step %.2f over %lld roll-outs",
                                               p.window_reward / p.window_steps,
                                               static_cast<long long>(p.window_rollouts)));
      }
      if (!outage.reachable()) {
        absl::StrAppend(&line, " | server unreachable, retrying");
      } else {
        if (p.waiting == wo.workers && wo.pace == SimWorkerOptions::Pace::kLearner) {
          // demand_until is -1 while the server cannot say (before, printed as "wants -1").
          absl::StrAppend(&line, " | waiting for the learner (wants ",
                          p.demand_until >= 0 ? absl::StrCat(p.demand_until) : std::string("?"),
                          " more, ", p.demand_here, " here; newest v", p.demand_latest, ")");
        }
        if (!server_state.empty()) absl::StrAppend(&line, " | server: ", server_state);
        if (u.retrying) absl::StrAppend(&line, " | upload retrying");
        // The server answers again: a worker's "cannot reach" from a call that began while it was
        // away is stale (it used to end the first line after the server was back). Calls end
        // within their attempts' deadlines, so after stale_after such warnings are news again.
        const bool stale = p.last_warning_unreachable && absl::Now() - answered_again < stale_after;
        if (!p.last_warning.empty() && !u.retrying && !stale) {
          absl::StrAppend(&line, " | ", p.last_warning.substr(0, 160));
        }
      }
      std::printf("%s\n", line.c_str());
      std::fflush(stdout);
    }
  }

  // Stop: workers end their roll-outs and queue them; then the queue drains; then the client.
  (*pool)->RequestStop();
  cancel.Cancel();
  if (!(*pool)->Join(absl::Seconds(60))) {
    std::fprintf(stderr, "reps-sim: workers did not stop within 60 s\n");
  }
  const SimWorkerProgress p = (*pool)->TakeProgress();
  // What the uploader gave up on, and what never reached it (finished while the queue was full).
  const int64_t unsent = uploader.Close(absl::GetFlag(FLAGS_drain_timeout)) + p.not_queued;
  const RolloutUploaderStats u = uploader.stats();
  (*client)->Shutdown();
  std::printf("reps-sim: stopped (%s) after %.1f s: %lld roll-outs (%lld steps) run, %lld "
              "acknowledged (%lld were resubmits the server already had), %lld refused, %lld "
              "unsent; last policy v%lld\n",
              stop_reason.c_str(), since(start),
              static_cast<long long>(p.rollouts), static_cast<long long>(p.steps),
              static_cast<long long>(u.accepted + u.duplicates),
              static_cast<long long>(u.duplicates), static_cast<long long>(u.refused),
              static_cast<long long>(unsent), static_cast<long long>(p.max_version));
  std::fflush(stdout);
  if (!(*pool)->status().ok()) return Fail((*pool)->status());
  // Ctrl-C tells the calling shell script that the user interrupted (after the clean stop);
  // SIGTERM is a service manager's orderly stop and exits 0.
  const int exit_ok = g_signal.load() == SIGINT ? 130 : 0;
  if (u.refused > 0) {
    return Fail(absl::InternalError(absl::StrCat(u.refused, " roll-outs were refused by the "
                                                 "server; last error: ", u.last_error)));
  }
  if (unsent > 0) {
    return Fail(absl::UnavailableError(absl::StrCat(
                    unsent, " roll-outs could not be uploaded within --drain_timeout",
                    u.last_error.empty() ? "" : absl::StrCat(" (last error: ", u.last_error, ")"))),
                3);
  }
  return exit_ok;
}

}  // namespace
}  // namespace reps

int main(int argc, char** argv) {
  reps::LimitHelpToConnectionFlagsAnd("reps_sim_main.cc", "reps-sim");
  absl::SetProgramUsageMessage(
      "simulator roll-out workers for an NP-REPS learner (reps-server).\n"
      "  reps-sim --server=127.0.0.1:50051 --experiment=pendulum --workers=4 --rate_hz=0 "
      "--until_iteration=20\n"
      "  reps-sim --experiment=pendulum --evaluate      # does the current policy swing up?\n"
      "Exit status: 0 all roll-outs acknowledged (also after SIGTERM); 130 the same after "
      "SIGINT (Ctrl-C); 1 error; 2 a bad flag value; 3 some roll-outs could not be uploaded "
      "before the drain timeout. The flag parser itself exits 1 on an unknown or malformed flag "
      "and after --help.");
  reps::ParseFlagsOnly(argc, argv, "reps-sim", 2);
  return reps::Run();
}
