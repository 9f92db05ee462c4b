// The client library against a fake stub (tests/client/rpc_fake_stub.h): LearnerClient's
// retries (the right codes only, exponential backoff with bounded jitter, attempt limits,
// deadlines on every attempt, cancellation), the policy cache (if_newer_than, regenerated
// feature maps, refusals keep the held policy) and the uploader (batching, no duplicates over
// retries and lost answers, bounded blocking queue, refusals isolated, Close()).
#include <algorithm>
#include <atomic>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "client/rpc/convert.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/rollout_uploader.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/client/rpc_fake_stub.h"

namespace reps {
namespace {

using ::testing::Each;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing_util::FakeLearnerStub;

// Waits (bounded) until `done` holds: a guard against hangs, not a timing assertion.
template <typename F>
bool WaitFor(F done, absl::Duration timeout = absl::Seconds(30)) {
  const absl::Time end = absl::Now() + timeout;
  while (!done()) {
    if (absl::Now() > end) return false;
    absl::SleepFor(absl::Milliseconds(1));
  }
  return true;
}

LearnerClientOptions FakeOptions() {
  LearnerClientOptions o;
  o.address = "fake:1";
  o.jitter_seed = 42;
  return o;
}

// A client on the fake whose backoffs are recorded instead of slept.
struct Harness {
  std::shared_ptr<FakeLearnerStub> stub = std::make_shared<FakeLearnerStub>();
  std::vector<absl::Duration> backoffs;
  std::unique_ptr<LearnerClient> client;

