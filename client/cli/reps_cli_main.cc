// reps-cli: the operator's tool for a reps-server: experiments (list, create from a text-format
// config, delete), status, the current policy (as text or JSON, and its action at an
// observation), the learning curve (a table, and a PNG with --plot; `watch` follows it live
// through the WatchPolicy stream), and the stored roll-outs (a table, and the Fig. 8a phase
// plot).
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/commandlineflag.h"
#include "absl/flags/flag.h"
#include "absl/flags/reflection.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/cli/connection_flags.h"
#include "client/cli/text_table.h"
#include "client/plot/canvas.h"
#include "client/plot/line_plot.h"
#include "client/plot/phase_plot.h"
#include "client/rpc/convert.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/reachability_notes.h"
#include "google/protobuf/io/tokenizer.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/json_util.h"

ABSL_FLAG(std::string, experiment, "",
          "The experiment for status, policy, curve, watch and rollouts (status: empty lists every "
          "experiment).");
ABSL_FLAG(std::string, config, "",
          "experiments create: text-format reps.v1.ExperimentConfig file (e.g. "
          "deploy/experiments/pendulum.textproto).");
ABSL_FLAG(std::string, format, "text",
          "Output of status, policy get, policy act, rollouts list and curve: text | json "
          "(curve also: csv); watch: text | csv.");
ABSL_FLAG(std::string, observation, "",
          "policy act: the observation, comma-separated numbers (e.g. 3.14,0 for the pendulum "
          "hanging at rest), as many as the experiment's observation.dim.");
ABSL_FLAG(std::string, plot, "",
          "curve: also write a PNG of the mean training reward per step against the iteration "
          "(watch: redrawn after each update); rollouts phase-plot: the PNG to write "
          "(required).");
ABSL_FLAG(int64_t, until_iteration, 0,
          "watch: stop (exit 0) once this iteration's update is printed; 0: until Ctrl-C or "
          "SIGTERM.");
ABSL_FLAG(double, recheck_seconds, 10,
          "watch: also re-read the curve this often, so that an update that publishes no "
          "policy version (an infeasible dual) is shown within it; 0: only at new versions.");
ABSL_FLAG(int, newest, 20, "rollouts list / phase-plot: how many of the newest stored roll-outs "
          "(1 to 1000).");
ABSL_FLAG(int64_t, min_policy_version, 0,
          "rollouts list / phase-plot: only roll-outs of this policy version or newer (0: any).");
ABSL_FLAG(std::string, phase, "auto",
          "rollouts phase-plot: where angle, velocity and torque come from, three comma-separated "
          "sources, each a measurement name (e.g. theta), obs:I (observation dim I) or act:I "
          "(action dim I). auto: the measurements theta,theta_dot,torque where a roll-out has "
          "them (the robot bridge sends them), else obs:0,obs:1,act:0 where the observation is the "
          "pendulum's (2 dims, the first periodic); other layouts need the sources named. A "
          "line breaks wherever theta or a periodic observation dim (the experiment's "
          "observation.periodic_dims) jumps by more than pi, on either axis.");

namespace reps {
namespace {

constexpr char kUsage[] =
    "talk to an NP-REPS learner (reps-server).\n"
    "Commands:\n"
    "  experiments list                       every experiment and its main settings\n"
    "  experiments create --config=FILE       create from a text-format ExperimentConfig\n"
    "  experiments delete NAME                delete with all roll-outs, policies, metrics\n"
    "  status [--experiment=NAME]             iteration, window, last update, workers\n"
    "  policy get --experiment=NAME           the current policy (--format=text|json)\n"
    "  policy act --experiment=NAME --observation=x1,x2,...\n"
    "                                         mean and std of the action there\n"
    "  curve --experiment=NAME [--plot=F.png] the learning curve (--format=text|csv|json)\n"
    "  watch --experiment=NAME [--plot=F.png] [--until_iteration=N]\n"
    "                                         follow the learning: a line per update as it is\n"
    "                                         published (--format=text|csv), the plot redrawn;\n"
    "                                         rides out server restarts; Ctrl-C stops\n"
    "  rollouts list --experiment=NAME [--newest=20] [--min_policy_version=V]\n"
    "                                         the newest stored roll-outs: id, worker, policy\n"
    "                                         version, steps, return, measurements\n"
    "                                         (--format=text|json; json has the\n"
    "                                         observations too)\n"
    "  rollouts phase-plot --experiment=NAME --plot=F.png [--newest=20] [--phase=auto]\n"
    "                                         Fig. 8a: their (theta, theta_dot) trajectories\n"
    "                                         coloured by the applied torque\n"
    "Connection: --server=host:port (default 127.0.0.1:50051), --tls_ca, --token_file.\n"
    "Exit status: 0 success; 1 the server refused or could not be reached, or has nothing to "
    "show yet; 2 bad usage (a missing or invalid flag value, an unknown command). The flag "
    "parser itself exits 1 on an unknown or malformed flag and after --help.";

// `text` on one line: control characters escaped (\n, \t, \r, \xNN), everything else (UTF-8
// included) as it is. For the experiments table, where a description's newline split its row
// and a NUL cut it (before 2026-12-25).
std::string OneLine(const std::string& text) {
  std::string out;
  for (const char ch : text) {
    const unsigned char u = static_cast<unsigned char>(ch);
    if (ch == '\n') {
      out += "\\n";
    } else if (ch == '\t') {
      out += "\\t";
    } else if (ch == '\r') {
      out += "\\r";
    } else if (u < 0x20 || u == 0x7f) {
      out += absl::StrFormat("\\x%02x", u);
    } else {
      out += ch;
    }
  }
  return out;
}

int Usage(const std::string& message) {
  std::fprintf(stderr, "reps-cli: %s\nRun 'reps-cli --help' for the commands.\n",
               message.c_str());
  return 2;
}

// Errors of this program's own input start with the flag's name ("--observation ...") and exit
// 2; the server's answers (and an unreachable server) are prefixed with their code and exit 1.
int Fail(const absl::Status& s) {
  const std::string message(s.message());
  if (absl::StartsWith(message, "--")) {
    std::fprintf(stderr, "reps-cli: %s\n", message.c_str());
    return 2;
  }
  std::string hint;
  if (s.code() == absl::StatusCode::kUnauthenticated) {
    hint = " (give a token: --token_file=FILE, $REPS_TOKEN or --token)";
  } else if (s.code() == absl::StatusCode::kPermissionDenied) {
    hint = " (this command needs an admin token)";
  }
  std::fprintf(stderr, "reps-cli: %s: %s%s\n", absl::StatusCodeToString(s.code()).c_str(),
               message.c_str(), hint.c_str());
  return 1;
}

std::string Json(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.add_whitespace = true;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

// A Unix time in ms as UTC in `format` (absl::FormatTime's), "-" when unknown (<= 0).
std::string FormatTime(int64_t unix_ms, const char* format = "%Y-%m-%d %H:%M:%S UTC") {
  if (unix_ms <= 0) return "-";
  return absl::FormatTime(format, absl::FromUnixMillis(unix_ms), absl::UTCTimeZone());
}

std::string Vector(const std::vector<double>& v, const char* fmt = "%.6g") {
  std::vector<std::string> parts;
  for (double x : v) parts.push_back(absl::StrFormat(fmt, x));
  return absl::StrCat("[", absl::StrJoin(parts, ", "), "]");
}

absl::StatusOr<std::string> RequireExperiment(const char* command) {
  const std::string e = absl::GetFlag(FLAGS_experiment);
  if (e.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("--experiment is required for '", command,
                                                   "' (reps-cli experiments list shows them)"));
  }
  return e;
}

absl::StatusOr<std::string> Format(std::initializer_list<const char*> valid) {
  const std::string f = absl::GetFlag(FLAGS_format);
  for (const char* v : valid) {
    if (f == v) return f;
  }
  return absl::InvalidArgumentError(absl::StrCat("--format '", f, "' is not valid here; valid: ",
                                                 absl::StrJoin(valid, ", ")));
}

// An unwritable --plot path, a directory or a name without .png fails before anything is fetched
// or printed, as a usage error naming the flag (exit 2); empty: no plot, OK.
absl::Status CheckPlotFlag(const std::string& png) {
  if (png.empty()) return absl::OkStatus();
  if (absl::Status s = plot::CheckWritablePng(png); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--plot: ", s.message()));
  }
  return absl::OkStatus();
}

// The command-specific flags each command reads; any other one given is refused (before,
// "status --plot=s.png" or "policy get --newest=5" ran and ignored it).
struct CommandFlags {
  const char* command;
  std::vector<const char*> flags;
};
const std::vector<CommandFlags>& CommandFlagTable() {
  static const auto* table = new std::vector<CommandFlags>{
      {"experiments list", {"format"}},
      {"experiments create", {"config"}},
      {"experiments delete", {}},
      {"status", {"experiment", "format"}},
      {"policy get", {"experiment", "format"}},
      {"policy act", {"experiment", "observation", "format"}},
      {"curve", {"experiment", "format", "plot"}},
      {"watch", {"experiment", "format", "plot", "until_iteration", "recheck_seconds"}},
      {"rollouts list", {"experiment", "newest", "min_policy_version", "format"}},
      {"rollouts phase-plot", {"experiment", "newest", "min_policy_version", "phase", "plot"}},
  };
  return *table;
}

// InvalidArgument "--F is not an option of 'C' (it is of A, B)" for the first command-specific
// flag set on the command line that `command` does not read; OK otherwise (and for a command
// not in the table, which Dispatch refuses itself).
absl::Status CheckCommandFlags(const std::string& command) {
  const std::vector<CommandFlags>& table = CommandFlagTable();
  const auto own = std::find_if(table.begin(), table.end(), [&](const CommandFlags& c) {
    return command == c.command;
  });
  if (own == table.end()) return absl::OkStatus();
  std::set<std::string> all;
  for (const CommandFlags& c : table) all.insert(c.flags.begin(), c.flags.end());
  for (const std::string& flag : all) {
    if (std::find(own->flags.begin(), own->flags.end(), flag) != own->flags.end()) continue;
    const absl::CommandLineFlag* f = absl::FindCommandLineFlag(flag);
    // Set away from its default (this Abseil keeps IsSpecifiedOnCommandLine private); a flag
    // given with its default value changes nothing and passes.
    if (f == nullptr || f->CurrentValue() == f->DefaultValue()) continue;
    std::vector<std::string> users;
    for (const CommandFlags& c : table) {
      if (std::find(c.flags.begin(), c.flags.end(), flag) != c.flags.end()) {
        users.push_back(c.command);
      }
    }
    return absl::InvalidArgumentError(absl::StrCat("--", flag, " is not an option of '", command,
                                                   "' (it is of ", absl::StrJoin(users, ", "),
                                                   ")"));
  }
  return absl::OkStatus();
}

// --- experiments ---

class CollectErrors : public google::protobuf::io::ErrorCollector {
 public:
  explicit CollectErrors(std::string file) : file_(std::move(file)) {}
  void AddError(int line, int column, const std::string& message) override {
    absl::StrAppend(&errors_, errors_.empty() ? "" : "; ", file_, ":", line + 1, ":", column + 1,
                    ": ", message);
  }
  const std::string& errors() const { return errors_; }

