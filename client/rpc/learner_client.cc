#include "client/rpc/learner_client.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>
#include <thread>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/rpc/host_port.h"
#include "client/runtime/status_macros.h"
#include "grpcpp/grpcpp.h"

namespace reps {
namespace {

absl::Status FromGrpc(const grpc::Status& s) {
  return absl::Status(static_cast<absl::StatusCode>(s.error_code()), s.error_message());
}

std::string Plural(int n, const char* word) {
  return absl::StrCat(n, " ", word, n == 1 ? "" : "s");
}

// FNV-1a of a string: mixes the address into the clock seed.
uint64_t Hash(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

uint64_t ClockSeed(const std::string& address) {
  const uint64_t now = static_cast<uint64_t>(
      std::chrono::steady_clock::now().time_since_epoch().count());
  const uint64_t wall = static_cast<uint64_t>(absl::ToUnixNanos(absl::Now()));
  return now ^ (wall * 0x9e3779b97f4a7c15ull) ^ (static_cast<uint64_t>(getpid()) << 32) ^
         Hash(address);
}

absl::StatusOr<std::string> ReadFile(const std::string& path, const char* field) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": cannot open '", path, "'"));
  }
  std::stringstream s;
  s << in.rdbuf();
  if (s.str().empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": '", path, "' is empty"));
  }
  return s.str();
}

int ToMillis(absl::Duration d) {
  return static_cast<int>(std::min<int64_t>(absl::ToInt64Milliseconds(d), 1 << 30));
}

}  // namespace

bool IsRetryable(absl::StatusCode code) {
  return code == absl::StatusCode::kUnavailable || code == absl::StatusCode::kDeadlineExceeded;
}

absl::Status RetryOptions::Validate() const {
  if (max_attempts < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("retry.max_attempts = ", max_attempts, ": must be >= 0 (0: unlimited)"));
  }
  if (initial_backoff <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "retry.initial_backoff = ", absl::FormatDuration(initial_backoff), ": must be > 0"));
  }
  if (max_backoff < initial_backoff) {
    return absl::InvalidArgumentError(absl::StrCat(
        "retry.max_backoff = ", absl::FormatDuration(max_backoff),
        ": must be >= retry.initial_backoff (", absl::FormatDuration(initial_backoff), ")"));
  }
  if (!(multiplier >= 1.0) || !std::isfinite(multiplier)) {
    return absl::InvalidArgumentError(
        absl::StrCat("retry.multiplier = ", multiplier, ": must be finite and >= 1"));
  }
  if (!(jitter >= 0.0 && jitter <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("retry.jitter = ", jitter, ": must be in [0, 1]"));
  }
  return absl::OkStatus();
}

absl::Status LearnerClientOptions::Validate() const {
  if (address.empty()) {
    return absl::InvalidArgumentError("address is empty: give the server as host:port");
  }
  if (absl::StrContains(address, ' ')) {
    return absl::InvalidArgumentError(
        absl::StrCat("address '", address, "' contains a space: give host:port"));
  }
  std::string host;
  int port = 0;
  if (!SplitHostPort(address, &host, &port).ok() || port == 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "address '", address, "' is not host:port with a port 1..65535 (an IPv6 address as "
        "[::1]:port); give the address reps-server listens on (its first log line says it)"));
  }
  if (!root_cert_file.empty() && !root_cert_pem.empty()) {
    return absl::InvalidArgumentError("root_cert_file and root_cert_pem: give at most one");
  }
  if (!tls_server_name.empty() && root_cert_file.empty() && root_cert_pem.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "tls_server_name = '", tls_server_name, "' needs TLS (root_cert_file or root_cert_pem)"));
  }
  for (char c : token) {
    if (c < 0x21 || c > 0x7e) {
      return absl::InvalidArgumentError(
          "token contains a space or a non-printable character (check the token file)");
    }
  }
  if (rpc_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("rpc_timeout = ", absl::FormatDuration(rpc_timeout), ": must be > 0"));
  }
  if (keepalive_time <= absl::ZeroDuration() || keepalive_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "keepalive_time = ", absl::FormatDuration(keepalive_time), ", keepalive_timeout = ",
        absl::FormatDuration(keepalive_timeout), ": both must be > 0"));
  }
  if (max_reconnect_backoff < absl::Milliseconds(100)) {
    return absl::InvalidArgumentError(absl::StrCat("max_reconnect_backoff = ",
                                                   absl::FormatDuration(max_reconnect_backoff),
                                                   ": must be >= 100ms"));
  }
  if (max_receive_message_bytes < (int64_t{1} << 20) ||
      max_receive_message_bytes > (int64_t{1} << 30)) {
    return absl::InvalidArgumentError(absl::StrCat("max_receive_message_bytes = ",
                                                   max_receive_message_bytes,
                                                   ": must be in [1 MiB, 1 GiB]"));
  }
  return retry.Validate();
}