  explicit Harness(LearnerClientOptions o = FakeOptions(), bool record_sleeps = true) {
    LearnerClient::Sleeper sleeper;
    if (record_sleeps) {
      sleeper = [this](absl::Duration d, const std::function<bool()>&) {
        absl::MutexLock lock(&mu);
        backoffs.push_back(d);
        return true;
      };
    }
    client = *LearnerClient::FromStub(stub, o, sleeper);
  }
  absl::Mutex mu;
};

TEST(LearnerClientTest, RetriesUnavailableAndDeadlineExceededThenSucceeds) {
  Harness h;
  h.stub->FailNext("GetStatus", {grpc::StatusCode::UNAVAILABLE,
                                 grpc::StatusCode::DEADLINE_EXCEEDED});
  absl::StatusOr<v1::GetStatusResponse> r = h.client->GetStatus({});
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(h.stub->Calls("GetStatus"), 3);
  EXPECT_EQ(h.backoffs.size(), 2u);
  EXPECT_EQ(h.client->stats().attempts, 3);
  EXPECT_EQ(h.client->stats().retries, 2);
  EXPECT_EQ(h.client->stats().calls, 1);
}

TEST(LearnerClientTest, DoesNotRetryOtherCodes) {
  for (grpc::StatusCode code :
       {grpc::StatusCode::INVALID_ARGUMENT, grpc::StatusCode::NOT_FOUND,
        grpc::StatusCode::PERMISSION_DENIED, grpc::StatusCode::UNAUTHENTICATED,
        grpc::StatusCode::ALREADY_EXISTS, grpc::StatusCode::FAILED_PRECONDITION,
        grpc::StatusCode::RESOURCE_EXHAUSTED, grpc::StatusCode::INTERNAL,
        grpc::StatusCode::UNIMPLEMENTED, grpc::StatusCode::CANCELLED}) {
    Harness h;
    h.stub->FailNext("ListExperiments", {code});
    absl::StatusOr<v1::ListExperimentsResponse> r = h.client->ListExperiments();
    EXPECT_EQ(static_cast<int>(r.status().code()), static_cast<int>(code));
    EXPECT_EQ(h.stub->Calls("ListExperiments"), 1) << "code " << code;
    EXPECT_TRUE(h.backoffs.empty());
    EXPECT_THAT(std::string(r.status().message()), HasSubstr("ListExperiments"));
    EXPECT_THAT(std::string(r.status().message()), HasSubstr("fake:1"));
  }
}

TEST(LearnerClientTest, GivesUpAfterMaxAttemptsNamingTheAddress) {
  LearnerClientOptions o = FakeOptions();
  o.retry.max_attempts = 3;
  Harness h(o);
  h.stub->FailAlways("GetExperiment", grpc::StatusCode::UNAVAILABLE);
  absl::StatusOr<v1::GetExperimentResponse> r = h.client->GetExperiment("x");
  EXPECT_EQ(r.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(h.stub->Calls("GetExperiment"), 3);
  EXPECT_THAT(std::string(r.status().message()),
              HasSubstr("cannot reach the learner at fake:1 (is reps-server running there?) "
                        "after 3 attempts"));
  // A per-call limit overrides the client's.
  CallOptions once;
  once.max_attempts = 1;
  EXPECT_FALSE(h.client->GetExperiment("x", once).ok());
  EXPECT_EQ(h.stub->Calls("GetExperiment"), 4);
}

TEST(LearnerClientTest, BackoffGrowsExponentiallyUpToTheCapWithBoundedJitter) {
  LearnerClientOptions o = FakeOptions();
  o.retry.initial_backoff = absl::Milliseconds(100);
  o.retry.max_backoff = absl::Seconds(1);
  o.retry.multiplier = 2.0;
  o.retry.jitter = 0.0;
  {
    Harness h(o);
    EXPECT_EQ(h.client->Backoff(1), absl::Milliseconds(100));
    EXPECT_EQ(h.client->Backoff(2), absl::Milliseconds(200));
    EXPECT_EQ(h.client->Backoff(3), absl::Milliseconds(400));
    EXPECT_EQ(h.client->Backoff(4), absl::Milliseconds(800));
    EXPECT_EQ(h.client->Backoff(5), absl::Seconds(1));
    EXPECT_EQ(h.client->Backoff(50), absl::Seconds(1));
  }
  o.retry.jitter = 0.25;
  Harness h(o);
  std::set<int64_t> distinct;
  for (int i = 0; i < 200; ++i) {
    const absl::Duration d = h.client->Backoff(2);
    EXPECT_GE(d, absl::Milliseconds(150));
    EXPECT_LE(d, absl::Milliseconds(250));
    distinct.insert(absl::ToInt64Microseconds(d));
    EXPECT_LE(h.client->Backoff(10), absl::Seconds(1));
  }
  EXPECT_GT(distinct.size(), 100u);  // jittered, not constant
  // The recorded sleeps of a retried call follow the same schedule.
  o.retry.jitter = 0.0;
  Harness g(o);
  g.stub->FailNext("GetStatus", {grpc::StatusCode::UNAVAILABLE, grpc::StatusCode::UNAVAILABLE,
                                 grpc::StatusCode::UNAVAILABLE});
  ASSERT_TRUE(g.client->GetStatus({}).ok());
  EXPECT_THAT(g.backoffs, ElementsAre(absl::Milliseconds(100), absl::Milliseconds(200),
                                      absl::Milliseconds(400)));
}

TEST(LearnerClientTest, EveryAttemptCarriesADeadline) {
  LearnerClientOptions o = FakeOptions();
  o.rpc_timeout = absl::Seconds(7);
  Harness h(o);
  h.stub->FailNext("SubmitRollouts", {grpc::StatusCode::UNAVAILABLE});
  const auto before = std::chrono::system_clock::now();
  v1::SubmitRolloutsRequest req;
  ASSERT_TRUE(h.client->SubmitRollouts(req).ok());
  CallOptions longer;
  longer.timeout = absl::Seconds(40);
  ASSERT_TRUE(h.client->GetStatus({}, longer).ok());
  const auto after = std::chrono::system_clock::now();
  std::vector<FakeLearnerStub::Call> log = h.stub->CallLog();
  ASSERT_EQ(log.size(), 3u);
  for (const FakeLearnerStub::Call& c : log) {
    const absl::Duration limit = c.method == "GetStatus" ? absl::Seconds(40) : absl::Seconds(7);
    EXPECT_LE(c.deadline, after + absl::ToChronoSeconds(limit)) << c.method;
    EXPECT_GE(c.deadline, before + absl::ToChronoSeconds(limit)) << c.method;
  }
}

TEST(LearnerClientTest, ShutdownInterruptsUnlimitedRetriesAndLaterCallsAnswerCancelled) {
  LearnerClientOptions o = FakeOptions();
  o.retry.max_attempts = 0;  // unlimited
  o.retry.initial_backoff = absl::Milliseconds(5);
  o.retry.max_backoff = absl::Milliseconds(50);
  Harness h(o, /*record_sleeps=*/false);
  h.stub->FailAlways("GetPolicy", grpc::StatusCode::UNAVAILABLE);
  absl::Status result;
  std::thread caller([&] { result = h.client->GetPolicy({}).status(); });
  ASSERT_TRUE(WaitFor([&] { return h.stub->Calls("GetPolicy") >= 3; }));
  h.client->Shutdown();
  caller.join();
  EXPECT_EQ(result.code(), absl::StatusCode::kCancelled);
  EXPECT_THAT(std::string(result.message()), HasSubstr("shutting down"));
  const int calls = h.stub->Calls("GetPolicy");
  EXPECT_EQ(h.client->GetStatus({}).status().code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(h.stub->Calls("GetPolicy"), calls);
}

TEST(LearnerClientTest, ACancellerStopsOnlyItsCalls) {
  LearnerClientOptions o = FakeOptions();
  o.retry.max_attempts = 0;
  o.retry.initial_backoff = absl::Milliseconds(5);
  o.retry.max_backoff = absl::Milliseconds(20);
  Harness h(o, /*record_sleeps=*/false);
  h.stub->FailAlways("GetPolicy", grpc::StatusCode::UNAVAILABLE);
  Canceller cancel;
  CallOptions call;
  call.cancel = &cancel;
  absl::Status result;
  std::thread caller([&] { result = h.client->GetPolicy({}, call).status(); });
  ASSERT_TRUE(WaitFor([&] { return h.stub->Calls("GetPolicy") >= 2; }));
  cancel.Cancel();
  caller.join();
  EXPECT_EQ(result.code(), absl::StatusCode::kCancelled);
  EXPECT_TRUE(h.client->GetStatus({}).ok());  // the client itself still works
}

TEST(LearnerClientTest, DeleteWhoseAnswerWasLostIsOkOnTheRetry) {
  Harness h;
  v1::ExperimentConfig c;
  c.set_name("e");
  ASSERT_TRUE(h.client->CreateExperiment(c).ok());
  h.stub->LoseAnswerNext("DeleteExperiment", 1);
  EXPECT_TRUE(h.client->DeleteExperiment("e").ok());
  EXPECT_EQ(h.stub->Calls("DeleteExperiment"), 2);
  // Without a lost answer, NOT_FOUND is reported.
  EXPECT_EQ(h.client->DeleteExperiment("e").code(), absl::StatusCode::kNotFound);
}

TEST(LearnerClientTest, OptionsAreValidatedNamingTheField) {
  LearnerClientOptions o;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("address is empty"));
  o.address = "127.0.0.1:1";
  EXPECT_TRUE(o.Validate().ok());
  // The port as reps-server's --listen reads it (before, gRPC dialled 117636 as 52100 and
  // "abc" as 0); port 0 names no server.
  for (const char* bad : {"127.0.0.1:117636", "127.0.0.1:abc", "127.0.0.1:", "127.0.0.1",
                          "127.0.0.1:+80", "127.0.0.1:0", "[::1:80", "::1"}) {
    o.address = bad;
    EXPECT_THAT(std::string(o.Validate().message()),
                HasSubstr(absl::StrCat("address '", bad, "'")))
        << bad;
  }
  for (const char* good : {"localhost:65535", "[::1]:50051", "learner.lab:50051"}) {
    o.address = good;
    EXPECT_TRUE(o.Validate().ok()) << good;
  }
  o.address = "127.0.0.1:1";
  o.retry.jitter = 2;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("retry.jitter = 2"));
  o.retry = {};
  o.rpc_timeout = absl::ZeroDuration();
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("rpc_timeout = 0"));
  o.rpc_timeout = absl::Seconds(1);
  o.max_receive_message_bytes = 10;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("max_receive_message_bytes = 10"));
  o.max_receive_message_bytes = 64 << 20;
  o.tls_server_name = "localhost";
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("needs TLS"));
  o.tls_server_name = "";
  o.root_cert_file = "/nonexistent/ca.pem";
  absl::StatusOr<std::unique_ptr<LearnerClient>> c = LearnerClient::Connect(o);
  EXPECT_THAT(std::string(c.status().message()),
              HasSubstr("root_cert_file: cannot open '/nonexistent/ca.pem'"));
}