 private:
  std::string file_;
  std::string errors_;
};

int ExperimentsList(LearnerClient& client) {
  absl::StatusOr<std::string> format = Format({"text", "json"});
  if (!format.ok()) return Fail(format.status());
  absl::StatusOr<v1::ListExperimentsResponse> r = client.ListExperiments();
  if (!r.ok()) return Fail(r.status());
  if (*format == "json") {
    std::printf("%s", Json(*r).c_str());
    return 0;
  }
  if (r->experiments_size() == 0) {
    std::printf("no experiments on %s (create one: reps-cli experiments create --config=FILE)\n",
                client.address().c_str());
    return 0;
  }
  std::printf("%-20s %4s %4s %16s %6s %6s %7s  %-23s %s\n", "name", "obs", "act",
              "features V/E/pi", "window", "update", "initial", "created", "description");
  for (const v1::GetExperimentResponse& e : r->experiments()) {
    const v1::ExperimentConfig& c = e.config();
    std::printf("%-20s %4u %4d %16s %6u %6u %7u  %-23s %s\n", c.name().c_str(),
                c.observation().dim(), c.action_bounds().low_size(),
                absl::StrCat(c.features().value(), "/", c.features().embedding(), "/",
                             c.features().policy())
                    .c_str(),
                c.window_rollouts(), c.rollouts_per_update(), c.initial_rollouts(),
                FormatTime(e.created_unix_ms()).c_str(),
                OneLine(c.description()).c_str());
  }
  return 0;
}

int ExperimentsCreate(LearnerClient& client) {
  const std::string path = absl::GetFlag(FLAGS_config);
  if (path.empty()) return Usage("experiments create needs --config=FILE (a .textproto)");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {  // it opens, and reads as an empty config
    return Usage(absl::StrCat("--config: '", path, "' is a directory, not a .textproto file"));
  }
  std::ifstream in(path);
  if (!in) return Fail(absl::InvalidArgumentError(absl::StrCat("--config: cannot open '", path, "'")));
  std::stringstream text;
  text << in.rdbuf();
  v1::ExperimentConfig config;
  google::protobuf::TextFormat::Parser parser;
  CollectErrors errors(path);
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text.str(), &config)) {
    return Fail(absl::InvalidArgumentError(
        absl::StrCat("--config: not a text-format reps.v1.ExperimentConfig: ", errors.errors())));
  }
  absl::StatusOr<v1::CreateExperimentResponse> r = client.CreateExperiment(config);
  if (!r.ok()) return Fail(r.status());
  // Named only where a learner map's frequencies are not the paper's iid ones.
  const v1::FeatureCounts& f = r->config().features();
  const bool halton_v = f.value_draw() == v1::FEATURE_DRAW_HALTON_PAIRED;
  const bool halton_e = f.embedding_draw() == v1::FEATURE_DRAW_HALTON_PAIRED;
  const std::string draws =
      !halton_v && !halton_e ? std::string()
      : absl::StrCat(", ", halton_v && halton_e ? "V's and the embedding's"
                           : halton_v           ? "V's"
                                                : "the embedding's",
                     " frequencies Halton-paired");
  std::printf("%s experiment '%s' (%u observation dims, %d action dims; features %u/%u/%u%s; "
              "first update after %u roll-outs, then every %u on the newest %u)\n",
              r->created() ? "created" : "unchanged: identical existing", r->config().name().c_str(),
              r->config().observation().dim(), r->config().action_bounds().low_size(),
              f.value(), f.embedding(), f.policy(), draws.c_str(), r->config().initial_rollouts(),
              r->config().rollouts_per_update(), r->config().window_rollouts());
  return 0;
}