// --- Canceller ---

void Canceller::Cancel() {
  absl::MutexLock lock(&mu_);
  cancelled_.store(true, std::memory_order_release);
  for (grpc::ClientContext* ctx : active_) ctx->TryCancel();
}

bool Canceller::Register(grpc::ClientContext* ctx) {
  absl::MutexLock lock(&mu_);
  if (cancelled_.load(std::memory_order_acquire)) return false;
  active_.insert(ctx);
  return true;
}

void Canceller::Unregister(grpc::ClientContext* ctx) {
  absl::MutexLock lock(&mu_);
  active_.erase(ctx);
}

// --- LearnerClient ---

absl::StatusOr<std::unique_ptr<LearnerClient>> LearnerClient::Connect(
    const LearnerClientOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  std::shared_ptr<grpc::ChannelCredentials> creds;
  std::string roots = options.root_cert_pem;
  if (!options.root_cert_file.empty()) {
    absl::StatusOr<std::string> read = ReadFile(options.root_cert_file, "root_cert_file");
    if (!read.ok()) return read.status();
    roots = *std::move(read);
  }
  if (!roots.empty()) {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = roots;
    creds = grpc::SslCredentials(ssl);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(static_cast<int>(options.max_receive_message_bytes));
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, ToMillis(options.keepalive_time));
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ToMillis(options.keepalive_timeout));
  // Workers sit idle between roll-outs; keep pinging so a dead server is noticed (the server
  // permits pings without calls every 10 s).
  args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  const int max_reconnect = ToMillis(options.max_reconnect_backoff);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, std::min(100, max_reconnect));
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, std::min(200, max_reconnect));
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, max_reconnect);
  if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateCustomChannel(options.address, creds, args);
  std::shared_ptr<v1::Learner::StubInterface> stub = v1::Learner::NewStub(channel);
  return std::unique_ptr<LearnerClient>(
      new LearnerClient(std::move(stub), options, nullptr, std::move(channel)));
}

absl::StatusOr<std::unique_ptr<LearnerClient>> LearnerClient::FromStub(
    std::shared_ptr<v1::Learner::StubInterface> stub, const LearnerClientOptions& options,
    Sleeper sleeper) {
  if (stub == nullptr) return absl::InvalidArgumentError("stub is null");
  LearnerClientOptions o = options;
  if (o.address.empty()) o.address = "fake-stub:1";  // named in messages only
  if (absl::Status s = o.Validate(); !s.ok()) return s;
  return std::unique_ptr<LearnerClient>(
      new LearnerClient(std::move(stub), std::move(o), std::move(sleeper)));
}

LearnerClient::LearnerClient(std::shared_ptr<v1::Learner::StubInterface> stub,
                             LearnerClientOptions options, Sleeper sleeper,
                             std::shared_ptr<grpc::Channel> channel)
    : options_(std::move(options)),
      stub_(std::move(stub)),
      channel_(std::move(channel)),
      sleeper_(std::move(sleeper)),
      jitter_rng_(options_.jitter_seed != 0 ? options_.jitter_seed : ClockSeed(options_.address)) {}

LearnerClient::~LearnerClient() { Shutdown(); }

void LearnerClient::Shutdown() { root_.Cancel(); }

LearnerClientStats LearnerClient::stats() const {
  absl::MutexLock lock(&mu_);
  return stats_;
}

absl::Duration LearnerClient::Backoff(int attempt) {
  const RetryOptions& r = options_.retry;
  double seconds = absl::ToDoubleSeconds(r.initial_backoff);
  const double cap = absl::ToDoubleSeconds(r.max_backoff);
  for (int i = 1; i < attempt && seconds < cap; ++i) seconds *= r.multiplier;
  seconds = std::min(seconds, cap);
  double u;
  {
    absl::MutexLock lock(&mu_);
    u = jitter_rng_.Uniform();
  }
  seconds *= 1.0 - r.jitter + 2.0 * r.jitter * u;
  return absl::Seconds(std::min(seconds, cap));
}

