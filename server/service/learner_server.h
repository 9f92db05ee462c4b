// The whole reps-server daemon as an object (the binary is a thin wrapper; tests start it on a
// free loopback port): the store under the data directory, the experiment manager, the gRPC
// server (reps.v1.Learner, gRPC health checking, server reflection), the optional Prometheus
// page, and graceful shutdown. Security: TLS when a certificate and key are given; bearer tokens
// when a tokens file is given; with neither it listens on loopback only, and its first log line
// says so. Start/Shutdown are not concurrent with each other; the accessors are thread-safe.
#ifndef REPS_SERVER_SERVICE_LEARNER_SERVER_H_
#define REPS_SERVER_SERVICE_LEARNER_SERVER_H_

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/service/auth.h"
#include "server/service/data_dir.h"
#include "server/service/experiment_manager.h"
#include "server/service/policy_updater.h"

namespace grpc {
class Server;
}

namespace reps {

class LearnerServiceImpl;
class MetricsHttpServer;
class RpcStats;

// Threads of the gRPC server (its resource quota), and the most of them WatchPolicy streams may
// hold.
inline constexpr int kServerThreads = 512;
inline constexpr int kMaxWatchStreamsLimit = 256;

struct LearnerServerOptions {
  // host:port to serve gRPC on; port 0 picks a free one. Without TLS and tokens a non-loopback
  // host is replaced by 127.0.0.1.
  std::string listen_address = "127.0.0.1:50051";
  // Directory of the store (learner.db and its WAL); created if missing and held by this
  // server alone while it runs (DataDirLock: <dir>/LOCK).
  std::string data_dir;
  // Text-format ExperimentConfig files created at start, all read and validated before any is
  // created (names trimmed; empty ones skipped). An existing identical experiment is resumed;
  // an existing different one keeps its stored config, with a warning naming the fields.
  std::vector<std::string> experiment_files;
  // PEM certificate chain and private key; both or neither.
  std::string tls_cert_file;
  std::string tls_key_file;
  // Tokens file (auth.h); empty: no authentication (every caller is admin).
  std::string tokens_file;
  // gRPC message limit in both directions, bytes (policies of 1000 features are ~4 MB).
  int64_t max_message_bytes = 64 << 20;
  // Prometheus page on metrics_host:metrics_port; -1: off, 0: a free port.
  int metrics_port = -1;
  std::string metrics_host = "127.0.0.1";
  // How long shutdown waits for in-flight RPCs and then for running updates.
  absl::Duration rpc_drain = absl::Seconds(5);
  absl::Duration shutdown_grace = absl::Seconds(30);
  // How often a WatchPolicy stream re-checks for cancellation.
  absl::Duration watch_poll = absl::Seconds(1);
  // WatchPolicy streams open at once, 1..kMaxWatchStreamsLimit. Each holds one of the server's
  // kServerThreads threads while open; the rest stay for the calls workers make.
  int max_watch_streams = 64;
  ExperimentManagerOptions manager;  // max_message_bytes is taken from above

  absl::Status Validate() const;
};

class LearnerServer {
 public:
  static absl::StatusOr<std::unique_ptr<LearnerServer>> Start(LearnerServerOptions options,
                                                              PolicyUpdaterFactory factory);
  ~LearnerServer();  // Shutdown() if not done

  // The bound gRPC address (with the chosen port) and port; the metrics port or -1.
  const std::string& address() const { return address_; }
  int port() const { return port_; }
  int metrics_port() const;
  // One line saying how the server is secured (the first line it logged).
  const std::string& security_summary() const { return security_summary_; }
  ExperimentManager* manager() { return manager_.get(); }

  // Graceful: health NOT_SERVING, ends WatchPolicy streams, stops accepting and drains RPCs
  // (rpc_drain), lets running updates finish (shutdown_grace) or abandons them, closes the
  // store. Returns false if an update was abandoned (its thread may still be computing; exit
  // the process rather than unloading code). Idempotent.
  bool Shutdown();

 private:
  LearnerServer();
  absl::Status Init(LearnerServerOptions options, PolicyUpdaterFactory factory);

  LearnerServerOptions options_;
  std::string address_;
  int port_ = 0;
  std::string security_summary_;
  TokenAuthenticator auth_ = TokenAuthenticator::AllowAll();
  std::optional<DataDirLock> data_lock_;  // held until after the store is closed
  std::shared_ptr<RolloutStore> store_;
  std::unique_ptr<ExperimentManager> manager_;
  std::unique_ptr<RpcStats> stats_;
  std::unique_ptr<LearnerServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MetricsHttpServer> metrics_;
  bool shut_down_ = false;
  bool clean_ = true;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_LEARNER_SERVER_H_