int ExperimentsDelete(LearnerClient& client, const std::vector<std::string>& args) {
  if (args.size() != 4) return Usage("usage: reps-cli experiments delete NAME");
  absl::Status s = client.DeleteExperiment(args[3]);
  if (!s.ok()) return Fail(s);
  std::printf("deleted experiment '%s'\n", args[3].c_str());
  return 0;
}

// --- status ---

// An update that ended in an error: IterationMetrics.update_failed, or from a server older than
// that field (before 2026-12-25) its message's prefix, which those servers wrote for every failed
// update.
bool UpdateFailed(const v1::IterationMetrics& m) {
  return m.update_failed() || (!m.feasible() && absl::StartsWith(m.message(), "update failed: "));
}

void PrintUpdate(const v1::IterationMetrics& m) {
  const v1::PhaseSeconds& t = m.seconds();
  // An update that ended in an error computed no eta, KL, ESS or dual: "-" (before, zeros under
  // "no policy (infeasible)").
  const bool failed = UpdateFailed(m);
  std::printf("  last update: iteration %lld -> %s; window %u roll-outs (%llu transitions)\n",
              static_cast<long long>(m.iteration()),
              m.feasible() ? absl::StrCat("policy v", m.policy_version()).c_str()
              : failed     ? "no policy (the update failed)"
                           : "no policy (infeasible)",
              m.num_rollouts(), static_cast<unsigned long long>(m.num_transitions()));
  if (failed) {
    std::printf("    eta -, KL -, ESS -, dual dimension -, mean reward/step - (new roll-outs "
                "%.4g)\n",
                m.mean_reward_new());
  } else {
    std::printf("    eta %.4g, KL %.4g, ESS %.1f%s, dual dimension %d, mean reward/step %.4g "
                "(new roll-outs %.4g)\n",
                m.eta(), m.kl(), m.ess(),
                m.has_policy_kl() ? absl::StrFormat(", policy KL %.4g", m.policy_kl()).c_str()
                                  : "",
                m.dual_dimension(), m.mean_reward(), m.mean_reward_new());
  }
  // The service's total is what curve and watch show as "update s".
  std::printf("    update %.2f s in the service (the learner %.2f: hyper-parameters %.2f, embedding "
              "%.2f, dual %.2f, policy %.2f)\n",
              t.service_total(), t.total(), t.hyperparameters(), t.embedding(), t.dual(),
              t.policy());
  if (!m.message().empty()) std::printf("    note: %s\n", m.message().c_str());
}

int Status(LearnerClient& client) {
  absl::StatusOr<std::string> format = Format({"text", "json"});
  if (!format.ok()) return Fail(format.status());
  v1::GetStatusRequest req;
  req.set_experiment(absl::GetFlag(FLAGS_experiment));
  absl::StatusOr<v1::GetStatusResponse> r = client.GetStatus(req);
  if (!r.ok()) return Fail(r.status());
  if (*format == "json") {
    std::printf("%s", Json(*r).c_str());
    return 0;
  }
  std::printf("server %s (%s), up %.0f s\n", client.address().c_str(),
              r->server_version().c_str(), r->uptime_seconds());
  if (r->experiments_size() == 0) std::printf("no experiments\n");
  for (const v1::ExperimentStatus& e : r->experiments()) {
    std::printf("experiment '%s': iteration %lld, policy v%lld, %s\n", e.experiment().c_str(),
                static_cast<long long>(e.iteration()), static_cast<long long>(e.policy_version()),
                e.state().c_str());
    std::printf("  roll-outs: %lld stored; window %u (%llu transitions); %lld waiting; %lld more "
                "until the next update%s\n",
                static_cast<long long>(e.rollouts_total()), e.window_rollouts(),
                static_cast<unsigned long long>(e.window_transitions()),
                static_cast<long long>(e.rollouts_waiting()),
                static_cast<long long>(e.rollouts_until_update()),
                e.update_running() ? " (an update is running)" : "");
    if (e.has_last_update()) PrintUpdate(e.last_update());
    if (e.workers_size() > 0) {
      const int active = static_cast<int>(std::count_if(
          e.workers().begin(), e.workers().end(), [](const v1::WorkerStatus& w) {
            return w.active();
          }));
      // A worker not seen for the server's window (2 min) has stopped: its lag is not shown.
      std::printf("  workers: %d seen, %d active\n", e.workers_size(), active);
      std::printf("               %-28s %8s %5s %9s  %s\n", "id", "fetched", "lag", "roll-outs",
                  "last seen");
      // The server lists up to 1024 workers, the last seen first; every finished reps-sim run
      // leaves its own (host/pid/w<i>). The newest kTextWorkers are enough to read.
      constexpr int kTextWorkers = 16;
      int shown = 0;
      for (const v1::WorkerStatus& w : e.workers()) {
        if (++shown > kTextWorkers) {
          std::printf("               ... and %d more, last seen %s or earlier (--format=json "
                      "lists all)\n",
                      e.workers_size() - kTextWorkers, FormatTime(w.last_seen_unix_ms()).c_str());
          break;
        }
        std::printf("               %-28s %8s %5s %9lld  %s%s\n", w.worker_id().c_str(),
                    // 0: no fetch since the server started (fetches are not stored)
                    w.last_fetched_version() > 0
                        ? absl::StrCat("v", w.last_fetched_version()).c_str()
                        : "-",
                    w.active() ? absl::StrCat(w.policy_lag()).c_str() : "-",
                    static_cast<long long>(w.rollouts()),
                    FormatTime(w.last_seen_unix_ms()).c_str(), w.active() ? "" : " (gone)");
      }
    }
  }
  return 0;
}

// --- policy ---

absl::StatusOr<v1::GetPolicyResponse> FetchPolicy(LearnerClient& client,
                                                  const std::string& experiment) {
  v1::GetPolicyRequest req;
  req.set_experiment(experiment);
  // No worker_id: the CLI reads policies, it runs no roll-outs, so it stays out of the status's
  // worker list (before, "reps-cli" was listed there as a worker for good).
  req.set_regenerates_feature_maps(true);
  absl::StatusOr<v1::GetPolicyResponse> r = client.GetPolicy(req);
  if (r.ok() && !r->has_policy()) {
    return absl::InternalError(absl::StrCat("the server sent no policy for '", experiment, "'"));
  }
  return r;
}