TEST(LearnerClientTest, UnreachableServerSaysWhichAddress) {
  LearnerClientOptions o;
  o.address = "127.0.0.1:1";  // nothing listens on port 1
  o.retry.max_attempts = 2;
  o.retry.initial_backoff = absl::Milliseconds(1);
  o.retry.max_backoff = absl::Milliseconds(2);
  o.rpc_timeout = absl::Seconds(5);
  absl::StatusOr<std::unique_ptr<LearnerClient>> c = LearnerClient::Connect(o);
  ASSERT_TRUE(c.ok()) << c.status();
  absl::Status s = (*c)->ListExperiments().status();
  EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(std::string(s.message()), HasSubstr("cannot reach the learner at 127.0.0.1:1"));
}

// --- PolicyCache ---

ActionBounds Bounds() {
  ActionBounds b;
  b.low = Eigen::VectorXd::Constant(1, -2);
  b.high = Eigen::VectorXd::Constant(1, 2);
  return b;
}

v1::Policy ExploratoryProto(int64_t version = 1) {
  v1::Policy p;
  PolicyToProto(*GaussianPolicy::Exploratory(2, Bounds(), 1.5), {"exp", version, 0, 0}, false,
                &p);
  return p;
}

GaussianPolicy FeaturePolicy(uint64_t seed) {
  FeatureMap map = *FeatureMap::Create({{true, false}, {0.7, 1.3}, 8, seed});
  Eigen::MatrixXd w(8, 1);
  for (int i = 0; i < 8; ++i) w(i, 0) = 0.1 * (i - 3);
  Eigen::MatrixXd f = Eigen::MatrixXd::Identity(8, 8) * 0.2;
  return *GaussianPolicy::Create(map, w, f, 0.3, Bounds());
}