bool LearnerClient::Sleep(absl::Duration d, Canceller* cancel) {
  const auto cancelled = [this, cancel] {
    return root_.cancelled() || (cancel != nullptr && cancel->cancelled());
  };
  if (sleeper_) return sleeper_(d, cancelled) && !cancelled();
  // Short slices keep a cancelled call's wait under 10 ms without coupling the two Cancellers'
  // locks; backoffs are rare, so the polling costs nothing.
  const auto end = std::chrono::steady_clock::now() + absl::ToChronoNanoseconds(d);
  while (!cancelled()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= end) return true;
    std::this_thread::sleep_for(std::min<std::chrono::steady_clock::duration>(
        end - now, std::chrono::milliseconds(10)));
  }
  return false;
}

class LearnerClient::CallScope {
 public:
  // Counts the call.
  CallScope(LearnerClient* client, const char* method, const CallOptions& call)
      : client_(client),
        method_(method),
        call_(call),
        bounded_(call.total_timeout != absl::InfiniteDuration()),
        end_(bounded_ ? Steady::now() + absl::ToChronoNanoseconds(call.total_timeout)
                      : Steady::time_point()) {
    absl::MutexLock lock(&client_->mu_);
    ++client_->stats_.calls;
  }

  int max_attempts() const {
    return call_.max_attempts >= 0 ? call_.max_attempts : client_->options_.retry.max_attempts;
  }
  bool bounded() const { return bounded_; }
  // Until the total timeout; infinite without one. (gRPC takes deadlines as wall time.)
  absl::Duration remaining() const {
    return bounded_ ? absl::FromChrono(end_ - Steady::now()) : absl::InfiniteDuration();
  }
  bool cancelled() const {
    return client_->root_.cancelled() || (call_.cancel != nullptr && call_.cancel->cancelled());
  }
  absl::Status cancelled_error() const {
    return absl::CancelledError(
        absl::StrCat(method_, ": cancelled",
                     client_->root_.cancelled() ? " (the client is shutting down)" : ""));
  }
  // Adds the token to an attempt's context and registers it with both cancellers; false (and
  // nothing registered) when the call is cancelled.
  bool Begin(grpc::ClientContext* ctx) {
    if (!client_->options_.token.empty()) {
      ctx->AddMetadata("authorization", absl::StrCat("Bearer ", client_->options_.token));
    }
    if (!client_->root_.Register(ctx)) return false;
    if (call_.cancel != nullptr && !call_.cancel->Register(ctx)) {
      client_->root_.Unregister(ctx);
      return false;
    }
    return true;
  }
  // Unregisters the attempt and counts it.
  void End(grpc::ClientContext* ctx, int attempt) {
    if (call_.cancel != nullptr) call_.cancel->Unregister(ctx);
    client_->root_.Unregister(ctx);
    absl::MutexLock lock(&client_->mu_);
    ++client_->stats_.attempts;
    if (attempt > 1) ++client_->stats_.retries;
  }
  // The backoff wait; false when cancelled.
  bool Sleep(absl::Duration d) { return client_->Sleep(d, call_.cancel); }

 private:
  using Steady = std::chrono::steady_clock;
  LearnerClient* const client_;
  const char* const method_;
  const CallOptions& call_;
  const bool bounded_;
  const Steady::time_point end_;
};

template <typename Request, typename Response>
absl::StatusOr<Response> LearnerClient::Call(
    const char* method, const Request& request, const CallOptions& call,
    grpc::Status (v1::Learner::StubInterface::*rpc)(grpc::ClientContext*, const Request&,
                                                     Response*),
    int* attempts_out) {
  const absl::Duration timeout =
      call.timeout > absl::ZeroDuration() ? call.timeout : options_.rpc_timeout;
  CallScope scope(this, method, call);
  const int max_attempts = scope.max_attempts();
  for (int attempt = 1;; ++attempt) {
    if (scope.cancelled()) return scope.cancelled_error();
    if (attempts_out != nullptr) *attempts_out = attempt;
    grpc::ClientContext ctx;
    ctx.set_deadline(absl::ToChronoTime(absl::Now() + std::min(timeout, scope.remaining())));
    if (!scope.Begin(&ctx)) return scope.cancelled_error();
    Response response;
    const grpc::Status status = (stub_.get()->*rpc)(&ctx, request, &response);
    scope.End(&ctx, attempt);
    if (status.ok()) return response;
    const absl::StatusCode code = static_cast<absl::StatusCode>(status.error_code());
    if (scope.cancelled()) return scope.cancelled_error();
    if (IsRetryable(code) && (max_attempts == 0 || attempt < max_attempts)) {
      const absl::Duration backoff = Backoff(attempt);
      if (backoff < scope.remaining()) {
        if (!scope.Sleep(backoff)) return scope.cancelled_error();
        continue;
      }
    }
    // Final.
    if (code == absl::StatusCode::kDeadlineExceeded) {
      return absl::DeadlineExceededError(absl::StrCat(
          method, ": the learner at ", options_.address, " did not answer within ",
          absl::FormatDuration(timeout), " (", Plural(attempt, "attempt"),
          "): ", status.error_message()));
    }
    return FinalError(method, status, attempt);
  }
}