int PolicyGet(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("policy get");
  if (!experiment.ok()) return Fail(experiment.status());
  absl::StatusOr<std::string> format = Format({"text", "json"});
  if (!format.ok()) return Fail(format.status());
  absl::StatusOr<v1::GetPolicyResponse> r = FetchPolicy(client, *experiment);
  if (!r.ok()) return Fail(r.status());
  const v1::Policy& p = r->policy();
  if (*format == "json") {
    std::printf("%s", Json(p).c_str());
    return 0;
  }
  absl::StatusOr<GaussianPolicy> policy = PolicyFromProto(p);
  if (!policy.ok()) return Fail(policy.status());
  std::printf("policy of '%s': version %lld, iteration %lld, %s, published %s\n",
              p.experiment().c_str(), static_cast<long long>(p.version()),
              static_cast<long long>(p.iteration()),
              p.exploratory() ? "exploratory (zero mean)" : "learned", FormatTime(p.created_unix_ms()).c_str());
  const v1::FeatureMapSpec& f = p.feature_map();
  std::vector<std::string> inputs;
  for (int d = 0; d < f.periodic_size(); ++d) {
    inputs.push_back(absl::StrFormat("x%d%s bw %.4g", d, f.periodic(d) ? " (periodic)" : "",
                                     d < f.bandwidths_size() ? f.bandwidths(d) : 0.0));
  }
  std::printf("  feature map: %u random Fourier features, seed %llu, fingerprint %016llx\n",
              f.num_features(), static_cast<unsigned long long>(f.seed()),
              static_cast<unsigned long long>(f.fingerprint()));
  std::printf("  inputs: %s\n", absl::StrJoin(inputs, "; ").c_str());
  std::vector<double> low(p.bounds().low().begin(), p.bounds().low().end());
  std::vector<double> high(p.bounds().high().begin(), p.bounds().high().end());
  std::printf("  actions: %u dims, low %s, high %s; noise variance %.4g (std %.4g)\n",
              p.action_dim(), Vector(low).c_str(), Vector(high).c_str(), p.noise_variance(),
              std::sqrt(p.noise_variance()));
  if (!p.exploratory()) {
    std::printf("  mean weights: %d values, |W| = %.4g, max |w| = %.4g; covariance factor: %d "
                "values\n",
                p.mean_weights_size(), policy->mean_weights().norm(),
                policy->mean_weights().cwiseAbs().maxCoeff(), p.covariance_factor_size());
  }
  return 0;
}

absl::StatusOr<Eigen::VectorXd> ParseObservation(const std::string& text) {
  if (text.empty()) {
    return absl::InvalidArgumentError("--observation is required for 'policy act' (e.g. 3.14,0)");
  }
  std::vector<double> values;
  for (absl::string_view part : absl::StrSplit(text, absl::ByAnyChar(", "), absl::SkipEmpty())) {
    double v;
    if (!absl::SimpleAtod(part, &v) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--observation: '", part, "' is not a finite number"));
    }
    values.push_back(v);
  }
  return Eigen::Map<Eigen::VectorXd>(values.data(), static_cast<Eigen::Index>(values.size()));
}

int PolicyAct(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("policy act");
  if (!experiment.ok()) return Fail(experiment.status());
  absl::StatusOr<std::string> format = Format({"text", "json"});
  if (!format.ok()) return Fail(format.status());
  absl::StatusOr<Eigen::VectorXd> s = ParseObservation(absl::GetFlag(FLAGS_observation));
  if (!s.ok()) return Fail(s.status());
  absl::StatusOr<v1::GetPolicyResponse> r = FetchPolicy(client, *experiment);
  if (!r.ok()) return Fail(r.status());
  absl::StatusOr<GaussianPolicy> policy = PolicyFromProto(r->policy());
  if (!policy.ok()) return Fail(policy.status());
  if (s->size() != policy->state_dim()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--observation has ", s->size(), " value", s->size() == 1 ? "" : "s",
        ", but experiment '", *experiment, "' observes ", policy->state_dim(),
        " (its observation.dim)")));
  }
  Eigen::VectorXd mean;
  double variance = 0;
  policy->Evaluate(*s, &mean, &variance);
  const Eigen::VectorXd clipped = policy->MeanAction(*s);
  std::vector<double> obs(s->data(), s->data() + s->size());
  std::vector<double> m(mean.data(), mean.data() + mean.size());
  std::vector<double> c(clipped.data(), clipped.data() + clipped.size());
  if (*format == "json") {
    std::printf("{\"experiment\": \"%s\", \"version\": %lld, \"observation\": %s, \"mean\": %s, "
                "\"mean_clipped\": %s, \"std\": %.17g}\n",
                experiment->c_str(), static_cast<long long>(r->version()),
                Vector(obs, "%.17g").c_str(), Vector(m, "%.17g").c_str(),
                Vector(c, "%.17g").c_str(), std::sqrt(variance));
    return 0;
  }
  std::printf("policy v%lld of '%s' at observation %s:\n", static_cast<long long>(r->version()),
              experiment->c_str(), Vector(obs).c_str());
  std::printf("  mean action %s (clipped to the bounds: %s), std %.6g per action dim\n",
              Vector(m).c_str(), Vector(c).c_str(), std::sqrt(variance));
  return 0;
}

// --- curve ---

constexpr char kCurveCsvHeader[] =
    "iteration,policy_version,feasible,window_rollouts,mean_reward_new,mean_return_new,eta,kl,"
    "ess,update_seconds,policy_kl,dual_dimension\n";

void PrintCurveCsvRow(const v1::IterationMetrics& m) {
  std::printf("%lld,%lld,%d,%u,%.10g,%.10g,%.10g,%.10g,%.10g,%.6g,%s,%d\n",
              static_cast<long long>(m.iteration()), static_cast<long long>(m.policy_version()),
              m.feasible() ? 1 : 0, m.num_rollouts(), m.mean_reward_new(), m.mean_return_new(),
              m.eta(), m.kl(), m.ess(), m.seconds().service_total(),
              m.has_policy_kl() ? absl::StrFormat("%.10g", m.policy_kl()).c_str() : "",
              m.dual_dimension());
}

// The text table's header and rows; `prefix` is printed first on each (watch: the time).
void PrintCurveTextHeader(const char* prefix = "") {
  std::printf("%s%5s %7s %14s %12s %10s %8s %9s %9s %8s %9s  %s\n", prefix, "iter", "policy",
              "reward/step", "return", "eta", "KL", "policy KL", "ESS", "dual dim", "update s",
              "note");
}

void PrintCurveTextRow(const v1::IterationMetrics& m, const std::string& prefix = "") {
  const bool failed = UpdateFailed(m);  // no eta, KL, ESS or dual: "-", not zeros
  std::printf("%s%5lld %7s %s %s %10s %8s %9s %9s %8s %9.2f  %s\n",
              prefix.c_str(), static_cast<long long>(m.iteration()),
              m.feasible() ? absl::StrCat("v", m.policy_version()).c_str() : "-",
              TableNumber(m.mean_reward_new(), 14, 4).c_str(),
              TableNumber(m.mean_return_new(), 12, 2).c_str(),
              failed ? "-" : absl::StrFormat("%.4g", m.eta()).c_str(),
              failed ? "-" : absl::StrFormat("%.4f", m.kl()).c_str(),
              m.has_policy_kl() ? absl::StrFormat("%.4f", m.policy_kl()).c_str() : "-",
              failed ? "-" : absl::StrFormat("%.1f", m.ess()).c_str(),
              failed ? "-" : absl::StrCat(m.dual_dimension()).c_str(), m.seconds().service_total(),
              m.feasible() ? m.message().c_str()
                           : absl::StrCat("no policy: ", m.message()).c_str());
}

