// Service benchmarks on loopback, server and clients in one process (the targets on 2
// cores in brackets):
//   BM_GetPolicyUnchanged/threads:8   GetPolicy with an unchanged version, 8 clients on their own
//                                     channels (>= 5,000 calls/s: items_per_second)
//   BM_SubmitRobotRollouts            batches of 10 robot-size roll-outs (50 steps x 601 floats),
//                                     durable in SQLite before the answer (>= 200 roll-outs/s)
//   BM_UpdateToWatcher                from the acknowledgement of the roll-out that completes an
//                                     update batch to the new version arriving on a WatchPolicy
//                                     stream, minus the learner's own time (service overhead)
//   BM_GetPolicyP99DuringUpdate       GetPolicy p99 while an update keeps a core busy, against the
//                                     idle p99 (ratio <= 3)
//   BM_UpdateToWatcherPendulum        the same with the real learner on the pendulum (Sec. 3.5,
//                                     500 features, window 30): overhead as a share of the update
//   BM_InsertKeepingData/N            the store alone: a batch of 10 roll-outs into an experiment
//                                     with keep_rollout_data = 30 and N roll-outs stored before
//                                     (their data pruned); the time should not grow with N
// Apart from the last, the learner is the test fake (tests/service/fake_updater.h), so the
// numbers are the service's; the CPU-burning fake stands in for a learner update.
#include <algorithm>
#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "benchmark/benchmark.h"
#include "grpcpp/grpcpp.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "server/service/learner_server.h"
#include "server/service/rollout_store.h"
#include "server/service/logging.h"
#include "tests/service/fake_updater.h"
#include "tests/service/test_util.h"
#ifdef REPS_HAVE_LEARNER
#include "client/rpc/convert.h"
#include "server/service/experiment_config.h"
#include "server/service/learner_updater.h"
#include "sim/pendulum.h"
#include "sim/rollout_loop.h"
#endif

