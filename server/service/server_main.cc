#include "server/service/server_main.h"

#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "client/cli/help_flags.h"
#include "server/learner/malloc_tuning.h"
#include "server/service/learner_server.h"
#include "server/service/logging.h"

ABSL_FLAG(std::string, listen, "127.0.0.1:50051",
          "gRPC address host:port to serve on; port 0 picks a free port. Without TLS "
          "(--tls_cert/--tls_key) and tokens (--tokens_file) only loopback is served: another "
          "host is replaced by 127.0.0.1.");
ABSL_FLAG(std::string, data_dir, "reps-data",
          "Directory of the store, created if missing: learner.db (SQLite, WAL mode) holds the "
          "experiments, roll-outs, policy versions and per-iteration metrics. Restarting with the "
          "same directory resumes every experiment. One server per directory: a second one is "
          "refused (flock on <dir>/LOCK, released when the holder exits).");
ABSL_FLAG(std::vector<std::string>, experiments, {},
          "Comma-separated text-format reps.v1.ExperimentConfig files (e.g. "
          "deploy/experiments/pendulum.textproto) to create at start; all are read and checked "
          "before any is created. An existing experiment with the same config is resumed; one "
          "with a different config keeps its stored config (the warning names the fields).");
ABSL_FLAG(std::string, tls_cert, "",
          "PEM certificate chain; with --tls_key the server speaks TLS only.");
ABSL_FLAG(std::string, tls_key, "", "PEM private key of --tls_cert.");
ABSL_FLAG(std::string, tokens_file, "",
          "Bearer tokens, one per line '<worker|admin> <token> [name]' ('#' comments; tokens of "
          "16+ characters). Calls send 'authorization: Bearer <token>'. worker: submit roll-outs, "
          "read experiments, policies and status; admin: also create and delete experiments. "
          "Empty: no authentication, every caller is admin.");
ABSL_FLAG(int64_t, max_message_bytes, 64 << 20,
          "Largest gRPC message received or sent, in bytes (1 MiB..1 GiB). A policy with 1000 "
          "features is about 4 MB; experiments whose largest roll-out or policy would not fit are "
          "refused at creation.");
ABSL_FLAG(int, max_watch_streams, 64,
          "WatchPolicy streams (reps-cli watch) open at once, 1..256; each holds one of the "
          "server's 512 threads while open, so the rest stay for the calls workers make. A "
          "further stream is refused with RESOURCE_EXHAUSTED.");
ABSL_FLAG(int, metrics_port, -1,
          "Port of the Prometheus text page http://<metrics_host>:<port>/metrics (also "
          "/healthz); 0 picks a free port; -1 disables it.");
ABSL_FLAG(std::string, metrics_host, "127.0.0.1",
          "IPv4 address the metrics page listens on (0.0.0.0 for every interface; the page has "
          "no authentication).");
ABSL_FLAG(std::string, port_file, "",
          "If set, once listening write 'grpc=<host:port>' and 'metrics=<port or -1>' lines to "
          "this file (atomically, via rename), for scripts and tests.");
ABSL_FLAG(int64_t, malloc_retain_mib, reps::kDefaultMallocRetainMib,
          reps::kMallocRetainMibHelp);
ABSL_FLAG(absl::Duration, shutdown_grace, absl::Seconds(30),
          "On SIGTERM/SIGINT: how long to wait for running updates to finish and be stored "
          "before abandoning them (an abandoned update reruns after the next start).");

namespace reps {
namespace {

absl::Status WritePortFile(const std::string& path, const LearnerServer& server) {
  const std::string tmp = absl::StrCat(path, ".tmp");
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << "grpc=" << server.address() << "\nmetrics=" << server.metrics_port() << "\n";
    if (!out) return absl::FailedPreconditionError(absl::StrCat("cannot write '", tmp, "'"));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    return absl::FailedPreconditionError(absl::StrCat("cannot rename '", tmp, "' to '", path, "'"));
  }
  return absl::OkStatus();
}

}  // namespace