// The learning curve's PNG: the mean training reward per step against the iteration.
absl::Status WriteCurvePlot(const v1::ExperimentStatus& e, const std::string& png) {
  if (e.curve_size() == 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("experiment '", e.experiment(), "' has no iterations yet: no curve to plot"));
  }
  plot::Series s;
  s.label = "mean training reward per step";
  for (const v1::IterationMetrics& m : e.curve()) {
    s.x.push_back(static_cast<double>(m.iteration()));
    s.y.push_back(m.mean_reward_new());
  }
  plot::LinePlotOptions o;
  o.title = absl::StrCat(e.experiment(), ": learning curve (", e.curve_size(), " iterations)");
  o.x.label = "iteration";
  o.x.integer_ticks = true;
  o.y.label = "mean reward per step (new roll-outs)";
  plot::LinePlot lp(o);
  if (absl::Status st = lp.AddSeries(std::move(s)); !st.ok()) return st;
  return lp.WritePng(png);
}

// GetStatus of one experiment with its curve.
absl::StatusOr<v1::ExperimentStatus> FetchCurve(LearnerClient& client,
                                                const std::string& experiment,
                                                const CallOptions& call = {}) {
  v1::GetStatusRequest req;
  req.set_experiment(experiment);
  req.set_include_curve(true);
  absl::StatusOr<v1::GetStatusResponse> r = client.GetStatus(req, call);
  if (!r.ok()) return r.status();
  if (r->experiments_size() != 1) {
    return absl::InternalError("the server answered GetStatus without the experiment");
  }
  return r->experiments(0);
}

int Curve(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("curve");
  if (!experiment.ok()) return Fail(experiment.status());
  absl::StatusOr<std::string> format = Format({"text", "csv", "json"});
  if (!format.ok()) return Fail(format.status());
  const std::string png = absl::GetFlag(FLAGS_plot);
  if (absl::Status s = CheckPlotFlag(png); !s.ok()) return Fail(s);
  absl::StatusOr<v1::ExperimentStatus> status = FetchCurve(client, *experiment);
  if (!status.ok()) return Fail(status.status());
  const v1::ExperimentStatus& e = *status;
  if (*format == "json") {
    // The whole status with its curve: a curve-only message printed iteration 0, state "" and
    // the other unset fields as if they were the experiment's.
    std::printf("%s", Json(e).c_str());
  } else if (*format == "csv") {
    std::printf("%s", kCurveCsvHeader);
    for (const v1::IterationMetrics& m : e.curve()) PrintCurveCsvRow(m);
  } else {
    std::printf("learning curve of '%s' (%d iterations; reward = mean training reward per step "
                "of the roll-outs that arrived since the previous update)\n",
                e.experiment().c_str(), e.curve_size());
    PrintCurveTextHeader();
    for (const v1::IterationMetrics& m : e.curve()) PrintCurveTextRow(m);
  }
  if (!png.empty()) {
    if (absl::Status st = WriteCurvePlot(e, png); !st.ok()) return Fail(st);
    std::fprintf(*format == "text" ? stdout : stderr, "wrote %s\n", png.c_str());
  }
  return 0;
}

// --- watch ---

// SIGINT and SIGTERM stop a watch: they are blocked in every thread (before the channel starts
// gRPC's) and taken by one thread with sigwait, which cancels the watch's calls; a second one
// exits at once. SIGUSR1 ends that thread once the watch has finished.
sigset_t StopSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGUSR1);
  return set;
}

int Watch(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("watch");
  if (!experiment.ok()) return Fail(experiment.status());
  absl::StatusOr<std::string> format = Format({"text", "csv"});
  if (!format.ok()) return Fail(format.status());
  const int64_t until = absl::GetFlag(FLAGS_until_iteration);
  if (until < 0) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--until_iteration is ", until, "; expected 0 (until stopped) or an iteration >= 1")));
  }
  const double recheck = absl::GetFlag(FLAGS_recheck_seconds);
  if (!(recheck >= 0) || !std::isfinite(recheck)) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--recheck_seconds is ", recheck, "; expected a number of seconds >= 0 (0: never)")));
  }
  const std::string png = absl::GetFlag(FLAGS_plot);
  // Redrawn for hours: a path that cannot be written fails now.
  if (absl::Status s = CheckPlotFlag(png); !s.ok()) return Fail(s);
  const bool text = *format == "text";
  // Progress and notes go to stderr with --format=csv, so stdout stays a CSV file.
  FILE* notes = text ? stdout : stderr;

  Canceller cancel;
  std::atomic<int> stopped_by{0};
  std::atomic<bool> finished{false};
  const sigset_t signals = StopSignals();
  std::thread signal_thread([&] {
    for (;;) {
      int sig = 0;
      if (sigwait(&signals, &sig) != 0) return;
      if (sig == SIGUSR1) {
        if (finished) return;
        continue;  // not ours
      }
      if (stopped_by != 0) _exit(130);  // a second Ctrl-C: the user means it
      stopped_by = sig;
      cancel.Cancel();
    }
  });
  int64_t printed = 0;  // the newest iteration printed
  // Ends the signal thread; exit 0 when a signal stopped the watch (whatever the calls then
  // answered), else `s`'s.
  const auto finish = [&](const absl::Status& s) {
    finished = true;
    pthread_kill(signal_thread.native_handle(), SIGUSR1);
    signal_thread.join();
    if (stopped_by != 0) {
      std::fprintf(notes, "stopped (%s) after iteration %lld\n",
                   stopped_by == SIGINT ? "interrupt" : "terminate",
                   static_cast<long long>(printed));
      return 0;
    }
    return s.ok() ? 0 : Fail(s);
  };
  CallOptions cancellable;
  cancellable.cancel = &cancel;

  absl::StatusOr<v1::ExperimentStatus> start = FetchCurve(client, *experiment, cancellable);
  if (!start.ok()) return finish(start.status());
  bool done = false;
  // Prints the curve's iterations after `printed`, redraws the plot, and notes whether
  // --until_iteration is reached.
  const auto show = [&](const v1::ExperimentStatus& e, bool only_newest) {
    if (e.curve_size() > 0 && e.curve(e.curve_size() - 1).iteration() < printed) {
      std::fprintf(notes, "the server's curve now ends at iteration %lld, before the %lld "
                          "printed (its store was replaced?): following it from there\n",
                   static_cast<long long>(e.curve(e.curve_size() - 1).iteration()),
                   static_cast<long long>(printed));
      printed = 0;
      only_newest = true;
    }
    bool any = false;
    for (int i = 0; i < e.curve_size(); ++i) {
      const v1::IterationMetrics& m = e.curve(i);
      if (m.iteration() <= printed || (only_newest && i + 1 < e.curve_size())) continue;
      if (text) {
        PrintCurveTextRow(m, absl::StrFormat("%8s ", FormatTime(m.finished_unix_ms(), "%H:%M:%S")));
      } else {
        PrintCurveCsvRow(m);
      }
      printed = m.iteration();
      any = true;
    }
    std::fflush(stdout);
    if (any && !png.empty()) {
      if (absl::Status st = WriteCurvePlot(e, png); !st.ok()) {
        std::fprintf(stderr, "reps-cli: --plot: %s\n", std::string(st.message()).c_str());
      }
    }
    if (until > 0 && printed >= until) done = true;
  };
  std::fprintf(notes, "watching '%s' on %s: iteration %lld, policy v%lld, %s; a line per update%s\n",
               experiment->c_str(), client.address().c_str(),
               static_cast<long long>(start->iteration()),
               static_cast<long long>(start->policy_version()), start->state().c_str(),
               until > 0 ? absl::StrCat(" until iteration ", until).c_str()
                         : " (Ctrl-C stops)");
  if (text) {
    PrintCurveTextHeader("UTC time ");
  } else {
    std::printf("%s", kCurveCsvHeader);
  }
  show(*start, /*only_newest=*/true);
  if (done) return finish(absl::OkStatus());

  // While the server is away, one note when it goes, one a minute while it stays away and one
  // when it is back, not one per failed attempt.
  ReachabilityNotes outage(client.address());
  const auto note = [&](const std::optional<ReachabilityNotes::Note>& n) {
    if (!n) return;
    std::fprintf(stderr, "reps-cli: %s%s\n", n->text.c_str(),
                 n->kind == ReachabilityNotes::Kind::kLost
                     ? "; the watch retries until it answers (Ctrl-C stops)"
                     : "");
  };
  // Reads the curve and prints what is new; false when the watch should end (cancelled, or
  // --until_iteration reached).
  const auto update = [&] {
    absl::StatusOr<v1::ExperimentStatus> e = FetchCurve(client, *experiment, cancellable);
    if (!e.ok()) {
      if (e.status().code() == absl::StatusCode::kCancelled) return false;
      if (IsRetryable(e.status().code())) {
        note(outage.Failed(e.status(), absl::Now()));
      } else {
        std::fprintf(stderr, "reps-cli: %s (tried again later)\n",
                     std::string(e.status().message()).c_str());
      }
      return true;
    }
    note(outage.Answered(absl::Now()));
    show(*e, /*only_newest=*/false);
    return !done;
  };
  int64_t newest = start->policy_version();
  CallOptions call = cancellable;
  call.max_attempts = 0;  // ride out server restarts until stopped
  // An update that publishes no version (an infeasible dual) is seen by re-reading the curve
  // every --recheck_seconds: each watch call lasts that long, then the next resumes after the
  // newest version.
  if (recheck > 0) call.total_timeout = absl::Seconds(recheck);
  for (;;) {
    v1::WatchPolicyRequest req;
    req.set_experiment(*experiment);
    req.set_if_newer_than(newest);
    req.set_regenerates_feature_maps(true);  // versions only: no frequency matrices
    // OK only when `update` ended the watch.
    const absl::Status watched = client.WatchPolicy(
        req,
        [&](const v1::GetPolicyResponse& r) {
          newest = r.version();
          return update();
        },
        call,
        [&](const absl::Status& error, absl::Duration) {
          note(outage.Failed(error, absl::Now()));
        });
    const bool timed_out = watched.code() == absl::StatusCode::kDeadlineExceeded ||
                           watched.code() == absl::StatusCode::kUnavailable;
    if (stopped_by != 0 || recheck <= 0 || !timed_out) return finish(watched);
    if (!update()) return finish(absl::OkStatus());  // the recheck
  }
}

