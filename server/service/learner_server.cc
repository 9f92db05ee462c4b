#include "server/service/learner_server.h"

#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <fstream>
#include <optional>
#include <sstream>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/rpc/host_port.h"
#include "client/runtime/status_macros.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/security/server_credentials.h"
#include "server/service/data_dir.h"
#include "server/service/experiment_config.h"
#include "server/service/learner_service.h"
#include "server/service/logging.h"
#include "server/service/metrics_http.h"
#include "server/service/tls_files.h"

namespace reps {
namespace {

constexpr char kServiceName[] = "reps.v1.Learner";

absl::StatusOr<std::string> ReadFile(const std::string& path, const char* flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(flag, ": cannot read '", path, "'"));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// "cannot listen on <listen> (address in use or not local?)": what a refused bind says.
absl::Status CannotListen(const std::string& listen) {
  return absl::UnavailableError(
      absl::StrCat("cannot listen on ", listen, " (address in use or not local?)"));
}

// Whether `listen` (host:port, port > 0) can be bound, by binding it with a plain socket and
// closing it again: so that a server whose port is taken stops before it opens (or creates)
// its store and experiments. gRPC's own bind later stays the authority (a port can be taken in
// between); a host that does not resolve here is left for gRPC to judge.
absl::Status ProbeListen(const std::string& listen, const std::string& host, int port) {
  // Every address the host names ("localhost": ::1 and 127.0.0.1): gRPC binds what it can and
  // would start beside a server that holds only one of them.
  const std::optional<bool> busy =
      AnyAddress(host, port, AI_PASSIVE | AI_NUMERICSERV, [](const addrinfo& a) {
        const int fd = socket(a.ai_family, a.ai_socktype | SOCK_CLOEXEC, a.ai_protocol);
        if (fd < 0) return false;  // e.g. IPv6 disabled: nothing to collide with
        const int one = 1;  // as gRPC binds: a port in TIME_WAIT after a restart is free
        setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
        const bool in_use = bind(fd, a.ai_addr, a.ai_addrlen) != 0 && errno == EADDRINUSE;
        close(fd);
        return in_use;
      });
  return busy.value_or(false) ? CannotListen(listen) : absl::OkStatus();
}

}  // namespace

absl::Status LearnerServerOptions::Validate() const {
  std::string host;
  int port = 0;
  RETURN_IF_ERROR(SplitHostPort(listen_address, &host, &port));
  if (data_dir.empty()) return absl::InvalidArgumentError("data_dir is empty; give a directory");
  if (tls_cert_file.empty() != tls_key_file.empty()) {
    return absl::InvalidArgumentError(
        "tls_cert and tls_key: give both (TLS) or neither (plain text)");
  }
  if (max_message_bytes < (1 << 20) || max_message_bytes > (1LL << 30)) {
    return absl::InvalidArgumentError(absl::StrCat("max_message_bytes is ", max_message_bytes,
                                                   "; expected 1 MiB..1 GiB"));
  }
  if (metrics_port < -1 || metrics_port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("metrics_port is ", metrics_port, "; expected -1 (off) or 0..65535"));
  }
  // Checked here, before the store is opened, also while the page is off, so a typo shows at
  // once (before, only when the metrics page started, after the data directory, the store and
  // the gRPC port).
  if (in_addr addr{}; !MetricsHostAddress(metrics_host, &addr)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "metrics_host '", metrics_host, "' is not an IPv4 address or 'localhost'"));
  }
  // One message each, naming the option (before, "rpc_drain and shutdown_grace must be >= 0"
  // for a negative --shutdown_grace; rpc_drain is no flag).
  for (const auto& [name, d] : {std::pair<const char*, absl::Duration>{"shutdown_grace",
                                                                       shutdown_grace},
                                {"rpc_drain", rpc_drain}}) {
    if (d < absl::ZeroDuration()) {
      return absl::InvalidArgumentError(
          absl::StrCat(name, " is ", absl::FormatDuration(d), "; it must be >= 0"));
    }
  }
  if (watch_poll <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("watch_poll must be > 0");
  }
  if (max_watch_streams < 1 || max_watch_streams > kMaxWatchStreamsLimit) {
    return absl::InvalidArgumentError(absl::StrCat("max_watch_streams is ", max_watch_streams,
                                                   "; expected 1..", kMaxWatchStreamsLimit));
  }
  return absl::OkStatus();
}

LearnerServer::LearnerServer() = default;

LearnerServer::~LearnerServer() { Shutdown(); }

int LearnerServer::metrics_port() const { return metrics_ ? metrics_->port() : -1; }