namespace reps {
namespace {

using testing_util::ExploratoryPolicyProto;
using testing_util::FakeFactory;
using testing_util::FakeLearnerState;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;

constexpr int kClients = 8;

std::unique_ptr<grpc::ClientContext> Ctx() {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  return ctx;
}

struct Fixture {
  Fixture() {
    SetLogSink([](const std::string&) {});  // keep benchmark output readable
    fake = std::make_shared<FakeLearnerState>();
    LearnerServerOptions options;
    options.listen_address = "127.0.0.1:0";
    options.data_dir = dir.File("data");
    options.watch_poll = absl::Milliseconds(100);
    options.manager.idle_poll = absl::Milliseconds(100);
    server = *LearnerServer::Start(options, FakeFactory(fake));
    for (int i = 0; i < kClients; ++i) {
      grpc::ChannelArguments args;
      args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection per client
      args.SetMaxReceiveMessageSize(64 << 20);
      stubs.push_back(v1::Learner::NewStub(grpc::CreateCustomChannel(
          server->address(), grpc::InsecureChannelCredentials(), args)));
    }
    Create(SmallConfig("small", /*initial=*/10000, 10, 30));
    v1::ExperimentConfig robot = SmallConfig("robot", 10000, 10, 30);
    robot.mutable_observation()->set_dim(601);
    robot.mutable_observation()->clear_periodic_dims();
    robot.set_max_rollout_steps(50);
    Create(robot);
    Create(SmallConfig("latency", 2, 2, 4));
    Create(SmallConfig("busy", 2, 2, 4));
  }
  void Create(const v1::ExperimentConfig& c) {
    v1::CreateExperimentRequest req;
    *req.mutable_config() = c;
    v1::CreateExperimentResponse resp;
    stubs[0]->CreateExperiment(Ctx().get(), req, &resp);
  }
  TempDir dir;
  std::shared_ptr<FakeLearnerState> fake;
  std::unique_ptr<LearnerServer> server;
  std::vector<std::unique_ptr<v1::Learner::Stub>> stubs;
  std::atomic<int64_t> next_id{0};
};

// The shared fixture, made by the first benchmark that needs it; main destroys it after the
// benchmarks (not static destruction, where gRPC may already be gone), which stops its server
// and removes its data directory.
std::atomic<Fixture*> made_fixture{nullptr};

Fixture& F() {
  static Fixture* f = [] {
    auto* made = new Fixture();
    made_fixture = made;
    return made;
  }();
  return *f;
}

void BM_GetPolicyUnchanged(benchmark::State& state) {
  v1::Learner::Stub* stub = F().stubs[state.thread_index() % kClients].get();
  v1::GetPolicyRequest req;
  req.set_experiment("small");
  req.set_if_newer_than(1);
  req.set_worker_id(absl::StrCat("bench-", state.thread_index()));
  for (auto _ : state) {
    v1::GetPolicyResponse resp;
    grpc::Status s = stub->GetPolicy(Ctx().get(), req, &resp);
    if (!s.ok() || resp.has_policy()) state.SkipWithError("GetPolicy failed or sent a payload");
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_GetPolicyUnchanged)->Threads(1)->Threads(kClients)->UseRealTime();

void BM_SubmitRobotRollouts(benchmark::State& state) {
  v1::Learner::Stub* stub = F().stubs[0].get();
  v1::SubmitRolloutsRequest req;
  req.set_experiment("robot");
  for (int i = 0; i < 10; ++i) *req.add_rollouts() = MakeRolloutProto("t", 50, 601, 1);
  for (auto _ : state) {
    for (v1::Rollout& r : *req.mutable_rollouts()) r.set_id(absl::StrCat("r", F().next_id++));
    v1::SubmitRolloutsResponse resp;
    grpc::Status s = stub->SubmitRollouts(Ctx().get(), req, &resp);
    if (!s.ok() || resp.accepted() != 10) state.SkipWithError(s.error_message().c_str());
  }
  state.SetItemsProcessed(state.iterations() * 10);
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(req.ByteSizeLong()));
}
BENCHMARK(BM_SubmitRobotRollouts)->UseRealTime()->Unit(benchmark::kMillisecond);

// The store's insert with keep_rollout_data set: each insert prunes the data of roll-outs that
// fell out of the kept ones. Small roll-outs and no fsync, so the prune's share shows.
void BM_InsertKeepingData(benchmark::State& state) {
  const int64_t stored_before = state.range(0);
  constexpr int kKeep = 30;
  TempDir dir;
  RolloutStoreOptions options;
  options.path = dir.File("store.db");
  options.synchronous_full = false;
  auto store = RolloutStore::Open(options);
  if (!store.ok()) return state.SkipWithError(store.status().ToString().c_str());
  auto experiment = (*store)->CreateExperiment(SmallConfig("keep"),
                                               ExploratoryPolicyProto("keep", 2, 1.0), 1);
  if (!experiment.ok()) return state.SkipWithError(experiment.status().ToString().c_str());
  const int64_t id = experiment->experiment_id;
  int64_t next = 0;
  auto insert = [&](int count) -> absl::Status {
    std::vector<v1::Rollout> batch;
    for (int i = 0; i < count; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("r", next++), 5));
    std::vector<const v1::Rollout*> ptrs;
    for (const v1::Rollout& r : batch) ptrs.push_back(&r);
    return (*store)->InsertRollouts(id, ptrs, 1, kKeep).status();
  };
  while (next < stored_before) {
    if (absl::Status s = insert(1000); !s.ok()) return state.SkipWithError(s.ToString().c_str());
  }
  for (auto _ : state) {
    if (absl::Status s = insert(10); !s.ok()) return state.SkipWithError(s.ToString().c_str());
  }
  state.SetItemsProcessed(state.iterations() * 10);
}
BENCHMARK(BM_InsertKeepingData)->Arg(1000)->Arg(100000)->Unit(benchmark::kMicrosecond);

// A WatchPolicy stream on its own thread that records when each version arrives.
class Watcher {
 public:
  Watcher(v1::Learner::Stub* stub, const std::string& experiment, int64_t after) {
    ctx_.set_deadline(std::chrono::system_clock::now() + std::chrono::hours(1));
    v1::WatchPolicyRequest req;
    req.set_experiment(experiment);
    req.set_if_newer_than(after);
    req.set_regenerates_feature_maps(true);
    reader_ = stub->WatchPolicy(&ctx_, req);
    thread_ = std::thread([this] {
      v1::GetPolicyResponse resp;
      while (reader_->Read(&resp)) {
        absl::MutexLock lock(&mu_);
        version_ = resp.version();
        seen_ = absl::Now();
      }
    });
  }
  ~Watcher() {
    ctx_.TryCancel();
    thread_.join();
    reader_->Finish();
  }
  // Waits for a version > v; returns when it arrived (InfiniteFuture on timeout).
  absl::Time WaitBeyond(int64_t v) {
    absl::MutexLock lock(&mu_);
    const auto arrived = [this, v]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return version_ > v; };
    if (!mu_.AwaitWithTimeout(absl::Condition(&arrived), absl::Seconds(30))) {
      return absl::InfiniteFuture();
    }
    return seen_;
  }

 private:
  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReader<v1::GetPolicyResponse>> reader_;
  std::thread thread_;
  absl::Mutex mu_;
  int64_t version_ ABSL_GUARDED_BY(mu_) = 0;
  absl::Time seen_ ABSL_GUARDED_BY(mu_);
};