// --- rollouts ---

absl::StatusOr<v1::ListRolloutsResponse> FetchRollouts(LearnerClient& client,
                                                       const std::string& experiment,
                                                       bool omit_observations) {
  const int newest = absl::GetFlag(FLAGS_newest);
  if (newest < 1 || newest > 1000) {
    return absl::InvalidArgumentError(
        absl::StrCat("--newest is ", newest, "; expected 1 to 1000 roll-outs"));
  }
  const int64_t min_version = absl::GetFlag(FLAGS_min_policy_version);
  if (min_version < 0) {
    return absl::InvalidArgumentError(absl::StrCat("--min_policy_version is ", min_version,
                                                   "; expected 0 (any) or a version >= 1"));
  }
  v1::ListRolloutsRequest req;
  req.set_experiment(experiment);
  req.set_newest(static_cast<uint32_t>(newest));
  req.set_min_policy_version(min_version);
  req.set_omit_observations(omit_observations);
  return client.ListRollouts(req);
}

int RolloutsList(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("rollouts list");
  if (!experiment.ok()) return Fail(experiment.status());
  absl::StatusOr<std::string> format = Format({"text", "json"});
  if (!format.ok()) return Fail(format.status());
  // JSON is for programs: the roll-outs whole, observations included (before, they were
  // omitted and printed as "observations": [], which read as empty roll-outs).
  absl::StatusOr<v1::ListRolloutsResponse> r =
      FetchRollouts(client, *experiment, /*omit_observations=*/*format != "json");
  if (!r.ok()) return Fail(r.status());
  if (*format == "json") {
    std::printf("%s", Json(*r).c_str());
    return 0;
  }
  std::printf("%d of the %lld roll-outs of '%s' (newest last; observations not shown)%s\n",
              r->rollouts_size(), static_cast<long long>(r->rollouts_total()),
              experiment->c_str(),
              r->truncated() ? "; fewer than --newest: the rest did not fit the message limit"
                             : "");
  int id_width = 2, worker_width = 6;
  for (const v1::Rollout& ro : r->rollouts()) {
    id_width = std::max(id_width, static_cast<int>(ro.id().size()));
    worker_width = std::max(worker_width, static_cast<int>(ro.worker_id().size()));
  }
  std::printf("%7s  %-*s %-*s %7s %6s %11s  %-23s  %s\n", "seq", id_width, "id", worker_width,
              "worker", "policy", "steps", "return", "finished (UTC)", "measurements");
  for (int i = 0; i < r->rollouts_size(); ++i) {
    const v1::Rollout& ro = r->rollouts(i);
    double total = 0.0;
    for (double x : ro.rewards()) total += x;
    // The worker's finish time (a robot's buffered roll-outs arrive later); "-" if not sent.
    std::printf("%7lld  %-*s %-*s %7s %6d %11.3f  %-23s  %s\n",
                static_cast<long long>(r->seqs(i)), id_width, ro.id().c_str(), worker_width,
                ro.worker_id().c_str(), absl::StrCat("v", ro.policy_version()).c_str(),
                ro.rewards_size(), total,
                FormatTime(ro.finished_unix_ms(), "%Y-%m-%d %H:%M:%E3S").c_str(),
                ro.measurement_names().empty()
                    ? "-"
                    : absl::StrJoin(ro.measurement_names(), ",").c_str());
  }
  return 0;
}

// Appends `s` to `seen` unless it is there: the distinct values in order of first use.
void AppendOnce(std::vector<std::string>& seen, const std::string& s) {
  if (std::find(seen.begin(), seen.end(), s) == seen.end()) seen.push_back(s);
}

// One of --phase's sources: a measurement name, obs:I or act:I.
struct PhaseSource {
  enum Kind { kMeasurement, kObservation, kAction } kind = kMeasurement;
  std::string name;
  int index = 0;
  std::string text;
};