absl::StatusOr<std::unique_ptr<LearnerServer>> LearnerServer::Start(
    LearnerServerOptions options, PolicyUpdaterFactory factory) {
  std::unique_ptr<LearnerServer> s(new LearnerServer());
  absl::Status status = s->Init(std::move(options), std::move(factory));
  if (!status.ok()) {
    s->Shutdown();
    return status;
  }
  return s;
}

absl::Status LearnerServer::Init(LearnerServerOptions options, PolicyUpdaterFactory factory) {
  RETURN_IF_ERROR(options.Validate());
  options_ = std::move(options);
  options_.manager.max_message_bytes = options_.max_message_bytes;
  std::string host;
  int port = 0;
  RETURN_IF_ERROR(SplitHostPort(options_.listen_address, &host, &port));
  const bool tls = !options_.tls_cert_file.empty();
  const bool tokens = !options_.tokens_file.empty();
  std::string listen = options_.listen_address;
  std::string listen_host = host;  // the host of `listen`
  // The first log line says how the server is secured.
  if (!tls && !tokens) {
    if (!IsLoopbackHost(host)) {
      listen_host = "127.0.0.1";
      listen = absl::StrCat(listen_host, ":", port);
    }
    security_summary_ = absl::StrCat(
        "INSECURE: no TLS certificate and no tokens file, so listening on loopback only (", listen,
        ") and every caller has the admin role",
        IsLoopbackHost(host) ? "" : absl::StrCat("; requested '", options_.listen_address, "'"));
  } else if (tls && tokens) {
    security_summary_ = absl::StrCat("TLS on (", options_.tls_cert_file,
                                     "), bearer tokens required (", options_.tokens_file, ")");
  } else if (tls) {
    security_summary_ = absl::StrCat("TLS on (", options_.tls_cert_file,
                                     ") but no tokens file: every client that connects is admin");
  } else {
    security_summary_ = absl::StrCat("bearer tokens required (", options_.tokens_file,
                                     ") but NO TLS: tokens travel in clear text");
  }
  REPS_LOG(INFO) << "reps-server: " << security_summary_;

  if (tokens) {
    ASSIGN_OR_RETURN(auth_, TokenAuthenticator::LoadFile(options_.tokens_file));
    REPS_LOG(INFO) << "tokens: " << auth_.num_tokens(Role::kAdmin) << " admin, "
                   << auth_.num_tokens(Role::kWorker) << " worker";
  }
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (tls) {
    ASSIGN_OR_RETURN(std::string cert, ReadFile(options_.tls_cert_file, "tls_cert"));
    ASSIGN_OR_RETURN(std::string key, ReadFile(options_.tls_key_file, "tls_key"));
    RETURN_IF_ERROR(CheckTlsKeyPair(cert, options_.tls_cert_file, key, options_.tls_key_file));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({key, cert});
    creds = grpc::SslServerCredentials(ssl);
  } else {
    creds = grpc::InsecureServerCredentials();
  }

  // Every --experiments file is read and its fields checked before anything is opened or
  // created, so a typo or an invalid field in one file creates none of them (names are trimmed:
  // "a.textproto, b.textproto"). The manager's own limits (message size, the learner's refusal)
  // are checked as each is created.
  std::vector<std::pair<std::string, v1::ExperimentConfig>> configs;
  for (const std::string& entry : options_.experiment_files) {
    const std::string file(absl::StripAsciiWhitespace(entry));
    if (file.empty()) continue;
    ASSIGN_OR_RETURN(v1::ExperimentConfig config, LoadExperimentConfigFile(file));
    absl::StatusOr<v1::ExperimentConfig> normalized = NormalizeExperimentConfig(config);
    if (!normalized.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(file, ": ", normalized.status().message()));
    }
    // Two files naming one experiment: which one ran depended on the list's order, and the log
    // called the first "stored" (before, the second was dropped with that warning).
    for (const auto& [other, earlier] : configs) {
      if (earlier.name() == config.name()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--experiments: ", other, " and ", file, " both name experiment '", config.name(),
            "'; list one of them (or rename one)"));
      }
    }
    // What the learner would refuse at creation is refused here too, so that a bad file creates
    // none of them (before, the files before it were created, then the server stopped).
    if (absl::StatusOr<std::unique_ptr<PolicyUpdater>> u = factory(*normalized); !u.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(file, ": the learner refuses this config: ", u.status().message()));
    }
    configs.emplace_back(file, std::move(config));
  }

  // A busy port is refused before the store is touched.
  if (port > 0) RETURN_IF_ERROR(ProbeListen(listen, listen_host, port));
  ASSIGN_OR_RETURN(DataDirLock lock, DataDirLock::Acquire(options_.data_dir));
  data_lock_.emplace(std::move(lock));
  RolloutStoreOptions store_options;
  store_options.path = absl::StrCat(options_.data_dir, "/learner.db");
  ASSIGN_OR_RETURN(std::unique_ptr<RolloutStore> store, RolloutStore::Open(store_options));
  store_ = std::move(store);
  REPS_LOG(INFO) << "store: " << store_->path() << " (SQLite, WAL, schema version "
                 << kStoreSchemaVersion << ")";
  ASSIGN_OR_RETURN(manager_, ExperimentManager::Create(options_.manager, store_, std::move(factory)));

  for (const auto& [file, config] : configs) {
    absl::StatusOr<v1::CreateExperimentResponse> created = manager_->CreateExperiment(config);
    if (created.ok()) {
      if (!created->created()) {
        REPS_LOG(INFO) << "experiment '" << config.name() << "' from " << file
                       << " already exists with this config; resuming it";
      }
    } else if (created.status().code() == absl::StatusCode::kAlreadyExists) {
      REPS_LOG(WARNING) << file << ": " << created.status().message()
                        << "; the stored config is kept";
    } else {
      return absl::InvalidArgumentError(absl::StrCat(file, ": ", created.status().message()));
    }
  }

  stats_ = std::make_unique<RpcStats>();
  service_ = std::make_unique<LearnerServiceImpl>(manager_.get(), &auth_, stats_.get(),
                                                  options_.watch_poll, options_.max_watch_streams);
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(listen, creds, &port_);
  // gRPC sets SO_REUSEPORT by default: a second server on a busy port would bind beside the
  // first, and clients would be split between the two stores. Refuse the port instead.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.RegisterService(service_.get());
  builder.SetMaxReceiveMessageSize(static_cast<int>(options_.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(options_.max_message_bytes));
  // Workers keep long-lived channels with keepalive pings; allow them.
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 10000);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 0);
  grpc::ResourceQuota quota("reps-server");
  quota.SetMaxThreads(kServerThreads);
  builder.SetResourceQuota(quota);
  server_ = builder.BuildAndStart();
  if (server_ == nullptr || port_ == 0) {
    if (!tls) return CannotListen(listen);
    // The port was free a moment ago and the key pair checked: say what else gRPC may refuse.
    return absl::UnavailableError(absl::StrCat(
        "cannot listen on ", listen, ": gRPC did not start the TLS server (its log line above "
        "says why: an unusable --tls_cert or --tls_key, or the address taken meanwhile)"));
  }
  const bool ipv6 = listen_host.find(':') != std::string::npos;
  address_ = absl::StrCat(ipv6 ? "[" : "", listen_host, ipv6 ? "]" : "", ":", port_);
  grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService();
  if (health != nullptr) {
    health->SetServingStatus(true);
    health->SetServingStatus(kServiceName, true);
  }
  if (options_.metrics_port >= 0) {
    ExperimentManager* manager = manager_.get();
    RpcStats* stats = stats_.get();
    ASSIGN_OR_RETURN(metrics_, MetricsHttpServer::Start(options_.metrics_host, options_.metrics_port,
                                                        [manager, stats] {
                                                          return manager->RenderMetrics() +
                                                                 stats->Render();
                                                        }));
    REPS_LOG(INFO) << "metrics: http://" << options_.metrics_host << ":" << metrics_->port()
                   << "/metrics";
  }
  REPS_LOG(INFO) << "listening on " << address_ << "; " << manager_->num_experiments()
                 << " experiment(s); data in " << options_.data_dir << "; max message "
                 << options_.max_message_bytes << " bytes";
  return absl::OkStatus();
}