TEST(PolicyCacheTest, FetchesOnceThenAsksOnlyForNewerVersions) {
  Harness h;
  h.stub->Publish(ExploratoryProto(1));
  PolicyCache cache(h.client.get(), {"exp", "w7", 2, 1});
  EXPECT_EQ(cache.current(), nullptr);
  EXPECT_EQ(cache.version(), 0);
  absl::StatusOr<bool> changed = cache.Refresh();
  ASSERT_TRUE(changed.ok()) << changed.status();
  EXPECT_TRUE(*changed);
  ASSERT_NE(cache.current(), nullptr);
  EXPECT_TRUE(cache.current()->exploratory);
  EXPECT_EQ(cache.version(), 1);
  EXPECT_FALSE(*cache.Refresh());  // unchanged: no payload
  std::vector<v1::GetPolicyRequest> reqs = h.stub->PolicyRequests();
  ASSERT_EQ(reqs.size(), 2u);
  EXPECT_EQ(reqs[0].if_newer_than(), 0);
  EXPECT_EQ(reqs[1].if_newer_than(), 1);
  for (const v1::GetPolicyRequest& r : reqs) {
    EXPECT_EQ(r.experiment(), "exp");
    EXPECT_EQ(r.worker_id(), "w7");
    EXPECT_TRUE(r.regenerates_feature_maps());
  }
  EXPECT_EQ(cache.installs(), 1);
}

TEST(PolicyCacheTest, ANewVersionIsRebuiltFromItsSpecAndActsLikeTheOriginal) {
  Harness h;
  h.stub->Publish(ExploratoryProto(1));
  PolicyCache cache(h.client.get(), {"exp", "w", 2, 1});
  ASSERT_TRUE(cache.Refresh().ok());
  const GaussianPolicy original = FeaturePolicy(5);
  v1::Policy p;
  PolicyToProto(original, {"exp", 2, 1, 0}, /*include_feature_matrices=*/false, &p);
  ASSERT_EQ(p.feature_matrices().omega_size(), 0);  // Omega is not shipped
  h.stub->Publish(p);
  std::shared_ptr<const CachedPolicy> old = cache.current();
  ASSERT_TRUE(*cache.Refresh());
  std::shared_ptr<const CachedPolicy> now = cache.current();
  EXPECT_EQ(now->version, 2);
  EXPECT_EQ(now->iteration, 1);
  EXPECT_FALSE(now->exploratory);
  EXPECT_EQ(now->fingerprint, original.features().fingerprint());
  EXPECT_EQ(old->version, 1);  // a holder of the old version keeps it
  for (double theta : {-1.0, 0.0, 0.4, 3.0}) {
    Eigen::Vector2d s(theta, 0.5 * theta);
    EXPECT_EQ(now->policy.Mean(s)(0), original.Mean(s)(0));  // bit for bit
    EXPECT_EQ(now->policy.Variance(s), original.Variance(s));
  }
}