int ServerMain(int argc, char** argv, PolicyUpdaterFactory factory) {
  // --help lists this file's flags whatever the binary is called (reps-server or a test server).
  LimitHelpToFlagsFrom({"server_main"}, "reps-server");
  absl::SetProgramUsageMessage(
      "the NP-REPS learning service. Workers submit roll-outs and fetch versioned "
      "policies over gRPC (service reps.v1.Learner, proto/reps/v1); each experiment runs its own "
      "learner thread. Stop it with SIGTERM or Ctrl-C (graceful).\n"
      "Usage: reps-server [--listen=127.0.0.1:50051] [--data_dir=reps-data] "
      "[--experiments=a.textproto,...] [--tls_cert=c.pem --tls_key=k.pem] [--tokens_file=t] "
      "[--metrics_port=9464]\n"
      "Data: <data_dir>/learner.db (inspect with sqlite3).\n"
      "Exit status: 0 after SIGTERM or SIGINT (a graceful stop, also when an update had to be "
      "abandoned); 1 it could not start (the log says why: the port in use, the data directory "
      "held by another server, a bad experiment config or TLS file, ...); 2 a bad argument or "
      "--malloc_retain_mib. The flag parser itself exits 1 on an unknown or malformed flag and "
      "after --help. Flags:");
  ParseFlagsOnly(argc, argv, "reps-server", 2);
  if (absl::Status s = KeepFreedMemoryForReuse(absl::GetFlag(FLAGS_malloc_retain_mib));
      !s.ok()) {
    if (!absl::IsUnimplemented(s)) {
      std::fprintf(stderr, "reps-server: %s\n", std::string(s.message()).c_str());
      return 2;
    }
    REPS_LOG(WARNING) << s.message();
  }
  // SIGTERM/SIGINT are taken synchronously below; every thread started later inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  LearnerServerOptions options;
  options.listen_address = absl::GetFlag(FLAGS_listen);
  options.data_dir = absl::GetFlag(FLAGS_data_dir);
  options.experiment_files = absl::GetFlag(FLAGS_experiments);
  options.tls_cert_file = absl::GetFlag(FLAGS_tls_cert);
  options.tls_key_file = absl::GetFlag(FLAGS_tls_key);
  options.tokens_file = absl::GetFlag(FLAGS_tokens_file);
  options.max_message_bytes = absl::GetFlag(FLAGS_max_message_bytes);
  options.metrics_port = absl::GetFlag(FLAGS_metrics_port);
  options.metrics_host = absl::GetFlag(FLAGS_metrics_host);
  options.shutdown_grace = absl::GetFlag(FLAGS_shutdown_grace);
  options.max_watch_streams = absl::GetFlag(FLAGS_max_watch_streams);

  // A bad flag value is exit status 2, as --help says (before, 1 "cannot start", like a port in
  // use or a held data directory).
  if (absl::Status valid = options.Validate(); !valid.ok()) {
    REPS_LOG(ERROR) << "reps-server: bad argument: " << valid.message() << "; see --help";
    return 2;
  }
  absl::StatusOr<std::unique_ptr<LearnerServer>> server =
      LearnerServer::Start(std::move(options), std::move(factory));
  if (!server.ok()) {
    REPS_LOG(ERROR) << "reps-server cannot start: " << server.status();
    return 1;
  }
  const std::string port_file = absl::GetFlag(FLAGS_port_file);
  if (!port_file.empty()) {
    if (absl::Status s = WritePortFile(port_file, **server); !s.ok()) {
      REPS_LOG(ERROR) << "port_file: " << s;
      (*server)->Shutdown();
      return 1;
    }
  }
  int sig = 0;
  while (true) {
    timespec timeout{1, 0};  // bounded wait; loop until a signal arrives
    sig = sigtimedwait(&signals, nullptr, &timeout);
    if (sig == SIGTERM || sig == SIGINT) break;
  }
  REPS_LOG(INFO) << "received " << (sig == SIGTERM ? "SIGTERM" : "SIGINT")
                 << "; shutting down gracefully";
  const bool clean = (*server)->Shutdown();
  if (!clean) {
    // A learner thread is still computing an abandoned update: exit without unloading code it
    // might still run. The store is closed and every acknowledged write is durable.
    std::_Exit(0);
  }
  server->reset();
  return 0;
}

}  // namespace reps
