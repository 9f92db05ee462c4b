#include "server/service/learner_service.h"

#include <algorithm>
#include <vector>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/runtime/status_macros.h"

namespace reps {

void RpcStats::Record(const std::string& method, absl::StatusCode code, absl::Duration latency) {
  absl::MutexLock lock(&mu_);
  ++calls_[{method, static_cast<int>(code)}];
  seconds_[method] += absl::ToDoubleSeconds(latency);
}

std::string RpcStats::Render() {
  absl::MutexLock lock(&mu_);
  std::string out =
      "# HELP reps_rpc_calls_total Finished RPCs by method and status code.\n"
      "# TYPE reps_rpc_calls_total counter\n";
  for (const auto& [key, n] : calls_) {
    absl::StrAppend(&out, "reps_rpc_calls_total{method=\"", key.first, "\",code=\"",
                    absl::StatusCodeToString(static_cast<absl::StatusCode>(key.second)), "\"} ", n,
                    "\n");
  }
  absl::StrAppend(&out,
                  "# HELP reps_rpc_seconds_total Wall time spent in RPCs by method.\n"
                  "# TYPE reps_rpc_seconds_total counter\n");
  for (const auto& [method, s] : seconds_) {
    absl::StrAppend(&out, "reps_rpc_seconds_total{method=\"", method, "\"} ", s, "\n");
  }
  return out;
}

std::string ShortenMessage(absl::string_view message, size_t max_bytes) {
  if (message.size() <= max_bytes) return std::string(message);
  // The head names the field, the tail says what was expected; the middle is usually the value
  // a client sent. Cuts fall on UTF-8 character boundaries.
  // A UTF-8 character has at most 3 continuation bytes; invalid input is cut anywhere.
  const auto boundary = [&](size_t i) {
    for (int k = 0; k < 3 && i > 0 && (static_cast<unsigned char>(message[i]) & 0xC0) == 0x80;
         ++k) {
      --i;
    }
    return i;
  };
  const size_t head = boundary(max_bytes * 2 / 3);
  const size_t tail_start = std::max(head, boundary(message.size() - max_bytes / 4));
  return absl::StrCat(message.substr(0, head), " [... ", tail_start - head, " bytes left out ...] ",
                      message.substr(tail_start));
}

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  // absl::StatusCode mirrors the gRPC codes value for value. The message travels in a header,
  // which gRPC limits (8 KiB by default): one that echoes a 20 000-character id or name reached
  // the client as RESOURCE_EXHAUSTED "received initial metadata size exceeds limit" instead.
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()),
                      ShortenMessage(status.message(), kMaxStatusMessageBytes));
}

bool LearnerServiceImpl::Drain(absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  draining_ = true;
  const auto idle = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return in_flight_ == 0; };
  return mu_.AwaitWithTimeout(absl::Condition(&idle), timeout);
}

grpc::Status LearnerServiceImpl::Handle(grpc::ServerContext* ctx, const char* method, Role role,
                                        const std::function<absl::Status()>& body) {
  const absl::Time start = absl::Now();
  {
    absl::MutexLock lock(&mu_);
    if (draining_) {
      stats_->Record(method, absl::StatusCode::kUnavailable, absl::ZeroDuration());
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down");
    }
    ++in_flight_;
  }
  absl::Cleanup done = [this] {
    absl::MutexLock lock(&mu_);
    --in_flight_;
  };
  std::string authorization;
  const auto& md = ctx->client_metadata();
  auto it = md.find("authorization");
  if (it != md.end()) authorization.assign(it->second.data(), it->second.size());
  absl::Status status = auth_->Authorize(authorization, role, method).status();
  if (status.ok()) status = body();
  stats_->Record(method, status.code(), absl::Now() - start);
  return ToGrpcStatus(status);
}

