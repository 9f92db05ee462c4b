// LearnerClient::WatchPolicy against a real LearnerServer (fake learner) on a free loopback
// port: each version once and in order, a stop from the handler, a Canceller, a deleted
// experiment, bad requests, an unreachable server, the total timeout, and a server restart in
// the middle of a watch (resumed after the newest version, without matrices it already sent).
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "client/rpc/learner_client.h"
#include "gmock/gmock.h"
#include "google/protobuf/text_format.h"
#include "gtest/gtest.h"
#include "server/service/learner_server.h"
#include "tests/service/fake_updater.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing_util::FakeFactory;
using testing_util::FakeLearnerState;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;

// What a watch has seen, shared with the thread that runs it.
struct Seen {
  absl::Mutex mu;
  std::vector<int64_t> versions ABSL_GUARDED_BY(mu);
  std::vector<bool> with_matrices ABSL_GUARDED_BY(mu);
  std::vector<std::string> reconnects ABSL_GUARDED_BY(mu);
  absl::Time last_reconnect ABSL_GUARDED_BY(mu) = absl::Now();

  void Add(const v1::GetPolicyResponse& r) {
    absl::MutexLock lock(&mu);
    versions.push_back(r.version());
    with_matrices.push_back(r.has_policy() && r.policy().has_feature_matrices());
  }
  // True once `n` versions arrived (waits up to 30 s).
  bool WaitFor(size_t n) {
    absl::MutexLock lock(&mu);
    const auto enough = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu) {
      return versions.size() >= n;
    };
    return mu.AwaitWithTimeout(absl::Condition(&enough), absl::Seconds(30));
  }
  void AddReconnect(const absl::Status& error) {
    absl::MutexLock lock(&mu);
    reconnects.push_back(std::string(error.message()));
    last_reconnect = absl::Now();
  }
  // True once no reconnect was reported for `quiet` (waits up to 30 s).
  bool WaitQuiet(absl::Duration quiet) {
    const absl::Time end = absl::Now() + absl::Seconds(30);
    while (absl::Now() < end) {
      {
        absl::MutexLock lock(&mu);
        if (absl::Now() - last_reconnect >= quiet) return true;
      }
      absl::SleepFor(absl::Milliseconds(20));
    }
    return false;
  }
  std::vector<int64_t> Versions() {
    absl::MutexLock lock(&mu);
    return versions;
  }
};

class WatchTest : public ::testing::Test {
 protected:
  void TearDown() override {
    if (server_) {
      EXPECT_TRUE(server_->Shutdown());
    }
  }

  // `address` empty: a free port (kept for restarts).
  void StartServer(const std::string& address = "",
                   std::vector<std::string> experiment_files = {}) {
    LearnerServerOptions options;
    options.experiment_files = std::move(experiment_files);
    options.data_dir = dir_.File("data");
    options.listen_address = address.empty() ? "127.0.0.1:0" : address;
    options.metrics_port = 0;
    options.watch_poll = absl::Milliseconds(50);
    options.manager.idle_poll = absl::Milliseconds(50);
    auto s = LearnerServer::Start(options, FakeFactory(fake_));
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = std::move(*s);
  }

  std::unique_ptr<LearnerClient> Client(const std::string& address, int max_attempts = 5) {
    LearnerClientOptions o;
    o.address = address;
    o.retry.max_attempts = max_attempts;
    o.retry.initial_backoff = absl::Milliseconds(20);
    o.retry.max_backoff = absl::Milliseconds(200);
    o.jitter_seed = 7;
    o.max_reconnect_backoff = absl::Milliseconds(100);  // gRPC's own, below the retries'
    auto c = LearnerClient::Connect(o);
    EXPECT_TRUE(c.ok()) << c.status();
    return c.ok() ? *std::move(c) : nullptr;
  }

