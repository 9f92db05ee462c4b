// A fake reps.v1.Learner stub for the client library's unit tests: an in-memory learner (one
// experiment store keyed by name, roll-out ids with duplicate detection, a published policy)
// behind the generated StubInterface, with scripted failures: FailNext() answers the next calls
// of a method with given codes before doing anything, LoseAnswerNext() performs the call and
// then answers UNAVAILABLE (an answer lost on the way back), and a gate holds SubmitRollouts.
// Records every call's deadline. Thread-safe (one mutex); the async interface is not faked.
#ifndef REPS_TESTS_CLIENT_RPC_FAKE_STUB_H_
#define REPS_TESTS_CLIENT_RPC_FAKE_STUB_H_

#include <chrono>
#include <deque>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "reps/v1/learner_service.grpc.pb.h"

namespace reps {
namespace testing_util {

class FakeLearnerStub : public v1::Learner::StubInterface {
 public:
  struct Call {
    std::string method;
    std::chrono::system_clock::time_point deadline;
    std::chrono::system_clock::time_point at;
  };

  // The next calls of `method` (e.g. "SubmitRollouts") answer these codes, in order.
  void FailNext(const std::string& method, std::vector<grpc::StatusCode> codes) {
    absl::MutexLock lock(&mu_);
    for (grpc::StatusCode c : codes) fail_[method].push_back(c);
  }
  // Every call of `method` fails with `code` until cleared (OK clears).
  void FailAlways(const std::string& method, grpc::StatusCode code) {
    absl::MutexLock lock(&mu_);
    if (code == grpc::StatusCode::OK) {
      fail_always_.erase(method);
    } else {
      fail_always_[method] = code;
    }
  }
  // The next `n` calls of `method` take effect and then answer UNAVAILABLE.
  void LoseAnswerNext(const std::string& method, int n) {
    absl::MutexLock lock(&mu_);
    lose_[method] += n;
  }
  // While closed, SubmitRollouts waits (bounded: 60 s) before doing anything.
  void SetSubmitGate(bool closed) {
    absl::MutexLock lock(&mu_);
    gate_closed_ = closed;
  }
  // SubmitRollouts refuses (INVALID_ARGUMENT) any batch holding this id.
  void RefuseId(const std::string& id) {
    absl::MutexLock lock(&mu_);
    refused_ids_.insert(id);
  }
  // Acts like a learner for paced workers: after every `per_update` new roll-outs the
  // published policy's version goes up by one; SubmitRollouts and GetStatus report the
  // roll-outs still needed (rollouts_until_update). 0: off.
  void SetLearner(int per_update) {
    absl::MutexLock lock(&mu_);
    per_update_ = per_update;
  }
  // The latest policy GetPolicy serves (its version is policy.version()).
  void Publish(const v1::Policy& policy) {
    absl::MutexLock lock(&mu_);
    policy_ = policy;
  }

  int Calls(const std::string& method) const {
    absl::MutexLock lock(&mu_);
    int n = 0;
    for (const Call& c : calls_) n += c.method == method ? 1 : 0;
    return n;
  }
  std::vector<Call> CallLog() const {
    absl::MutexLock lock(&mu_);
    return calls_;
  }
  // Every id stored, in arrival order (each once).
  std::vector<std::string> StoredIds() const {
    absl::MutexLock lock(&mu_);
    return stored_order_;
  }
  // Every roll-out stored (its first copy), in arrival order.
  std::vector<v1::Rollout> StoredRollouts() const {
    absl::MutexLock lock(&mu_);
    return stored_rollouts_;
  }
  int Duplicates() const {
    absl::MutexLock lock(&mu_);
    return duplicates_;
  }
  std::vector<int> BatchSizes() const {
    absl::MutexLock lock(&mu_);
    return batch_sizes_;
  }
  std::vector<v1::GetPolicyRequest> PolicyRequests() const {
    absl::MutexLock lock(&mu_);
    return policy_requests_;
  }
  bool SubmitWaiting() const {
    absl::MutexLock lock(&mu_);
    return submit_waiting_ > 0;
  }