TEST(PolicyCacheTest, RefusesAMismatchedFingerprintAndKeepsTheHeldPolicy) {
  Harness h;
  h.stub->Publish(ExploratoryProto(1));
  PolicyCache cache(h.client.get(), {"exp", "w", 2, 1});
  ASSERT_TRUE(cache.Refresh().ok());
  v1::Policy p;
  PolicyToProto(FeaturePolicy(5), {"exp", 2, 1, 0}, false, &p);
  p.mutable_feature_map()->set_fingerprint(p.feature_map().fingerprint() ^ 1);
  h.stub->Publish(p);
  absl::StatusOr<bool> r = cache.Refresh();
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("policy version 2 of 'exp'"));
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("fingerprint"));
  EXPECT_EQ(cache.version(), 1);
}

TEST(PolicyCacheTest, RefusesAPolicyForAnotherLayoutOrExperiment) {
  Harness h;
  h.stub->Publish(ExploratoryProto(1));
  PolicyCache wrong_dims(h.client.get(), {"exp", "w", 3, 1});
  absl::StatusOr<bool> r = wrong_dims.Refresh();
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("this worker observes 3"));
  EXPECT_EQ(wrong_dims.current(), nullptr);
  PolicyCache other(h.client.get(), {"other", "w", 2, 1});
  EXPECT_THAT(std::string(other.Refresh().status().message()),
              HasSubstr("policy.experiment is 'exp', expected 'other'"));
}