absl::StatusOr<std::vector<PhaseSource>> ParsePhase(const std::string& spec) {
  const std::vector<std::string> parts = absl::StrSplit(spec, ',');
  if (parts.size() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--phase is '", spec, "'; expected auto or three comma-separated sources (angle, "
        "velocity, torque), e.g. theta,theta_dot,torque or obs:0,obs:1,act:0"));
  }
  std::vector<PhaseSource> out;
  for (const std::string& p : parts) {
    PhaseSource s;
    s.text = p;
    absl::string_view rest = p;
    if (absl::ConsumePrefix(&rest, "obs:") || absl::ConsumePrefix(&rest, "act:")) {
      s.kind = absl::StartsWith(p, "obs:") ? PhaseSource::kObservation : PhaseSource::kAction;
      if (!absl::SimpleAtoi(rest, &s.index) || s.index < 0) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--phase source '", p, "' needs a dimension index >= 0 after the colon"));
      }
    } else if (p.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--phase '", spec, "' has an empty source"));
    } else {
      s.name = p;
    }
    out.push_back(std::move(s));
  }
  return out;
}

// Column of the named measurement in `r`, or -1.
int MeasurementColumn(const v1::Rollout& r, absl::string_view name) {
  for (int j = 0; j < r.measurement_names_size(); ++j) {
    if (r.measurement_names(j) == name) return j;
  }
  return -1;
}

// The values of `src` along roll-out `r` (one per step; observations of steps 0..T-1).
absl::StatusOr<std::vector<double>> PhaseValues(const v1::Rollout& r, const PhaseSource& src,
                                                int observation_dim, int action_dim) {
  const int t = r.rewards_size();
  std::vector<double> v;
  v.reserve(t);
  if (src.kind == PhaseSource::kMeasurement) {
    const int k = r.measurement_names_size();
    const int col = MeasurementColumn(r, src.name);
    if (col < 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--phase: roll-out '", r.id(), "' has no measurement '", src.name, "' (it has: ",
          k == 0 ? "none" : absl::StrJoin(r.measurement_names(), ","),
          "); name another with --phase, e.g. obs:0,obs:1,act:0"));
    }
    for (int i = 0; i < t; ++i) v.push_back(r.measurements(i * k + col));
    return v;
  }
  const bool obs = src.kind == PhaseSource::kObservation;
  const int dim = obs ? observation_dim : action_dim;
  if (src.index >= dim) {
    return absl::InvalidArgumentError(absl::StrCat("--phase source '", src.text,
                                                   "': the experiment has ", dim,
                                                   obs ? " observation" : " action", " dims"));
  }
  for (int i = 0; i < t; ++i) {
    v.push_back(obs ? r.observations(i * dim + src.index) : r.actions(i * dim + src.index));
  }
  return v;
}

int RolloutsPhasePlot(LearnerClient& client) {
  absl::StatusOr<std::string> experiment = RequireExperiment("rollouts phase-plot");
  if (!experiment.ok()) return Fail(experiment.status());
  const std::string png = absl::GetFlag(FLAGS_plot);
  if (png.empty()) {
    return Fail(absl::InvalidArgumentError("--plot=FILE.png is required for rollouts phase-plot"));
  }
  if (absl::Status s = CheckPlotFlag(png); !s.ok()) return Fail(s);
  const std::string spec = absl::GetFlag(FLAGS_phase);
  std::optional<std::vector<PhaseSource>> fixed;
  if (spec != "auto") {
    absl::StatusOr<std::vector<PhaseSource>> p = ParsePhase(spec);
    if (!p.ok()) return Fail(p.status());
    fixed = *std::move(p);
  }
  bool need_observations = false;
  if (fixed) {
    for (const PhaseSource& s : *fixed) need_observations |= s.kind == PhaseSource::kObservation;
  }
  absl::StatusOr<v1::GetExperimentResponse> e = client.GetExperiment(*experiment);
  if (!e.ok()) return Fail(e.status());
  const int obs_dim = static_cast<int>(e->config().observation().dim());
  const int act_dim = e->config().action_bounds().low_size();
  const auto has_measurements = [](const v1::Rollout& ro) {
    for (const char* n : {"theta", "theta_dot", "torque"}) {
      if (MeasurementColumn(ro, n) < 0) return false;
    }
    return true;
  };
  // Observations are fetched only when needed (20 vision roll-outs carry 2.4 MB of them): auto
  // asks without, and again with them if some roll-out lacks the measurements.
  // The layout fallback is the pendulum's observation (angle, velocity): for another one (the
  // puddle world's 400 pixels) obs:0 and obs:1 are not a phase space, and plotting them as one
  // (before) drew a meaningless figure titled as if it were.
  const bool pendulum_layout =
      obs_dim == 2 && act_dim >= 1 && e->config().observation().periodic_dims_size() == 1 &&
      e->config().observation().periodic_dims(0) == 0;
  absl::StatusOr<v1::ListRolloutsResponse> r =
      FetchRollouts(client, *experiment, !need_observations);
  if (!r.ok()) return Fail(r.status());
  if (!fixed) {
    const auto lacking = std::find_if_not(r->rollouts().begin(), r->rollouts().end(),
                                          has_measurements);
    if (lacking != r->rollouts().end()) {
      if (!pendulum_layout) {  // refused before fetching the observations
        return Fail(absl::InvalidArgumentError(absl::StrCat(
            "--phase=auto: roll-out ", lacking->id(), " of '", *experiment,
            "' has no theta, theta_dot and torque measurements, and the experiment's "
            "observation (", obs_dim, " dims) is not the pendulum's (angle, velocity); name the "
            "three sources with --phase=SRC,SRC,SRC (obs:I or act:I, e.g. --phase=obs:I,obs:J,"
            "act:K for the dims that are an angle, its velocity and the torque)")));
      }
      r = FetchRollouts(client, *experiment, /*omit_observations=*/false);
      if (!r.ok()) return Fail(r.status());
    }
  }
  if (r->rollouts_size() == 0) {
    return Fail(absl::FailedPreconditionError(absl::StrCat(
        "experiment '", *experiment, "' has no stored roll-outs",
        absl::GetFlag(FLAGS_min_policy_version) > 0 ? " of that policy version or newer" : "")));
  }
  const std::vector<PhaseSource> measured = *ParsePhase("theta,theta_dot,torque");
  const std::vector<PhaseSource> layout = *ParsePhase("obs:0,obs:1,act:0");
  // The sources whose jumps of more than pi break a line: the bridge's joint angle and the
  // experiment's periodic observation dims, on whichever axis they are (before: always x, so an
  // angle on y drew each wrap as a line across the plot, and a velocity on x was broken).
  const auto wraps = [&](const PhaseSource& src) {
    if (src.kind == PhaseSource::kMeasurement) return src.name == "theta";
    if (src.kind != PhaseSource::kObservation) return false;
    const auto& periodic = e->config().observation().periodic_dims();
    return std::find(periodic.begin(), periodic.end(), src.index) != periodic.end();
  };
  std::vector<std::string> broken_at;  // distinct wrapping sources, in order of first use
  std::vector<plot::PhaseTrajectory> trajectories;
  int64_t min_version = std::numeric_limits<int64_t>::max(), max_version = 0;
  std::vector<std::string> used;            // distinct source triples, in order of first use
  std::vector<std::string> axis_sources[3];  // distinct sources per axis
  for (const v1::Rollout& ro : r->rollouts()) {
    const std::vector<PhaseSource>* src = fixed ? &*fixed : nullptr;
    if (!src) src = has_measurements(ro) ? &measured : &layout;
    plot::PhaseTrajectory t;
    for (int k = 0; k < 3; ++k) {
      absl::StatusOr<std::vector<double>> v = PhaseValues(ro, (*src)[k], obs_dim, act_dim);
      if (!v.ok()) return Fail(v.status());
      (k == 0 ? t.angle : k == 1 ? t.velocity : t.torque) = *std::move(v);
      AppendOnce(axis_sources[k], (*src)[k].text);
      if (k < 2) {
        const bool wrapping = wraps((*src)[k]);
        (k == 0 ? t.angle_break_jump : t.velocity_break_jump) =
            wrapping ? M_PI : std::numeric_limits<double>::infinity();
        if (wrapping) AppendOnce(broken_at, (*src)[k].text);
      }
    }
    trajectories.push_back(std::move(t));
    AppendOnce(used, absl::StrCat((*src)[0].text, ",", (*src)[1].text, ",", (*src)[2].text));
    min_version = std::min(min_version, ro.policy_version());
    max_version = std::max(max_version, ro.policy_version());
  }
  // An axis label says what is on it: the physical name for the bridge's measurements, the
  // observation dim with its group's name from the config (group_names: "theta
  // (observation[0])"; before, only "observation[0]") or the action dim otherwise, every source
  // when roll-outs differ.
  const auto label = [&](const std::vector<std::string>& sources, const char* physical) {
    if (sources.size() == 1 && sources[0] == physical) return std::string();
    std::vector<std::string> parts;
    for (const std::string& src : sources) {
      absl::string_view rest = src;
      int dim = 0;
      if (absl::ConsumePrefix(&rest, "obs:") && absl::SimpleAtoi(rest, &dim)) {
        parts.push_back(ObservationDimLabel(e->config().observation(), dim));
      } else if (absl::ConsumePrefix(&rest, "act:")) {
        parts.push_back(absl::StrCat("action[", rest, "]"));
      } else {
        parts.push_back(src);
      }
    }
    return absl::StrJoin(parts, " / ");
  };
  plot::PhasePlotOptions o;
  if (std::string l = label(axis_sources[0], "theta"); !l.empty()) o.angle_label = l;
  if (std::string l = label(axis_sources[1], "theta_dot"); !l.empty()) o.velocity_label = l;
  const std::string colour = label(axis_sources[2], "torque");
  if (!colour.empty()) o.torque_label = colour;
  o.title = absl::StrFormat("%s: %d roll-outs, policy v%d-v%d (colour: %s)", *experiment,
                            r->rollouts_size(), min_version, max_version,
                            colour.empty() ? "torque" : colour);
  if (absl::Status s = plot::WritePhasePlot(trajectories, o, png); !s.ok()) return Fail(s);
  std::printf(
      "wrote %s: %d roll-outs of '%s' (seq %lld-%lld), angle,velocity,torque from %s%s%s\n",
      png.c_str(), r->rollouts_size(), experiment->c_str(), static_cast<long long>(r->seqs(0)),
      static_cast<long long>(r->seqs(r->seqs_size() - 1)), absl::StrJoin(used, " and ").c_str(),
      r->truncated() ? " (fewer than --newest: the rest did not fit the server's message "
                       "limit)"
                     : "",
      broken_at.empty() ? ""
                        : absl::StrCat("; a line breaks wherever ", absl::StrJoin(broken_at, " or "),
                                       " jumps by more than pi")
                              .c_str());
  return 0;
}