  // --- StubInterface ---
  grpc::Status CreateExperiment(grpc::ClientContext* ctx, const v1::CreateExperimentRequest& req,
                                v1::CreateExperimentResponse* resp) override {
    return Handle("CreateExperiment", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      const std::string& name = req.config().name();
      if (experiments_.count(name) != 0) {
        if (experiments_[name].SerializeAsString() != req.config().SerializeAsString()) {
          return grpc::Status(grpc::StatusCode::ALREADY_EXISTS, "different config");
        }
        resp->set_created(false);
      } else {
        experiments_[name] = req.config();
        resp->set_created(true);
      }
      *resp->mutable_config() = req.config();
      return grpc::Status::OK;
    });
  }
  grpc::Status GetExperiment(grpc::ClientContext* ctx, const v1::GetExperimentRequest& req,
                             v1::GetExperimentResponse* resp) override {
    return Handle("GetExperiment", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      auto it = experiments_.find(req.experiment());
      if (it == experiments_.end()) {
        return grpc::Status(grpc::StatusCode::NOT_FOUND,
                            absl::StrCat("experiment '", req.experiment(), "' does not exist"));
      }
      *resp->mutable_config() = it->second;
      return grpc::Status::OK;
    });
  }
  grpc::Status ListExperiments(grpc::ClientContext* ctx, const v1::ListExperimentsRequest&,
                               v1::ListExperimentsResponse* resp) override {
    return Handle("ListExperiments", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      for (const auto& [name, config] : experiments_) {
        *resp->add_experiments()->mutable_config() = config;
      }
      return grpc::Status::OK;
    });
  }
  grpc::Status DeleteExperiment(grpc::ClientContext* ctx, const v1::DeleteExperimentRequest& req,
                                v1::DeleteExperimentResponse*) override {
    return Handle("DeleteExperiment", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      if (experiments_.erase(req.experiment()) == 0) {
        return grpc::Status(grpc::StatusCode::NOT_FOUND,
                            absl::StrCat("experiment '", req.experiment(), "' does not exist"));
      }
      return grpc::Status::OK;
    });
  }
  grpc::Status SubmitRollouts(grpc::ClientContext* ctx, const v1::SubmitRolloutsRequest& req,
                              v1::SubmitRolloutsResponse* resp) override {
    {
      absl::MutexLock lock(&mu_);
      ++submit_waiting_;
      const auto open = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return !gate_closed_; };
      mu_.AwaitWithTimeout(absl::Condition(&open), absl::Seconds(60));
      --submit_waiting_;
    }
    return Handle("SubmitRollouts", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      for (int i = 0; i < req.rollouts_size(); ++i) {
        if (refused_ids_.count(req.rollouts(i).id()) != 0) {
          return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                              absl::StrCat("rollouts[", i, "] (id '", req.rollouts(i).id(),
                                           "'): refused by the fake"));
        }
      }
      batch_sizes_.push_back(req.rollouts_size());
      for (const v1::Rollout& r : req.rollouts()) {
        if (stored_.insert(r.id()).second) {
          stored_order_.push_back(r.id());
          stored_rollouts_.push_back(r);
          resp->set_accepted(resp->accepted() + 1);
        } else {
          ++duplicates_;
          resp->add_duplicate_ids(r.id());
        }
      }
      if (per_update_ > 0) {
        since_update_ += static_cast<int>(resp->accepted());
        while (since_update_ >= per_update_) {
          since_update_ -= per_update_;
          policy_.set_version(policy_.version() + 1);
          policy_.set_iteration(++iteration_);
        }
        resp->set_rollouts_until_update(per_update_ - since_update_);
      }
      resp->set_latest_policy_version(policy_.version());
      return grpc::Status::OK;
    });
  }
  grpc::Status GetPolicy(grpc::ClientContext* ctx, const v1::GetPolicyRequest& req,
                         v1::GetPolicyResponse* resp) override {
    return Handle("GetPolicy", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      policy_requests_.push_back(req);
      if (policy_.version() == 0) {
        return grpc::Status(grpc::StatusCode::NOT_FOUND, "no policy published");
      }
      resp->set_version(policy_.version());
      if (policy_.version() != req.if_newer_than()) *resp->mutable_policy() = policy_;
      return grpc::Status::OK;
    });
  }
  grpc::Status SubmitAndGetPolicy(grpc::ClientContext* ctx,
                                  const v1::SubmitAndGetPolicyRequest&,
                                  v1::SubmitAndGetPolicyResponse*) override {
    return Handle("SubmitAndGetPolicy", ctx, [&]() {
      return grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "not faked");
    });
  }
  grpc::Status GetStatus(grpc::ClientContext* ctx, const v1::GetStatusRequest& req,
                         v1::GetStatusResponse* resp) override {
    return Handle("GetStatus", ctx, [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      v1::ExperimentStatus* s = resp->add_experiments();
      s->set_experiment(req.experiment());
      s->set_rollouts_total(static_cast<int64_t>(stored_.size()));
      s->set_policy_version(policy_.version());
      s->set_iteration(iteration_);
      if (per_update_ > 0) s->set_rollouts_until_update(per_update_ - since_update_);
      return grpc::Status::OK;
    });
  }
  grpc::Status ListRollouts(grpc::ClientContext* ctx, const v1::ListRolloutsRequest&,
                            v1::ListRolloutsResponse*) override {
    return Handle("ListRollouts", ctx, [&]() {
      return grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "not faked");
    });
  }

 private:
  template <typename F>
  grpc::Status Handle(const std::string& method, grpc::ClientContext* ctx, F body) {
    absl::MutexLock lock(&mu_);
    calls_.push_back({method, ctx->deadline(), std::chrono::system_clock::now()});
    auto always = fail_always_.find(method);
    if (always != fail_always_.end()) {
      return grpc::Status(always->second, absl::StrCat("fake: ", method, " always fails"));
    }
    std::deque<grpc::StatusCode>& next = fail_[method];
    if (!next.empty()) {
      const grpc::StatusCode code = next.front();
      next.pop_front();
      if (code != grpc::StatusCode::OK) {
        return grpc::Status(code, absl::StrCat("fake: scripted failure of ", method));
      }
    }
    grpc::Status s = body();
    if (s.ok() && lose_[method] > 0) {
      --lose_[method];
      return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                          absl::StrCat("fake: ", method, " took effect but the answer was lost"));
    }
    return s;
  }

  // The async API is not used by LearnerClient.
  grpc::ClientAsyncResponseReaderInterface<v1::CreateExperimentResponse>* AsyncCreateExperimentRaw(
      grpc::ClientContext*, const v1::CreateExperimentRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::CreateExperimentResponse>*
  PrepareAsyncCreateExperimentRaw(grpc::ClientContext*, const v1::CreateExperimentRequest&,
                                  grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetExperimentResponse>* AsyncGetExperimentRaw(
      grpc::ClientContext*, const v1::GetExperimentRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetExperimentResponse>* PrepareAsyncGetExperimentRaw(
      grpc::ClientContext*, const v1::GetExperimentRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::ListExperimentsResponse>* AsyncListExperimentsRaw(
      grpc::ClientContext*, const v1::ListExperimentsRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::ListExperimentsResponse>*
  PrepareAsyncListExperimentsRaw(grpc::ClientContext*, const v1::ListExperimentsRequest&,
                                 grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::DeleteExperimentResponse>* AsyncDeleteExperimentRaw(
      grpc::ClientContext*, const v1::DeleteExperimentRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::DeleteExperimentResponse>*
  PrepareAsyncDeleteExperimentRaw(grpc::ClientContext*, const v1::DeleteExperimentRequest&,
                                  grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::SubmitRolloutsResponse>* AsyncSubmitRolloutsRaw(
      grpc::ClientContext*, const v1::SubmitRolloutsRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::SubmitRolloutsResponse>*
  PrepareAsyncSubmitRolloutsRaw(grpc::ClientContext*, const v1::SubmitRolloutsRequest&,
                                grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetPolicyResponse>* AsyncGetPolicyRaw(
      grpc::ClientContext*, const v1::GetPolicyRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetPolicyResponse>* PrepareAsyncGetPolicyRaw(
      grpc::ClientContext*, const v1::GetPolicyRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientReaderInterface<v1::GetPolicyResponse>* WatchPolicyRaw(
      grpc::ClientContext*, const v1::WatchPolicyRequest&) override {
    return nullptr;
  }
  grpc::ClientAsyncReaderInterface<v1::GetPolicyResponse>* AsyncWatchPolicyRaw(
      grpc::ClientContext*, const v1::WatchPolicyRequest&, grpc::CompletionQueue*,
      void*) override {
    return nullptr;
  }
  grpc::ClientAsyncReaderInterface<v1::GetPolicyResponse>* PrepareAsyncWatchPolicyRaw(
      grpc::ClientContext*, const v1::WatchPolicyRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::SubmitAndGetPolicyResponse>*
  AsyncSubmitAndGetPolicyRaw(grpc::ClientContext*, const v1::SubmitAndGetPolicyRequest&,
                             grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::SubmitAndGetPolicyResponse>*
  PrepareAsyncSubmitAndGetPolicyRaw(grpc::ClientContext*, const v1::SubmitAndGetPolicyRequest&,
                                    grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetStatusResponse>* AsyncGetStatusRaw(
      grpc::ClientContext*, const v1::GetStatusRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::GetStatusResponse>* PrepareAsyncGetStatusRaw(
      grpc::ClientContext*, const v1::GetStatusRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::ListRolloutsResponse>* AsyncListRolloutsRaw(
      grpc::ClientContext*, const v1::ListRolloutsRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }
  grpc::ClientAsyncResponseReaderInterface<v1::ListRolloutsResponse>* PrepareAsyncListRolloutsRaw(
      grpc::ClientContext*, const v1::ListRolloutsRequest&, grpc::CompletionQueue*) override {
    return nullptr;
  }

  mutable absl::Mutex mu_;
  std::vector<Call> calls_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, std::deque<grpc::StatusCode>> fail_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, grpc::StatusCode> fail_always_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, int> lose_ ABSL_GUARDED_BY(mu_);
  bool gate_closed_ ABSL_GUARDED_BY(mu_) = false;
  int submit_waiting_ ABSL_GUARDED_BY(mu_) = 0;
  std::set<std::string> refused_ids_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, v1::ExperimentConfig> experiments_ ABSL_GUARDED_BY(mu_);
  std::set<std::string> stored_ ABSL_GUARDED_BY(mu_);
  std::vector<std::string> stored_order_ ABSL_GUARDED_BY(mu_);
  std::vector<v1::Rollout> stored_rollouts_ ABSL_GUARDED_BY(mu_);
  int duplicates_ ABSL_GUARDED_BY(mu_) = 0;
  std::vector<int> batch_sizes_ ABSL_GUARDED_BY(mu_);
  std::vector<v1::GetPolicyRequest> policy_requests_ ABSL_GUARDED_BY(mu_);
  v1::Policy policy_ ABSL_GUARDED_BY(mu_);
  int per_update_ ABSL_GUARDED_BY(mu_) = 0;
  int since_update_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t iteration_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace testing_util
}  // namespace reps

#endif  // REPS_TESTS_CLIENT_RPC_FAKE_STUB_H_