std::string LearnerClient::ConnectFailureHint() const {
  // gRPC says the same ("tcp handshaker shutdown") for no server and for a TLS mismatch; a
  // plain TCP connect tells them apart where it needs no DNS (a fake stub: not probed).
  const std::optional<bool> listens =
      channel_ == nullptr ? std::nullopt : TcpAccepts(options_.address, absl::Milliseconds(500));
  const bool tls = !options_.root_cert_file.empty() || !options_.root_cert_pem.empty();
  if (!listens.has_value()) {
    return channel_ == nullptr ? "is reps-server running there?"
                               : "is reps-server running there, with TLS exactly when this "
                                 "client has --tls_ca?";
  }
  if (!*listens) return "is reps-server running there?";
  // Also seen for a few seconds after a server (re)starts, while gRPC's reconnect backoff runs
  // out (before, that was blamed on TLS alone).
  return absl::StrCat("a server listens there but the connection failed: ",
                      tls ? "with --tls_ca, the server must use TLS with a certificate that file "
                            "signs, for the host or --tls_server_name"
                          : "a server started with --tls_cert needs --tls_ca (its certificate)",
                      "; or, if it has just started, the next attempts connect");
}

absl::Status LearnerClient::FinalError(const char* method, const grpc::Status& status,
                                       int attempts) const {
  const std::string tries = Plural(attempts, "attempt");
  if (status.error_code() == grpc::StatusCode::UNAVAILABLE) {
    // A connected channel: the server itself answered UNAVAILABLE (shutting down, a busy
    // store), and its message says why.
    if (channel_ != nullptr && channel_->GetState(false) == GRPC_CHANNEL_READY) {
      return absl::UnavailableError(absl::StrCat(method, ": the learner at ", options_.address,
                                                 " is unavailable (", tries, "): ",
                                                 status.error_message()));
    }
    return absl::UnavailableError(absl::StrCat(method, ": cannot reach the learner at ",
                                               options_.address, " (", ConnectFailureHint(),
                                               ") after ", tries, ": ", status.error_message()));
  }
  absl::Status s = FromGrpc(status);
  return absl::Status(s.code(), absl::StrCat(method, " (learner at ", options_.address, ", ",
                                             tries, "): ", s.message()));
}

absl::StatusOr<v1::CreateExperimentResponse> LearnerClient::CreateExperiment(
    const v1::ExperimentConfig& config, const CallOptions& call) {
  v1::CreateExperimentRequest req;
  *req.mutable_config() = config;
  return Call("CreateExperiment", req, call, &v1::Learner::StubInterface::CreateExperiment);
}

absl::StatusOr<v1::GetExperimentResponse> LearnerClient::GetExperiment(
    const std::string& experiment, const CallOptions& call) {
  v1::GetExperimentRequest req;
  req.set_experiment(experiment);
  return Call("GetExperiment", req, call, &v1::Learner::StubInterface::GetExperiment);
}

absl::StatusOr<v1::ListExperimentsResponse> LearnerClient::ListExperiments(
    const CallOptions& call) {
  return Call("ListExperiments", v1::ListExperimentsRequest(), call,
              &v1::Learner::StubInterface::ListExperiments);
}

absl::Status LearnerClient::DeleteExperiment(const std::string& experiment,
                                             const CallOptions& call) {
  v1::DeleteExperimentRequest req;
  req.set_experiment(experiment);
  int attempts = 0;
  absl::StatusOr<v1::DeleteExperimentResponse> r = Call(
      "DeleteExperiment", req, call, &v1::Learner::StubInterface::DeleteExperiment, &attempts);
  // NOT_FOUND after a retry: an earlier attempt whose answer was lost may have deleted it;
  // either way the experiment is gone, which is what the caller asked for.
  if (r.status().code() == absl::StatusCode::kNotFound && attempts > 1) return absl::OkStatus();
  return r.status();
}

absl::StatusOr<v1::SubmitRolloutsResponse> LearnerClient::SubmitRollouts(
    const v1::SubmitRolloutsRequest& request, const CallOptions& call) {
  return Call("SubmitRollouts", request, call, &v1::Learner::StubInterface::SubmitRollouts);
}

absl::StatusOr<v1::GetPolicyResponse> LearnerClient::GetPolicy(const v1::GetPolicyRequest& request,
                                                               const CallOptions& call) {
  return Call("GetPolicy", request, call, &v1::Learner::StubInterface::GetPolicy);
}

