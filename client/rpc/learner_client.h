// LearnerClient: the worker's and the CLI's handle on a reps-server (service reps.v1.Learner).
// It owns (or is given) the generated StubInterface, puts a deadline on every attempt, adds the
// bearer token as `authorization` metadata, and retries UNAVAILABLE and DEADLINE_EXCEEDED (and
// nothing else) with exponential backoff and jitter. Every RPC of the service is safe to
// retry: roll-out ids make SubmitRollouts idempotent, CreateExperiment with an identical config
// answers OK, and a retried DeleteExperiment that finds nothing after an attempt whose outcome is
// unknown answers OK (the experiment is gone either way).
//
// Thread safety: every method may be called from any number of threads at once (the channel and
// stub are thread-safe; the jitter generator is guarded by a mutex). Shutdown() cancels running
// attempts and backoff waits; calls made afterwards answer CANCELLED at once.
//
// Jitter randomness: the project's Rng (client/runtime/rng.h), seeded from
// LearnerClientOptions::jitter_seed, or, when that is 0, from the steady clock, the process id
// and the address, so that many workers started together do not retry in lockstep.
#ifndef REPS_CLIENT_RPC_LEARNER_CLIENT_H_
#define REPS_CLIENT_RPC_LEARNER_CLIENT_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <set>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "client/runtime/rng.h"
#include "reps/v1/learner_service.grpc.pb.h"

namespace grpc {
class ClientContext;
class Status;
}  // namespace grpc

namespace reps {

// How failed attempts are retried. Only UNAVAILABLE (server down, restarting or shutting down,
// connection refused) and DEADLINE_EXCEEDED (no answer within the attempt's deadline) are
// retried; every other code is final at once.
struct RetryOptions {
  // Attempts in total, the first one included; 0: unlimited (until the call's total timeout,
  // its Canceller or LearnerClient::Shutdown stops it). Default 5: 0.1 + 0.2 + 0.4 + 0.8 s of
  // backoff, enough to ride out a connection hiccup but not a server restart.
  int max_attempts = 5;
  // Backoff before the second attempt; later ones grow by `multiplier` up to `max_backoff`.
  absl::Duration initial_backoff = absl::Milliseconds(100);
  absl::Duration max_backoff = absl::Seconds(5);
  double multiplier = 2.0;  // >= 1
  // Each backoff d is replaced by a uniform draw from [d (1 - jitter), d (1 + jitter)] (then
  // capped at max_backoff). In [0, 1].
  double jitter = 0.2;

  absl::Status Validate() const;
};

struct LearnerClientOptions {
  // host:port of the server (e.g. 127.0.0.1:50051). Required.
  std::string address;
  // TLS: PEM root certificates that sign the server's certificate, given as a file or inline.
  // At most one of the two; with neither the channel is plain text (demo / loopback only).
  std::string root_cert_file;
  std::string root_cert_pem;
  // TLS only: the name checked against the server certificate instead of the address' host
  // (e.g. "localhost" for a certificate made for that name). Empty: the host.
  std::string tls_server_name;
  // Bearer token sent as `authorization: Bearer <token>` on every call; empty: none.
  std::string token;
  // Deadline of each attempt of a call (a retried call gets a fresh one per attempt).
  absl::Duration rpc_timeout = absl::Seconds(10);
  RetryOptions retry;
  // Keepalive pings on an idle connection every keepalive_time (the server allows one per
  // 10 s), dropped after keepalive_timeout without an answer. Both > 0.
  absl::Duration keepalive_time = absl::Seconds(20);
  absl::Duration keepalive_timeout = absl::Seconds(10);
  // gRPC's own reconnect backoff is capped here (its default of 120 s would leave a worker idle
  // for minutes after a server restart). >= 100 ms.
  absl::Duration max_reconnect_backoff = absl::Seconds(2);
  // Largest message received, bytes, 1 MiB .. 1 GiB. The default is the largest limit a
  // server takes (reps-server --max_message_bytes), so that a client can receive any answer a
  // server sizes to its own limit (before, 64 MiB: reps-cli failed on a 79 MB ListRollouts of a
  // server at 256 MiB). A cap, not an allocation.
  int64_t max_receive_message_bytes = int64_t{1} << 30;
  // Seed of the jitter generator; 0: from the clock, the pid and the address.
  uint64_t jitter_seed = 0;