TEST(PolicyCacheTest, AnUnreachableServerKeepsTheHeldPolicy) {
  LearnerClientOptions o = FakeOptions();
  o.retry.max_attempts = 2;
  Harness h(o);
  h.stub->Publish(ExploratoryProto(1));
  PolicyCache cache(h.client.get(), {"exp", "w", 2, 1});
  ASSERT_TRUE(cache.Refresh().ok());
  h.stub->FailAlways("GetPolicy", grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(cache.Refresh().status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(cache.version(), 1);
  ASSERT_NE(cache.current(), nullptr);
}

// --- RolloutUploader ---

Rollout MakeRollout(const std::string& id, int steps = 5) {
  Rollout r;
  r.id = id;
  r.worker_id = "w";
  r.policy_version = 1;
  r.observations = Eigen::MatrixXd::Constant(steps + 1, 2, 0.5);
  r.actions = Eigen::MatrixXd::Constant(steps, 1, 0.25);
  r.rewards = Eigen::VectorXd::Constant(steps, -1.0);
  r.clipped.assign(steps, 0);
  return r;
}

LearnerClientOptions QuickRetries() {
  LearnerClientOptions o = FakeOptions();
  o.retry.max_attempts = 2;
  o.retry.initial_backoff = absl::Milliseconds(1);
  o.retry.max_backoff = absl::Milliseconds(2);
  return o;
}

RolloutUploaderOptions UploaderOptions(int capacity = 64, int batch = 8) {
  RolloutUploaderOptions u;
  u.experiment = "exp";
  u.queue_capacity = capacity;
  u.max_batch_rollouts = batch;
  return u;
}

TEST(RolloutUploaderTest, BatchesAndAcknowledgesEveryRollout) {
  Harness h(QuickRetries(), false);
  RolloutUploader up(h.client.get(), UploaderOptions(64, 8));
  std::vector<std::string> ids;
  for (int i = 0; i < 30; ++i) {
    ids.push_back(absl::StrCat("r", i));
    ASSERT_TRUE(up.Enqueue(MakeRollout(ids.back()), 0, absl::Seconds(10)).ok());
  }
  ASSERT_TRUE(up.Flush(absl::Seconds(30)).ok());
  EXPECT_EQ(h.stub->StoredIds(), ids);  // in order, each once
  for (int size : h.stub->BatchSizes()) EXPECT_LE(size, 8);
  RolloutUploaderStats s = up.stats();
  EXPECT_EQ(s.enqueued, 30);
  EXPECT_EQ(s.accepted, 30);
  EXPECT_EQ(s.duplicates, 0);
  EXPECT_EQ(s.refused, 0);
  EXPECT_EQ(up.Close(absl::Seconds(1)), 0);
}

TEST(RolloutUploaderTest, RetriesTransientFailuresAndLostAnswersWithoutDuplicates) {
  Harness h(QuickRetries(), false);
  // Two answers lost after the batch was stored, then an outage longer than the client's two
  // attempts (so the uploader's own rounds are needed).
  h.stub->LoseAnswerNext("SubmitRollouts", 2);
  h.stub->FailNext("SubmitRollouts",
                   std::vector<grpc::StatusCode>(7, grpc::StatusCode::UNAVAILABLE));
  RolloutUploaderOptions o = UploaderOptions(64, 4);
  // Batches of exactly 4 (the counts below depend on the first batch's size): the uploader
  // waits for 4 instead of sending what a descheduled test thread has queued within 2 ms.
  o.linger = absl::Seconds(10);
  RolloutUploader up(h.client.get(), o);
  std::vector<std::string> ids;
  for (int i = 0; i < 12; ++i) {
    ids.push_back(absl::StrCat("id-", i));
    ASSERT_TRUE(up.Enqueue(MakeRollout(ids.back()), 0, absl::Seconds(10)).ok());
  }
  ASSERT_TRUE(up.Flush(absl::Seconds(30)).ok());
  std::vector<std::string> stored = h.stub->StoredIds();
  EXPECT_EQ(std::set<std::string>(stored.begin(), stored.end()),
            std::set<std::string>(ids.begin(), ids.end()));
  EXPECT_EQ(stored.size(), ids.size());  // each stored once
  RolloutUploaderStats s = up.stats();
  // Every roll-out is acknowledged once: as new, or as a duplicate when the answer to the call
  // that stored it was lost (the first batch of 4, whose answer was lost twice).
  EXPECT_EQ(s.accepted + s.duplicates, 12);
  EXPECT_EQ(s.duplicates, 4);
  EXPECT_EQ(h.stub->Duplicates(), 8);  // the two resubmits of that batch
  EXPECT_GT(s.failed_rounds, 0);
  EXPECT_EQ(s.refused, 0);
  EXPECT_THAT(h.stub->BatchSizes(), Each(4));
}

// InterruptFlush ends a Flush that waits now (CANCELLED), and leaves the queue sending: the robot
// bridge's stop bounds its upload in flight with it.
TEST(RolloutUploaderTest, InterruptFlushEndsAWaitingFlushAndLeavesTheQueue) {
  Harness h(QuickRetries(), false);
  h.stub->FailAlways("SubmitRollouts", grpc::StatusCode::UNAVAILABLE);
  RolloutUploader up(h.client.get(), UploaderOptions(64, 4));
  ASSERT_TRUE(up.Enqueue(MakeRollout("waiting"), 0, absl::Seconds(10)).ok());
  std::atomic<bool> returned{false};
  absl::Status flushed;
  std::thread t([&] {
    flushed = up.Flush(absl::Seconds(60));  // a regression fails (DEADLINE_EXCEEDED), not hangs
    returned = true;
  });
  // Until the flush is waiting (an interrupt before it starts is not its): liveness only.
  for (int i = 0; i < 3000 && !returned; ++i) {
    up.InterruptFlush();
    absl::SleepFor(absl::Milliseconds(10));
  }
  t.join();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kCancelled) << flushed;
  EXPECT_THAT(std::string(flushed.message()), HasSubstr("flush interrupted with 1 roll-outs"));
  const RolloutUploaderStats s = up.stats();
  EXPECT_EQ(s.queued + s.in_flight, 1);
  // A later flush waits as usual (here: runs out its time).
  EXPECT_EQ(up.Flush(absl::Milliseconds(50)).code(), absl::StatusCode::kDeadlineExceeded);
  up.Close(absl::ZeroDuration());
}

TEST(RolloutUploaderTest, AFullQueueBlocksTheProducerThenTimesOut) {
  Harness h(QuickRetries(), false);
  h.stub->SetSubmitGate(true);  // the server holds every SubmitRollouts
  RolloutUploader up(h.client.get(), UploaderOptions(/*capacity=*/3, /*batch=*/1));
  ASSERT_TRUE(up.Enqueue(MakeRollout("a"), 0, absl::Seconds(10)).ok());
  ASSERT_TRUE(WaitFor([&] { return h.stub->SubmitWaiting(); }));  // "a" is in flight
  for (const char* id : {"b", "c", "d"}) {
    ASSERT_TRUE(up.Enqueue(MakeRollout(id), 0, absl::Seconds(10)).ok());
  }
  absl::Status full = up.Enqueue(MakeRollout("e"), 0, absl::Milliseconds(20));
  EXPECT_EQ(full.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(std::string(full.message()), HasSubstr("upload queue full (3 roll-outs)"));
  EXPECT_EQ(up.stats().queued, 3);
  // A producer blocked on the full queue proceeds once the server answers again.
  absl::Status later;
  std::thread producer([&] { later = up.Enqueue(MakeRollout("e"), 0, absl::Seconds(30)); });
  h.stub->SetSubmitGate(false);
  producer.join();
  EXPECT_TRUE(later.ok()) << later;
  ASSERT_TRUE(up.Flush(absl::Seconds(30)).ok());
  EXPECT_THAT(h.stub->StoredIds(), ElementsAre("a", "b", "c", "d", "e"));
}

TEST(RolloutUploaderTest, ARefusedRolloutDoesNotTakeItsBatchDown) {
  Harness h(QuickRetries(), false);
  h.stub->RefuseId("bad");
  RolloutUploaderOptions o = UploaderOptions(64, 16);
  o.linger = absl::Seconds(5);  // wait for the whole batch (ends early when 16 are queued...)
  o.max_batch_rollouts = 5;     // ... which the 5 below are
  RolloutUploader up(h.client.get(), o);
  for (const char* id : {"a", "b", "bad", "c", "d"}) {
    ASSERT_TRUE(up.Enqueue(MakeRollout(id), 0, absl::Seconds(10)).ok());
  }
  ASSERT_TRUE(up.Flush(absl::Seconds(30)).ok());
  EXPECT_THAT(h.stub->StoredIds(), ElementsAre("a", "b", "c", "d"));
  RolloutUploaderStats s = up.stats();
  EXPECT_EQ(s.accepted, 4);
  EXPECT_EQ(s.refused, 1);
  EXPECT_THAT(s.last_error, HasSubstr("id 'bad'"));
}

TEST(RolloutUploaderTest, CloseGivesUpAfterTheDrainWhenTheServerIsDown) {
  Harness h(QuickRetries(), false);
  h.stub->FailAlways("SubmitRollouts", grpc::StatusCode::UNAVAILABLE);
  RolloutUploader up(h.client.get(), UploaderOptions(64, 2));
  for (int i = 0; i < 5; ++i) {
    ASSERT_TRUE(up.Enqueue(MakeRollout(absl::StrCat("r", i)), 0, absl::Seconds(10)).ok());
  }
  ASSERT_TRUE(WaitFor([&] { return up.stats().failed_rounds >= 1; }));
  EXPECT_TRUE(up.stats().retrying);
  EXPECT_THAT(up.stats().last_error, HasSubstr("cannot reach the learner at fake:1"));
  EXPECT_EQ(up.Close(absl::Milliseconds(20)), 5);
  EXPECT_EQ(up.stats().unsent, 5);
  EXPECT_EQ(up.Close(absl::Milliseconds(20)), 5);  // idempotent
  EXPECT_EQ(up.Enqueue(MakeRollout("late"), 0, absl::Seconds(1)).code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(RolloutUploaderTest, CloseDrainsWhatIsQueued) {
  Harness h(QuickRetries(), false);
  RolloutUploader up(h.client.get(), UploaderOptions(64, 3));
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(up.Enqueue(MakeRollout(absl::StrCat("r", i)), 0, absl::Seconds(10)).ok());
  }
  EXPECT_EQ(up.Close(absl::Seconds(30)), 0);
  EXPECT_EQ(h.stub->StoredIds().size(), 10u);
}

TEST(RolloutUploaderTest, RefusesRolloutsWithoutIdAndInvalidOptions) {
  Harness h(QuickRetries(), false);
  RolloutUploader up(h.client.get(), UploaderOptions());
  EXPECT_THAT(std::string(up.Enqueue(MakeRollout(""), 0, absl::Seconds(1)).message()),
              HasSubstr("rollout.id is empty"));
  RolloutUploaderOptions bad = UploaderOptions(0);
  RolloutUploader invalid(h.client.get(), bad);
  EXPECT_THAT(std::string(invalid.Enqueue(MakeRollout("x"), 0, absl::Seconds(1)).message()),
              HasSubstr("queue_capacity = 0"));
}

}  // namespace
}  // namespace reps