absl::StatusOr<v1::SubmitAndGetPolicyResponse> LearnerClient::SubmitAndGetPolicy(
    const v1::SubmitAndGetPolicyRequest& request, const CallOptions& call) {
  return Call("SubmitAndGetPolicy", request, call,
              &v1::Learner::StubInterface::SubmitAndGetPolicy);
}

absl::StatusOr<v1::GetStatusResponse> LearnerClient::GetStatus(const v1::GetStatusRequest& request,
                                                               const CallOptions& call) {
  return Call("GetStatus", request, call, &v1::Learner::StubInterface::GetStatus);
}

absl::Status LearnerClient::WatchPolicy(const v1::WatchPolicyRequest& request,
                                        const PolicyVersionHandler& on_version,
                                        const CallOptions& call,
                                        const ReconnectHandler& on_reconnect) {
  constexpr char kMethod[] = "WatchPolicy";
  if (!on_version) return absl::InvalidArgumentError("WatchPolicy: on_version is empty");
  CallScope scope(this, kMethod, call);
  const int max_attempts = scope.max_attempts();
  // What a reopened stream asks for: versions after the newest received, without the matrices
  // already received.
  v1::WatchPolicyRequest req = request;
  std::set<uint64_t> known(req.known_fingerprints().begin(), req.known_fingerprints().end());
  int streak = 0;  // attempts in a row that delivered nothing
  for (int attempt = 1;; ++attempt) {
    if (scope.cancelled()) return scope.cancelled_error();
    grpc::ClientContext ctx;
    if (scope.bounded()) ctx.set_deadline(absl::ToChronoTime(absl::Now() + scope.remaining()));
    if (!scope.Begin(&ctx)) return scope.cancelled_error();
    bool delivered = false, stopped = false;
    grpc::Status status;
    std::unique_ptr<grpc::ClientReaderInterface<v1::GetPolicyResponse>> reader =
        stub_->WatchPolicy(&ctx, req);
    if (reader == nullptr) {
      status = grpc::Status(grpc::StatusCode::INTERNAL, "the stub opened no stream");
    } else {
      v1::GetPolicyResponse resp;
      while (reader->Read(&resp)) {
        delivered = true;
        // The stream's versions increase; a server whose store was replaced starts again from
        // its own latest (the service sends it to a request that is ahead of it).
        req.set_if_newer_than(resp.version());
        if (resp.has_policy() && resp.policy().has_feature_matrices()) {
          const uint64_t fp = resp.policy().feature_map().fingerprint();
          if (known.insert(fp).second) req.add_known_fingerprints(fp);
        }
        if (!on_version(resp)) {
          stopped = true;
          ctx.TryCancel();
          while (reader->Read(&resp)) {
          }
          break;
        }
      }
      status = reader->Finish();
    }
    scope.End(&ctx, attempt);
    if (stopped) return absl::OkStatus();
    if (scope.cancelled()) return scope.cancelled_error();
    streak = delivered ? 0 : streak + 1;
    const absl::StatusCode code = static_cast<absl::StatusCode>(status.error_code());
    if (code == absl::StatusCode::kDeadlineExceeded && scope.bounded()) {
      return absl::DeadlineExceededError(
          absl::StrCat(kMethod, ": the watch's total timeout (",
                       absl::FormatDuration(call.total_timeout), ") has passed"));
    }
    if (code == absl::StatusCode::kUnavailable && (max_attempts == 0 || streak < max_attempts)) {
      const absl::Duration backoff = Backoff(std::max(streak, 1));
      if (backoff < scope.remaining()) {
        if (on_reconnect) {
          on_reconnect(
              absl::UnavailableError(absl::StrCat(
                  kMethod, " (learner at ", options_.address, "): ",
                  delivered ? "the stream broke"
                            : absl::StrCat(Plural(streak, "attempt"), " in a row failed"),
                  ": ", status.error_message())),
              backoff);
        }
        if (!scope.Sleep(backoff)) return scope.cancelled_error();
        continue;
      }
    }
    if (status.ok()) {
      // The service never ends a watch with OK; say so rather than pretend it was asked to.
      return absl::InternalError(absl::StrCat(kMethod, ": the learner at ", options_.address,
                                              " ended the stream without an error"));
    }
    return FinalError(kMethod, status, std::max(streak, 1));
  }
}

absl::StatusOr<v1::ListRolloutsResponse> LearnerClient::ListRollouts(
    const v1::ListRolloutsRequest& request, const CallOptions& call) {
  return Call("ListRollouts", request, call, &v1::Learner::StubInterface::ListRollouts);
}

}  // namespace reps