  absl::Status Validate() const;
};

// A cancellation signal for the calls that carry it (CallOptions::cancel): Cancel() stops their
// backoff waits and cancels their running attempts, which then answer CANCELLED. One Canceller
// may be shared by many calls and threads; it cannot be reset. Thread-safe.
class Canceller {
 public:
  Canceller() = default;
  Canceller(const Canceller&) = delete;
  Canceller& operator=(const Canceller&) = delete;

  void Cancel();
  bool cancelled() const { return cancelled_.load(std::memory_order_acquire); }

 private:
  friend class LearnerClient;
  // Registers a running attempt's context; false (and not registered) if already cancelled.
  bool Register(grpc::ClientContext* ctx);
  void Unregister(grpc::ClientContext* ctx);

  std::atomic<bool> cancelled_{false};
  absl::Mutex mu_;
  std::set<grpc::ClientContext*> active_ ABSL_GUARDED_BY(mu_);
};

// Per-call overrides.
struct CallOptions {
  // Deadline of each attempt; ZeroDuration: LearnerClientOptions::rpc_timeout.
  absl::Duration timeout = absl::ZeroDuration();
  // Total attempts; -1: RetryOptions::max_attempts; 0: unlimited.
  int max_attempts = -1;
  // The whole call, backoffs included, ends by this much time after it starts (the last
  // attempt's deadline is shortened to fit). Infinite: no bound beyond the attempts.
  absl::Duration total_timeout = absl::InfiniteDuration();
  // Optional; not owned; must outlive the call.
  Canceller* cancel = nullptr;
};

// Counters for logs and tests.
struct LearnerClientStats {
  int64_t calls = 0;     // calls made (each counts once however many attempts it took)
  int64_t attempts = 0;  // attempts sent
  int64_t retries = 0;   // attempts after a retryable failure
};

class LearnerClient {
 public:
  // Waits up to the given duration (backoff); returns false when interrupted by cancellation
  // (`cancelled()` says whether to stop). Injected by tests to record the backoffs without
  // sleeping.
  using Sleeper = std::function<bool(absl::Duration, const std::function<bool()>& cancelled)>;

  // Validates the options, reads the root certificates and creates the channel (no RPC: the
  // connection is made by the first call). InvalidArgument naming the option otherwise.
  static absl::StatusOr<std::unique_ptr<LearnerClient>> Connect(const LearnerClientOptions& options);

  // Wraps a given stub (tests pass a fake). The options' channel fields are ignored; address is
  // used in messages only. `sleeper` null: a real, interruptible wait.
  static absl::StatusOr<std::unique_ptr<LearnerClient>> FromStub(
      std::shared_ptr<v1::Learner::StubInterface> stub, const LearnerClientOptions& options,
      Sleeper sleeper = nullptr);

  ~LearnerClient();  // Shutdown()

  LearnerClient(const LearnerClient&) = delete;
  LearnerClient& operator=(const LearnerClient&) = delete;

  // The service's RPCs (see learner_service.proto). Errors keep the server's code; the message
  // names the RPC and the address, and for a server that cannot be reached says so plainly.
  absl::StatusOr<v1::CreateExperimentResponse> CreateExperiment(const v1::ExperimentConfig& config,
                                                                const CallOptions& call = {});
  absl::StatusOr<v1::GetExperimentResponse> GetExperiment(const std::string& experiment,
                                                          const CallOptions& call = {});
  absl::StatusOr<v1::ListExperimentsResponse> ListExperiments(const CallOptions& call = {});
  absl::Status DeleteExperiment(const std::string& experiment, const CallOptions& call = {});
  absl::StatusOr<v1::SubmitRolloutsResponse> SubmitRollouts(const v1::SubmitRolloutsRequest& request,
                                                            const CallOptions& call = {});
  absl::StatusOr<v1::GetPolicyResponse> GetPolicy(const v1::GetPolicyRequest& request,
                                                  const CallOptions& call = {});
  absl::StatusOr<v1::SubmitAndGetPolicyResponse> SubmitAndGetPolicy(
      const v1::SubmitAndGetPolicyRequest& request, const CallOptions& call = {});
  absl::StatusOr<v1::GetStatusResponse> GetStatus(const v1::GetStatusRequest& request,
                                                  const CallOptions& call = {});
  absl::StatusOr<v1::ListRolloutsResponse> ListRollouts(const v1::ListRolloutsRequest& request,
                                                        const CallOptions& call = {});