bool LearnerServer::Shutdown() {
  if (shut_down_) return clean_;
  shut_down_ = true;
  if (server_ != nullptr) {
    REPS_LOG(INFO) << "shutting down: draining RPCs (up to "
                   << absl::FormatDuration(options_.rpc_drain) << ")";
    grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService();
    if (health != nullptr) health->SetServingStatus(false);
  }
  if (manager_ != nullptr) manager_->BeginShutdown();  // ends WatchPolicy streams now
  if (service_ != nullptr && !service_->Drain(options_.rpc_drain)) {
    REPS_LOG(WARNING) << "RPCs still running after " << absl::FormatDuration(options_.rpc_drain)
                      << "; cancelling them";
  }
  if (server_ != nullptr) {
    // Nothing is in flight any more: close the listeners and connections now.
    server_->Shutdown(absl::ToChronoTime(absl::Now()));
    server_->Wait();
  }
  if (metrics_ != nullptr) metrics_->Stop();
  if (manager_ != nullptr) clean_ = manager_->Shutdown(options_.shutdown_grace);
  if (store_ != nullptr) store_->Close();
  data_lock_.reset();  // the store is closed: another server may have the directory now
  if (server_ != nullptr) {
    REPS_LOG(INFO) << "stopped" << (clean_ ? "" : " (a running update was abandoned)");
  }
  return clean_;
}

}  // namespace reps