int64_t LatestVersion(v1::Learner::Stub* stub, const std::string& experiment,
                      v1::ExperimentStatus* status = nullptr) {
  v1::GetStatusRequest req;
  req.set_experiment(experiment);
  v1::GetStatusResponse resp;
  stub->GetStatus(Ctx().get(), req, &resp);
  if (status != nullptr && resp.experiments_size() > 0) *status = resp.experiments(0);
  return resp.experiments_size() > 0 ? resp.experiments(0).policy_version() : -1;
}

void BM_UpdateToWatcher(benchmark::State& state) {
  v1::Learner::Stub* stub = F().stubs[0].get();
  int64_t version = LatestVersion(stub, "latency");
  Watcher watcher(F().stubs[1].get(), "latency", version);
  double overhead_sum = 0;
  for (auto _ : state) {
    v1::SubmitRolloutsRequest req;
    req.set_experiment("latency");
    for (int i = 0; i < 2; ++i) {
      *req.add_rollouts() = MakeRolloutProto(absl::StrCat("l", F().next_id++), 20);
    }
    v1::SubmitRolloutsResponse resp;
    grpc::Status s = stub->SubmitRollouts(Ctx().get(), req, &resp);
    const absl::Time acked = absl::Now();
    if (!s.ok()) {
      state.SkipWithError(s.error_message().c_str());
      break;
    }
    const absl::Time seen = watcher.WaitBeyond(version);
    if (seen == absl::InfiniteFuture()) {
      state.SkipWithError("no new version within 30 s");
      break;
    }
    v1::ExperimentStatus status;
    version = LatestVersion(stub, "latency", &status);
    const double total = absl::ToDoubleSeconds(seen - acked);
    overhead_sum += total - status.last_update().seconds().total();
    state.SetIterationTime(total);
  }
  state.counters["overhead_ms"] = benchmark::Counter(
      1e3 * overhead_sum / std::max<int64_t>(1, state.iterations()));
}
BENCHMARK(BM_UpdateToWatcher)->UseManualTime()->Unit(benchmark::kMillisecond);

double P99(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(0.99 * (v.size() - 1))];
}

void BM_GetPolicyP99DuringUpdate(benchmark::State& state) {
  v1::Learner::Stub* stub = F().stubs[2].get();
  v1::GetPolicyRequest req;
  req.set_experiment("busy");
  double ratio = 0, idle_p99 = 0, busy_p99 = 0;
  std::size_t idle_calls = 0, busy_calls = 0;
  for (auto _ : state) {
    const int64_t version = LatestVersion(stub, "busy");
    req.set_if_newer_than(version);
    auto timed_call = [&] {
      const absl::Time t0 = absl::Now();
      v1::GetPolicyResponse resp;
      stub->GetPolicy(Ctx().get(), req, &resp);
      return absl::ToDoubleMicroseconds(absl::Now() - t0);
    };
    std::vector<double> idle, busy;
    // Equal 1.5 s windows idle and during the 2 s update, so external load affects both alike.
    const absl::Time idle_end = absl::Now() + absl::Milliseconds(1500);
    while (absl::Now() < idle_end && idle.size() < 20000) idle.push_back(timed_call());
    {
      absl::MutexLock lock(&F().fake->mu);
      F().fake->delay = absl::Seconds(2);
      F().fake->burn_cpu = true;
    }
    v1::SubmitRolloutsRequest submit;
    submit.set_experiment("busy");
    for (int i = 0; i < 2; ++i) {
      *submit.add_rollouts() = MakeRolloutProto(absl::StrCat("b", F().next_id++), 20);
    }
    v1::SubmitRolloutsResponse resp;
    stub->SubmitRollouts(Ctx().get(), submit, &resp);
    testing_util::WaitUntil(
        [&] {
          v1::ExperimentStatus st;
          LatestVersion(stub, "busy", &st);
          return st.update_running();
        },
        absl::Seconds(10));
    const absl::Time end = absl::Now() + absl::Milliseconds(1500);  // inside the 2 s update
    while (absl::Now() < end && busy.size() < 20000) busy.push_back(timed_call());
    {
      absl::MutexLock lock(&F().fake->mu);
      F().fake->delay = absl::ZeroDuration();
      F().fake->burn_cpu = false;
    }
    testing_util::WaitUntil([&] { return LatestVersion(stub, "busy") > version; },
                            absl::Seconds(30));
    idle_calls = idle.size();
    busy_calls = busy.size();
    idle_p99 = P99(idle);
    busy_p99 = P99(busy);
    ratio = busy_p99 / std::max(idle_p99, 1e-9);
  }
  state.counters["idle_p99_us"] = idle_p99;
  state.counters["busy_p99_us"] = busy_p99;
  state.counters["p99_ratio"] = ratio;
  state.counters["calls_idle"] = static_cast<double>(idle_calls);
  state.counters["calls_busy"] = static_cast<double>(busy_calls);
}
BENCHMARK(BM_GetPolicyP99DuringUpdate)->Iterations(1)->Unit(benchmark::kMillisecond);