  // Submits `n` roll-outs (ids prefix0..) and so publishes the next version when enough arrived.
  void Submit(LearnerClient& c, const std::string& prefix, int n) {
    v1::SubmitRolloutsRequest req;
    req.set_experiment("a");
    for (int i = 0; i < n; ++i) *req.add_rollouts() = MakeRolloutProto(absl::StrCat(prefix, i), 4);
    auto r = c.SubmitRollouts(req);
    ASSERT_TRUE(r.ok()) << r.status();
  }

  static v1::WatchPolicyRequest Request(int64_t after = 0, const std::string& experiment = "a") {
    v1::WatchPolicyRequest req;
    req.set_experiment(experiment);
    req.set_if_newer_than(after);
    return req;
  }

  // Runs client->WatchPolicy(Request()) on a thread that records into `seen` (versions and
  // reconnect notes) and stops the watch after `stop_after` versions (0: never); the result
  // lands in `result` when the thread ends.
  static std::thread StartWatch(LearnerClient* client, Seen* seen, size_t stop_after,
                                absl::Status* result, CallOptions call = {}) {
    return std::thread([=] {
      *result = client->WatchPolicy(
          Request(),
          [=](const v1::GetPolicyResponse& r) {
            seen->Add(r);
            return stop_after == 0 || seen->Versions().size() < stop_after;
          },
          call, [=](const absl::Status& error, absl::Duration) { seen->AddReconnect(error); });
    });
  }

  TempDir dir_;
  std::shared_ptr<FakeLearnerState> fake_ = std::make_shared<FakeLearnerState>();
  std::unique_ptr<LearnerServer> server_;
};

// A client takes any answer a server may send: its receive limit is the largest limit a server
// accepts (before, clients stopped at 64 MiB while a server could send up to 1 GiB).
TEST(MessageLimitTest, ClientsReceiveWhatTheLargestServerLimitSends) {
  LearnerServerOptions server;
  server.data_dir = "unused";  // Validate only reads the options
  server.max_message_bytes = LearnerClientOptions{}.max_receive_message_bytes;
  EXPECT_TRUE(server.Validate().ok()) << server.Validate();
  server.max_message_bytes += 1;
  EXPECT_FALSE(server.Validate().ok());
}

TEST_F(WatchTest, DeliversEachVersionOnceInOrderAndStopsWhenTheHandlerSaysSo) {
  StartServer();
  auto client = Client(server_->address());
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  Seen seen;
  absl::Status result;
  std::thread watch = StartWatch(client.get(), &seen, 3, &result);
  ASSERT_TRUE(seen.WaitFor(1));  // the current version first
  Submit(*client, "x", 4);       // the first update: version 2
  ASSERT_TRUE(seen.WaitFor(2));
  Submit(*client, "y", 2);  // version 3: the handler stops
  watch.join();
  EXPECT_TRUE(result.ok()) << result;
  EXPECT_THAT(seen.Versions(), ElementsAre(1, 2, 3));
  EXPECT_EQ(client->stats().retries, 0);  // one stream carried all three
  // if_newer_than is honoured: from 2 only version 3 is current.
  std::vector<int64_t> later;
  EXPECT_TRUE(client
                  ->WatchPolicy(Request(2),
                                [&](const v1::GetPolicyResponse& r) {
                                  later.push_back(r.version());
                                  return false;
                                })
                  .ok());
  EXPECT_THAT(later, ElementsAre(3));
}

