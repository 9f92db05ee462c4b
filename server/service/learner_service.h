// The gRPC face of the experiment manager: reps.v1.Learner (proto/reps/v1/learner_service.proto).
// Each handler authorises the call (worker or admin role, auth.h), hands the request to the
// ExperimentManager and maps its absl::Status to the gRPC status of the same code. WatchPolicy
// streams new versions and re-checks for cancellation every `watch_poll`; each open stream holds
// one of the server's threads, so at most `max_watch_streams` are open at once (a further one is
// refused with RESOURCE_EXHAUSTED), and the unary calls workers make keep threads. Per-method call
// counts and latencies are kept for the Prometheus page. Thread-safe (gRPC's sync server calls
// handlers concurrently); the manager and authenticator must outlive the service.
#ifndef REPS_SERVER_SERVICE_LEARNER_SERVICE_H_
#define REPS_SERVER_SERVICE_LEARNER_SERVICE_H_

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "server/service/auth.h"
#include "server/service/experiment_manager.h"

namespace reps {

// Call counts by (method, status code) and latency sums by method.
class RpcStats {
 public:
  void Record(const std::string& method, absl::StatusCode code, absl::Duration latency);
  std::string Render();  // Prometheus text

 private:
  absl::Mutex mu_;
  std::map<std::pair<std::string, int>, int64_t> calls_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, double> seconds_ ABSL_GUARDED_BY(mu_);
};

// Longest status message sent (gRPC carries it in a header of at most 8 KiB by default).
inline constexpr size_t kMaxStatusMessageBytes = 2048;
// `message` if it has at most max_bytes bytes; else its head and tail with the number of bytes
// left out between them, in at most about max_bytes + 40 bytes.
std::string ShortenMessage(absl::string_view message, size_t max_bytes);
// The same code; the message shortened to kMaxStatusMessageBytes.
grpc::Status ToGrpcStatus(const absl::Status& status);

class LearnerServiceImpl final : public v1::Learner::Service {
 public:
  LearnerServiceImpl(ExperimentManager* manager, const TokenAuthenticator* auth, RpcStats* stats,
                     absl::Duration watch_poll, int max_watch_streams)
      : manager_(manager),
        auth_(auth),
        stats_(stats),
        watch_poll_(watch_poll),
        max_watch_streams_(max_watch_streams) {}

  grpc::Status CreateExperiment(grpc::ServerContext* ctx, const v1::CreateExperimentRequest* req,
                                v1::CreateExperimentResponse* resp) override;
  grpc::Status GetExperiment(grpc::ServerContext* ctx, const v1::GetExperimentRequest* req,
                             v1::GetExperimentResponse* resp) override;
  grpc::Status ListExperiments(grpc::ServerContext* ctx, const v1::ListExperimentsRequest* req,
                               v1::ListExperimentsResponse* resp) override;
  grpc::Status DeleteExperiment(grpc::ServerContext* ctx, const v1::DeleteExperimentRequest* req,
                                v1::DeleteExperimentResponse* resp) override;
  grpc::Status SubmitRollouts(grpc::ServerContext* ctx, const v1::SubmitRolloutsRequest* req,
                              v1::SubmitRolloutsResponse* resp) override;
  grpc::Status GetPolicy(grpc::ServerContext* ctx, const v1::GetPolicyRequest* req,
                         v1::GetPolicyResponse* resp) override;
  grpc::Status WatchPolicy(grpc::ServerContext* ctx, const v1::WatchPolicyRequest* req,
                           grpc::ServerWriter<v1::GetPolicyResponse>* writer) override;
  grpc::Status SubmitAndGetPolicy(grpc::ServerContext* ctx,
                                  const v1::SubmitAndGetPolicyRequest* req,
                                  v1::SubmitAndGetPolicyResponse* resp) override;
  grpc::Status GetStatus(grpc::ServerContext* ctx, const v1::GetStatusRequest* req,
                         v1::GetStatusResponse* resp) override;
  grpc::Status ListRollouts(grpc::ServerContext* ctx, const v1::ListRolloutsRequest* req,
                            v1::ListRolloutsResponse* resp) override;

  // Refuses new calls (UNAVAILABLE) and waits up to `timeout` for the calls in progress to
  // finish. Returns true if none is left. (gRPC's own Shutdown deadline also waits for idle
  // client connections, so the server drains here first and then shuts gRPC down at once.)
  bool Drain(absl::Duration timeout);

 private:
  // Authorises, runs `body`, records the outcome.
  grpc::Status Handle(grpc::ServerContext* ctx, const char* method, Role role,
                      const std::function<absl::Status()>& body);

  ExperimentManager* const manager_;
  const TokenAuthenticator* const auth_;
  RpcStats* const stats_;
  const absl::Duration watch_poll_;
  const int max_watch_streams_;

  absl::Mutex mu_;
  int in_flight_ ABSL_GUARDED_BY(mu_) = 0;
  int watch_streams_ ABSL_GUARDED_BY(mu_) = 0;  // WatchPolicy streams open now
  bool draining_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_LEARNER_SERVICE_H_