grpc::Status LearnerServiceImpl::CreateExperiment(grpc::ServerContext* ctx,
                                                  const v1::CreateExperimentRequest* req,
                                                  v1::CreateExperimentResponse* resp) {
  return Handle(ctx, "CreateExperiment", Role::kAdmin, [&]() -> absl::Status {
    if (!req->has_config()) return absl::InvalidArgumentError("config is missing");
    ASSIGN_OR_RETURN(*resp, manager_->CreateExperiment(req->config()));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::GetExperiment(grpc::ServerContext* ctx,
                                               const v1::GetExperimentRequest* req,
                                               v1::GetExperimentResponse* resp) {
  return Handle(ctx, "GetExperiment", Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*resp, manager_->GetExperiment(req->experiment()));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::ListExperiments(grpc::ServerContext* ctx,
                                                 const v1::ListExperimentsRequest*,
                                                 v1::ListExperimentsResponse* resp) {
  return Handle(ctx, "ListExperiments", Role::kWorker, [&]() -> absl::Status {
    *resp = manager_->ListExperiments();
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::DeleteExperiment(grpc::ServerContext* ctx,
                                                  const v1::DeleteExperimentRequest* req,
                                                  v1::DeleteExperimentResponse*) {
  return Handle(ctx, "DeleteExperiment", Role::kAdmin,
                [&]() { return manager_->DeleteExperiment(req->experiment()); });
}

grpc::Status LearnerServiceImpl::SubmitRollouts(grpc::ServerContext* ctx,
                                                const v1::SubmitRolloutsRequest* req,
                                                v1::SubmitRolloutsResponse* resp) {
  return Handle(ctx, "SubmitRollouts", Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*resp, manager_->SubmitRollouts(*req));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::GetPolicy(grpc::ServerContext* ctx,
                                           const v1::GetPolicyRequest* req,
                                           v1::GetPolicyResponse* resp) {
  return Handle(ctx, "GetPolicy", Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*resp, manager_->GetPolicy(*req));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::WatchPolicy(grpc::ServerContext* ctx,
                                             const v1::WatchPolicyRequest* req,
                                             grpc::ServerWriter<v1::GetPolicyResponse>* writer) {
  return Handle(ctx, "WatchPolicy", Role::kWorker, [&]() -> absl::Status {
    RETURN_IF_ERROR(CheckPolicyQuery(req->if_newer_than(), req->worker_id()));
    {
      absl::MutexLock lock(&mu_);
      if (watch_streams_ >= max_watch_streams_) {
        return absl::ResourceExhaustedError(
            absl::StrCat(max_watch_streams_,
                         " WatchPolicy streams are open, the server's limit "
                         "(--max_watch_streams); close one, or poll GetPolicy"));
      }
      ++watch_streams_;
    }
    absl::Cleanup release = [this] {
      absl::MutexLock lock(&mu_);
      --watch_streams_;
    };
    ASSIGN_OR_RETURN(std::unique_ptr<PolicyWatch> watch, manager_->Watch(req->experiment()));
    std::vector<uint64_t> known(req->known_fingerprints().begin(),
                                req->known_fingerprints().end());
    int64_t after = req->if_newer_than();
    while (!ctx->IsCancelled()) {
      ASSIGN_OR_RETURN(std::shared_ptr<const PolicySnapshot> snap,
                       watch->Next(after, absl::Now() + watch_poll_));
      if (snap == nullptr) continue;
      v1::GetPolicyResponse resp;
      watch->Fill(*snap, req->worker_id(), req->regenerates_feature_maps(), &known, &resp);
      if (!writer->Write(resp)) return absl::CancelledError("the client closed the stream");
      after = snap->version();
    }
    return absl::CancelledError("the client cancelled the stream");
  });
}

grpc::Status LearnerServiceImpl::SubmitAndGetPolicy(grpc::ServerContext* ctx,
                                                    const v1::SubmitAndGetPolicyRequest* req,
                                                    v1::SubmitAndGetPolicyResponse* resp) {
  return Handle(ctx, "SubmitAndGetPolicy", Role::kWorker, [&]() -> absl::Status {
    const std::string& experiment = req->submit().experiment();
    if (!req->policy().experiment().empty() && req->policy().experiment() != experiment) {
      return absl::InvalidArgumentError(
          absl::StrCat("policy.experiment '", req->policy().experiment(),
                       "' differs from submit.experiment '", experiment, "'; leave it empty"));
    }
    // The whole request is checked before anything is stored.
    RETURN_IF_ERROR(
        CheckPolicyQuery(req->policy().if_newer_than(), req->policy().worker_id(), "policy."));
    ASSIGN_OR_RETURN(*resp->mutable_submit(), manager_->SubmitRollouts(req->submit(), "submit."));
    v1::GetPolicyRequest get = req->policy();
    get.set_experiment(experiment);
    ASSIGN_OR_RETURN(*resp->mutable_policy(), manager_->GetPolicy(get, "policy."));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::GetStatus(grpc::ServerContext* ctx,
                                           const v1::GetStatusRequest* req,
                                           v1::GetStatusResponse* resp) {
  return Handle(ctx, "GetStatus", Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*resp, manager_->GetStatus(*req));
    return absl::OkStatus();
  });
}

grpc::Status LearnerServiceImpl::ListRollouts(grpc::ServerContext* ctx,
                                              const v1::ListRolloutsRequest* req,
                                              v1::ListRolloutsResponse* resp) {
  return Handle(ctx, "ListRollouts", Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*resp, manager_->ListRollouts(*req));
    return absl::OkStatus();
  });
}

}  // namespace reps