  // WatchPolicy, the server stream of policy versions. Calls `on_version` with each answer as it
  // arrives, on the calling thread: the newest version each time one is published (versions
  // published while the handler runs or the stream is down arrive as the newest of them only),
  // in increasing order, never one twice. Returns when
  //   - on_version returns false: OK (the stream is cancelled);
  //   - `call.cancel` or Shutdown() stops it: CANCELLED;
  //   - the server ends it with a code that is not retried: NOT_FOUND once the experiment is
  //     deleted (INVALID_ARGUMENT "does not exist" if that happened while the stream was down),
  //     INVALID_ARGUMENT for a bad request (an unknown experiment, a negative if_newer_than),
  //     UNAUTHENTICATED, ... (the message names the RPC and the address);
  //   - call.total_timeout has passed since the call started: DEADLINE_EXCEEDED (UNAVAILABLE if
  //     the stream was down and the next reconnect would not fit in the time left).
  // A stream that breaks with UNAVAILABLE (the server restarts or shuts down, the connection is
  // lost or cannot be made) is reopened after the usual backoff, asking for the versions newer
  // than the newest one received and listing the fingerprints whose matrices already arrived,
  // so no version is delivered twice and no matrix is sent again. call.max_attempts (or
  // RetryOptions::max_attempts) bounds the attempts in a row that deliver nothing (a stream
  // that delivered and then broke is always reopened): after the last one the call answers
  // UNAVAILABLE; 0: reconnect until stopped. `on_reconnect`, when set, is told each such error
  // and the backoff before the next attempt (for logs). The stream has no per-attempt deadline
  // (call.timeout is not used): it lasts until stopped.
  using PolicyVersionHandler = std::function<bool(const v1::GetPolicyResponse&)>;
  using ReconnectHandler = std::function<void(const absl::Status& error, absl::Duration backoff)>;
  absl::Status WatchPolicy(const v1::WatchPolicyRequest& request,
                           const PolicyVersionHandler& on_version, const CallOptions& call = {},
                           const ReconnectHandler& on_reconnect = nullptr);

  // Cancels running attempts and backoff waits of every call; later calls answer CANCELLED.
  // Idempotent.
  void Shutdown();
  bool is_shut_down() const { return root_.cancelled(); }

  const std::string& address() const { return options_.address; }
  const LearnerClientOptions& options() const { return options_; }
  LearnerClientStats stats() const;

  // The backoff before attempt `attempt` + 1 (attempt >= 1 failed), jitter included. Exposed
  // for tests; draws from the jitter generator.
  absl::Duration Backoff(int attempt);

 private:
  LearnerClient(std::shared_ptr<v1::Learner::StubInterface> stub, LearnerClientOptions options,
                Sleeper sleeper, std::shared_ptr<grpc::Channel> channel = nullptr);

  // One call's state across its attempts (learner_client.cc): the total timeout on the steady
  // clock, cancellation by Shutdown() or CallOptions::cancel, and each attempt's context.
  class CallScope;

  template <typename Request, typename Response>
  absl::StatusOr<Response> Call(
      const char* method, const Request& request, const CallOptions& call,
      grpc::Status (v1::Learner::StubInterface::*rpc)(grpc::ClientContext*, const Request&,
                                                       Response*),
      int* attempts_out = nullptr);
  // The error of a call that will not be retried again: for UNAVAILABLE, that the learner
  // cannot be reached; otherwise the server's code and message. Both name the RPC, the address
  // and the attempts.
  absl::Status FinalError(const char* method, const grpc::Status& status, int attempts) const;
  // Why a channel could not connect, for FinalError: nothing listens at the address, or
  // something does and TLS does not match (which flag each side needs).
  std::string ConnectFailureHint() const;
  // The backoff wait; false when cancelled (by Shutdown or `cancel`).
  bool Sleep(absl::Duration d, Canceller* cancel);

  const LearnerClientOptions options_;
  const std::shared_ptr<v1::Learner::StubInterface> stub_;
  // The channel of Connect() (null for FromStub): whether a failure was the transport's.
  const std::shared_ptr<grpc::Channel> channel_;
  const Sleeper sleeper_;
  Canceller root_;  // Shutdown()

  mutable absl::Mutex mu_;
  Rng jitter_rng_ ABSL_GUARDED_BY(mu_);
  LearnerClientStats stats_ ABSL_GUARDED_BY(mu_);
};

// True for the codes a call retries: UNAVAILABLE and DEADLINE_EXCEEDED.
bool IsRetryable(absl::StatusCode code);

}  // namespace reps

#endif  // REPS_CLIENT_RPC_LEARNER_CLIENT_H_