int Dispatch(const std::vector<std::string>& args) {
  if (args.size() < 2) return Usage("no command given");
  if (args[1] == "watch") {
    // Before the channel exists, so that every gRPC thread inherits the mask (see Watch).
    const sigset_t signals = StopSignals();
    pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  }
  {
    const std::string command =
        args.size() > 2 && (args[1] == "experiments" || args[1] == "experiment" ||
                            args[1] == "policy" || args[1] == "rollouts")
            ? absl::StrCat(args[1] == "experiment" ? "experiments" : args[1], " ", args[2])
            : args[1];
    if (absl::Status s = CheckCommandFlags(command); !s.ok()) return Fail(s);
  }
  absl::StatusOr<LearnerClientOptions> options = ClientOptionsFromFlags();
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<LearnerClient>> client = LearnerClient::Connect(*options);
  if (!client.ok()) return Fail(client.status());
  LearnerClient& c = **client;
  const std::string& cmd = args[1];
  const std::string sub = args.size() > 2 ? args[2] : "";
  if (cmd == "experiments" || cmd == "experiment") {
    if (sub == "list" && args.size() == 3) return ExperimentsList(c);
    if (sub == "create" && args.size() == 3) return ExperimentsCreate(c);
    if (sub == "delete") return ExperimentsDelete(c, args);
    return Usage("usage: reps-cli experiments list | create --config=FILE | delete NAME");
  }
  if (cmd == "status" && args.size() == 2) return Status(c);
  if (cmd == "policy") {
    if (sub == "get" && args.size() == 3) return PolicyGet(c);
    if (sub == "act" && args.size() == 3) return PolicyAct(c);
    return Usage("usage: reps-cli policy get|act --experiment=NAME [...]");
  }
  if (cmd == "curve" && args.size() == 2) return Curve(c);
  if (cmd == "watch" && args.size() == 2) return Watch(c);
  if (cmd == "rollouts") {
    if (sub == "list" && args.size() == 3) return RolloutsList(c);
    if (sub == "phase-plot" && args.size() == 3) return RolloutsPhasePlot(c);
    return Usage("usage: reps-cli rollouts list|phase-plot --experiment=NAME [...]");
  }
  return Usage(absl::StrCat("unknown command '", absl::StrJoin(args.begin() + 1, args.end(), " "),
                            "'"));
}

}  // namespace
}  // namespace reps

int main(int argc, char** argv) {
  reps::LimitHelpToConnectionFlagsAnd("reps_cli_main.cc", "reps-cli");
  absl::SetProgramUsageMessage(reps::kUsage);
  // Abseil's --version takes no value: --version=999 used to print the program's version, exit 0
  // and run nothing, to a user asking for policy version 999.
  for (int i = 1; i < argc; ++i) {
    const absl::string_view arg(argv[i]);
    if (arg == "--") break;
    if (absl::StartsWith(arg, "--version=") || absl::StartsWith(arg, "-version=")) {
      std::fprintf(stderr,
                   "reps-cli: %s: --version prints reps-cli's own version and takes no value; "
                   "'policy get' fetches the newest policy (see --help)\n",
                   argv[i]);
      return 2;
    }
  }
  std::vector<char*> positional = absl::ParseCommandLine(argc, argv);
  std::vector<std::string> args(positional.begin(), positional.end());
  return reps::Dispatch(args);
}