TEST_F(WatchTest, ResumesAfterAServerRestartFromTheNewestVersionWithoutResendingMatrices) {
  StartServer();
  const std::string address = server_->address();
  auto client = Client(address, /*max_attempts=*/0);
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  Seen seen;
  absl::Status result;
  std::thread watch = StartWatch(client.get(), &seen, 3, &result);
  ASSERT_TRUE(seen.WaitFor(1));
  Submit(*client, "x", 4);
  ASSERT_TRUE(seen.WaitFor(2));
  // The fake learner's n-th update of a process uses bandwidth 1 + n, so the restarted server's
  // first update (version 3) has version 2's feature map: its matrices were sent already.
  ASSERT_TRUE(server_->Shutdown());
  server_.reset();
  absl::SleepFor(absl::Milliseconds(300));  // the watch fails to reconnect meanwhile
  StartServer(address);
  // Let the watch reconnect before version 3 exists (so that a resumed stream asking for
  // everything would get version 2 again): failed attempts are reported within 200 ms of each
  // other here, so a second without one means the stream is open.
  ASSERT_TRUE(seen.WaitQuiet(absl::Seconds(1)));
  Submit(*client, "y", 2);
  watch.join();
  EXPECT_TRUE(result.ok()) << result;
  absl::MutexLock lock(&seen.mu);
  EXPECT_THAT(seen.versions, ElementsAre(1, 2, 3));
  EXPECT_THAT(seen.with_matrices, ElementsAre(true, true, false));
  ASSERT_FALSE(seen.reconnects.empty());
  EXPECT_THAT(seen.reconnects[0], HasSubstr("WatchPolicy"));
  EXPECT_THAT(seen.reconnects[0], HasSubstr(address));
  EXPECT_THAT(seen.reconnects[0], HasSubstr("the stream broke"));
}

TEST_F(WatchTest, AStreamThatDeliveredIsReopenedEvenWithOneAttempt) {
  StartServer();
  const std::string address = server_->address();
  auto client = Client(address, /*max_attempts=*/1);
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  Seen seen;
  absl::Status result;
  std::thread watch = StartWatch(client.get(), &seen, 0, &result);
  ASSERT_TRUE(seen.WaitFor(1));
  ASSERT_TRUE(server_->Shutdown());  // and it stays down
  server_.reset();
  watch.join();
  // The broken stream is reopened once; that attempt delivers nothing and is the one allowed.
  EXPECT_EQ(result.code(), absl::StatusCode::kUnavailable) << result;
  EXPECT_THAT(result.message(), HasSubstr("after 1 attempt:"));
  absl::MutexLock lock(&seen.mu);
  ASSERT_EQ(seen.reconnects.size(), 1u);
  EXPECT_THAT(seen.reconnects[0], HasSubstr("the stream broke"));
}

TEST_F(WatchTest, AServerWithAFreshStoreIsFollowedFromItsLatestVersion) {
  StartServer();
  const std::string address = server_->address();
  auto client = Client(address, /*max_attempts=*/0);
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  Seen seen;
  absl::Status result;
  std::thread watch = StartWatch(client.get(), &seen, 3, &result);
  ASSERT_TRUE(seen.WaitFor(1));
  Submit(*client, "x", 4);
  ASSERT_TRUE(seen.WaitFor(2));  // versions 1 and 2 seen
  ASSERT_TRUE(server_->Shutdown());
  server_.reset();
  ASSERT_EQ(std::system(absl::StrCat("rm -rf '", dir_.File("data"), "'").c_str()), 0);
  // An empty store with the experiment made at start (before it listens, so the watch never
  // finds it missing): it starts again at version 1.
  const std::string config = dir_.File("a.textproto");
  std::string text;
  ASSERT_TRUE(google::protobuf::TextFormat::PrintToString(SmallConfig("a"), &text));
  std::ofstream(config) << text;
  StartServer(address, {config});
  watch.join();
  EXPECT_TRUE(result.ok()) << result;
  EXPECT_THAT(seen.Versions(), ElementsAre(1, 2, 1));  // not a wait for version 3 of the new one
}

TEST_F(WatchTest, ADeletedExperimentEndsTheWatchWithNotFound) {
  StartServer();
  auto client = Client(server_->address());
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  Seen seen;
  absl::Status result;
  std::thread watch = StartWatch(client.get(), &seen, 0, &result);
  ASSERT_TRUE(seen.WaitFor(1));
  ASSERT_TRUE(client->DeleteExperiment("a").ok());
  watch.join();
  EXPECT_EQ(result.code(), absl::StatusCode::kNotFound) << result;
  EXPECT_THAT(result.message(), HasSubstr("WatchPolicy"));
}