#ifdef REPS_HAVE_LEARNER
// The real learner on the pendulum: 30 exploratory roll-outs, then per iteration 10 roll-outs
// of the current policy (outside the timing), submitted in one batch that completes an update.
void BM_UpdateToWatcherPendulum(benchmark::State& state) {
  TempDir dir;
  LearnerServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.data_dir = dir.File("data");
  options.manager.idle_poll = absl::Milliseconds(100);
  auto server = LearnerServer::Start(options, LearnerUpdaterFactory());
  if (!server.ok()) {
    state.SkipWithError(std::string(server.status().message()).c_str());
    return;
  }
  auto config = LoadExperimentConfigFile(std::string(REPS_SOURCE_DIR) +
                                         "/deploy/experiments/pendulum.textproto");
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  auto stub = v1::Learner::NewStub(
      grpc::CreateCustomChannel((*server)->address(), grpc::InsecureChannelCredentials(), args));
  {
    v1::CreateExperimentRequest req;
    *req.mutable_config() = *config;
    v1::CreateExperimentResponse resp;
    stub->CreateExperiment(Ctx().get(), req, &resp);
  }
  auto env = Pendulum::Create({});
  Rng rng(11);
  int64_t next = 0;
  auto submit_from = [&](const v1::Policy& policy_msg, int n) {
    absl::StatusOr<GaussianPolicy> policy = PolicyFromProto(policy_msg);
    v1::SubmitRolloutsRequest req;
    req.set_experiment("pendulum");
    for (int i = 0; i < n; ++i) {
      absl::StatusOr<Rollout> r = RunRollout(**env, *policy, rng);
      r->id = absl::StrCat("p", next++);
      r->policy_version = policy_msg.version();
      RolloutToProto(*r, policy_msg.feature_map().fingerprint(), req.add_rollouts());
    }
    return req;
  };
  auto latest = [&] {
    v1::GetPolicyRequest req;
    req.set_experiment("pendulum");
    req.set_regenerates_feature_maps(true);
    v1::GetPolicyResponse resp;
    stub->GetPolicy(Ctx().get(), req, &resp);
    return resp.policy();
  };
  v1::Policy policy = latest();
  double overhead = 0, learner = 0;
  int64_t measured = 0;
  for (auto _ : state) {
    state.PauseTiming();
    const int n = policy.version() == 1 ? static_cast<int>(config->initial_rollouts()) : 10;
    v1::SubmitRolloutsRequest req = submit_from(policy, n);
    Watcher watcher(stub.get(), "pendulum", policy.version());
    v1::ExperimentStatus before;
    LatestVersion(stub.get(), "pendulum", &before);
    state.ResumeTiming();
    v1::SubmitRolloutsResponse resp;
    stub->SubmitRollouts(Ctx().get(), req, &resp);
    const absl::Time acked = absl::Now();
    // An infeasible update publishes nothing: wait for the iteration instead of the version.
    absl::Time seen = absl::InfiniteFuture();
    testing_util::WaitUntil(
        [&] {
          v1::ExperimentStatus st;
          LatestVersion(stub.get(), "pendulum", &st);
          return st.iteration() > before.iteration();
        },
        absl::Seconds(600));
    seen = watcher.WaitBeyond(policy.version());
    v1::ExperimentStatus st;
    LatestVersion(stub.get(), "pendulum", &st);
    const double total = absl::ToDoubleSeconds(
        (seen == absl::InfiniteFuture() ? absl::Now() : seen) - acked);
    state.SetIterationTime(total);
    learner += st.last_update().seconds().total();
    overhead += total - st.last_update().seconds().total();
    ++measured;
    policy = latest();
  }
  state.counters["learner_s"] = learner / std::max<int64_t>(1, measured);
  state.counters["overhead_ms"] = 1e3 * overhead / std::max<int64_t>(1, measured);
  state.counters["overhead_share"] = overhead / std::max(learner, 1e-9);
  (*server)->Shutdown();
}
BENCHMARK(BM_UpdateToWatcherPendulum)->Iterations(3)->UseManualTime()->Unit(benchmark::kMillisecond);
#endif

}  // namespace

void DestroyBenchFixture() { delete made_fixture.exchange(nullptr); }

}  // namespace reps

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  reps::DestroyBenchFixture();
  return 0;
}