TEST_F(WatchTest, ACancellerOrShutdownStopsAWatchThatIsWaiting) {
  StartServer();
  auto client = Client(server_->address());
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  for (bool by_shutdown : {false, true}) {
    SCOPED_TRACE(by_shutdown ? "Shutdown" : "Canceller");
    Seen seen;
    Canceller cancel;
    CallOptions call;
    call.cancel = &cancel;
    absl::Status result;
    std::thread watch = StartWatch(client.get(), &seen, 0, &result, call);
    ASSERT_TRUE(seen.WaitFor(1));
    const absl::Time start = absl::Now();
    if (by_shutdown) {
      client->Shutdown();
    } else {
      cancel.Cancel();
    }
    watch.join();
    EXPECT_EQ(result.code(), absl::StatusCode::kCancelled) << result;
    EXPECT_LT(absl::Now() - start, absl::Seconds(10));  // not a hang until some timeout
    EXPECT_THAT(seen.Versions(), ElementsAre(1));
  }
}

TEST_F(WatchTest, BadRequestsAreRefusedAtOnceWithTheField) {
  StartServer();
  auto client = Client(server_->address());
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  const auto never = [](const v1::GetPolicyResponse&) {
    ADD_FAILURE() << "no version expected";
    return false;
  };
  const int64_t attempts_before = client->stats().attempts;
  absl::Status s = client->WatchPolicy(Request(0, "zzz"), never);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  EXPECT_THAT(s.message(), HasSubstr("experiment 'zzz' does not exist"));
  s = client->WatchPolicy(Request(-1), never);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  EXPECT_THAT(s.message(), HasSubstr("if_newer_than is -1"));
  EXPECT_EQ(client->stats().attempts - attempts_before, 2);  // neither retried
  s = client->WatchPolicy(Request(), nullptr);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("on_version is empty"));
}

TEST_F(WatchTest, AnUnreachableServerIsRetriedMaxAttemptsTimesThenNamed) {
  StartServer();
  const std::string address = server_->address();
  ASSERT_TRUE(server_->Shutdown());
  server_.reset();  // nothing listens there now
  auto client = Client(address, /*max_attempts=*/3);
  int reconnects = 0;
  const absl::Status s = client->WatchPolicy(
      Request(), [](const v1::GetPolicyResponse&) { return true; }, {},
      [&](const absl::Status&, absl::Duration) { ++reconnects; });
  EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable) << s;
  EXPECT_THAT(s.message(), HasSubstr(absl::StrCat("cannot reach the learner at ", address)));
  EXPECT_THAT(s.message(), HasSubstr("after 3 attempts"));
  EXPECT_EQ(reconnects, 2);
  EXPECT_EQ(client->stats().attempts, 3);
}

TEST_F(WatchTest, TheTotalTimeoutEndsAWatchThatGetsNothing) {
  StartServer();
  auto client = Client(server_->address());
  ASSERT_TRUE(client->CreateExperiment(SmallConfig("a")).ok());
  CallOptions call;
  call.total_timeout = absl::Milliseconds(500);
  std::vector<int64_t> versions;
  const absl::Status s = client->WatchPolicy(
      Request(1),  // version 1 is current: nothing newer comes
      [&](const v1::GetPolicyResponse& r) {
        versions.push_back(r.version());
        return true;
      },
      call);
  EXPECT_EQ(s.code(), absl::StatusCode::kDeadlineExceeded) << s;
  EXPECT_THAT(s.message(), HasSubstr("total timeout (500ms)"));
  EXPECT_TRUE(versions.empty());
}

}  // namespace
}  // namespace reps
