// The gRPC service in one process: a LearnerServer with a fake learner on a free loopback port,
// real channels and stubs. Checks every RPC's happy path and bad inputs, auth, TLS, health,
// reflection and the metrics page.
#include "server/service/learner_service.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/notification.h"
#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "server/service/learner_server.h"
#include "server/service/logging.h"
#include "tests/service/fake_updater.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_util::FakeFactory;
using testing_util::FakeLearnerState;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;
using testing_util::WaitUntil;

constexpr char kAdminToken[] = "admin-token-0123456789";
constexpr char kWorkerToken[] = "worker-token-0123456789";

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class LearnerServiceTest : public ::testing::Test {
 protected:
  void TearDown() override {
    fake_->SetBlock(false);
    if (server_) {
      EXPECT_TRUE(server_->Shutdown());
    }
  }

  void StartServer(LearnerServerOptions options = {}) {
    if (options.data_dir.empty()) options.data_dir = dir_.File("data");
    options.listen_address = options.listen_address == "127.0.0.1:50051" ? "127.0.0.1:0"
                                                                        : options.listen_address;
    options.metrics_port = 0;
    options.watch_poll = absl::Milliseconds(50);
    options.manager.idle_poll = absl::Milliseconds(50);
    auto s = LearnerServer::Start(options, FakeFactory(fake_));
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = std::move(*s);
  }

  std::unique_ptr<v1::Learner::Stub> Stub(std::shared_ptr<grpc::ChannelCredentials> creds = nullptr,
                                          const std::string& target = "") {
    auto channel = grpc::CreateChannel(target.empty() ? server_->address() : target,
                                       creds ? creds : grpc::InsecureChannelCredentials());
    return v1::Learner::NewStub(channel);
  }

  // A context with a deadline (every RPC has one) and an optional bearer token.
  static std::unique_ptr<grpc::ClientContext> Ctx(const std::string& token = "") {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    if (!token.empty()) ctx->AddMetadata("authorization", absl::StrCat("Bearer ", token));
    return ctx;
  }

  grpc::Status Create(v1::Learner::Stub* stub, const v1::ExperimentConfig& c,
                      const std::string& token = "") {
    v1::CreateExperimentRequest req;
    *req.mutable_config() = c;
    v1::CreateExperimentResponse resp;
    return stub->CreateExperiment(Ctx(token).get(), req, &resp);
  }

  grpc::Status Submit(v1::Learner::Stub* stub, const std::string& experiment,
                      const std::vector<v1::Rollout>& rollouts, v1::SubmitRolloutsResponse* resp,
                      const std::string& token = "") {
    v1::SubmitRolloutsRequest req;
    req.set_experiment(experiment);
    for (const v1::Rollout& r : rollouts) *req.add_rollouts() = r;
    return stub->SubmitRollouts(Ctx(token).get(), req, resp);
  }

  std::vector<v1::Rollout> Batch(const std::string& prefix, int n) {
    std::vector<v1::Rollout> out;
    for (int i = 0; i < n; ++i) out.push_back(MakeRolloutProto(absl::StrCat(prefix, i), 4));
    return out;
  }

  TempDir dir_;
  std::shared_ptr<FakeLearnerState> fake_ = std::make_shared<FakeLearnerState>();
  std::unique_ptr<LearnerServer> server_;
};

TEST_F(LearnerServiceTest, EveryRpcWorksEndToEnd) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());

  v1::GetExperimentRequest get_exp;
  get_exp.set_experiment("a");
  v1::GetExperimentResponse exp;
  ASSERT_TRUE(stub->GetExperiment(Ctx().get(), get_exp, &exp).ok());
  EXPECT_EQ(exp.config().name(), "a");
  v1::ListExperimentsResponse list;
  ASSERT_TRUE(stub->ListExperiments(Ctx().get(), {}, &list).ok());
  EXPECT_EQ(list.experiments_size(), 1);

  v1::SubmitRolloutsResponse submitted;
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 3), &submitted).ok());
  EXPECT_EQ(submitted.accepted(), 3u);
  EXPECT_EQ(submitted.latest_policy_version(), 1);
  EXPECT_EQ(submitted.rollouts_until_update(), 1u);

  // One round trip: the 4th roll-out triggers the first update; the policy answer is whatever
  // is published when the submit has been stored.
  v1::SubmitAndGetPolicyRequest sg;
  sg.mutable_submit()->set_experiment("a");
  *sg.mutable_submit()->add_rollouts() = MakeRolloutProto("y0", 4);
  sg.mutable_policy()->set_if_newer_than(0);
  sg.mutable_policy()->set_regenerates_feature_maps(true);
  v1::SubmitAndGetPolicyResponse sg_resp;
  ASSERT_TRUE(stub->SubmitAndGetPolicy(Ctx().get(), sg, &sg_resp).ok());
  EXPECT_EQ(sg_resp.submit().accepted(), 1u);
  EXPECT_TRUE(sg_resp.policy().has_policy());

  ASSERT_TRUE(WaitUntil([&] {
    v1::GetPolicyRequest req;
    req.set_experiment("a");
    req.set_if_newer_than(1);
    v1::GetPolicyResponse resp;
    return stub->GetPolicy(Ctx().get(), req, &resp).ok() && resp.has_policy() &&
           resp.policy().version() == 2;
  }));
  v1::GetStatusRequest sreq;
  sreq.set_include_curve(true);
  v1::GetStatusResponse status;
  ASSERT_TRUE(stub->GetStatus(Ctx().get(), sreq, &status).ok());
  ASSERT_EQ(status.experiments_size(), 1);
  EXPECT_EQ(status.experiments(0).iteration(), 1);
  EXPECT_EQ(status.experiments(0).rollouts_total(), 4);
  EXPECT_EQ(status.experiments(0).curve_size(), 1);
  EXPECT_EQ(status.experiments(0).workers(0).worker_id(), "w0");

  v1::ListRolloutsRequest lreq;
  lreq.set_experiment("a");
  lreq.set_newest(3);
  v1::ListRolloutsResponse listed;
  ASSERT_TRUE(stub->ListRollouts(Ctx().get(), lreq, &listed).ok());
  EXPECT_EQ(listed.rollouts_total(), 4);
  ASSERT_EQ(listed.rollouts_size(), 3);  // the newest three, oldest first
  EXPECT_EQ(listed.rollouts(0).id(), "x1");
  EXPECT_EQ(listed.rollouts(2).id(), "y0");
  EXPECT_EQ(listed.seqs(2), 4);

  v1::DeleteExperimentRequest del;
  del.set_experiment("a");
  v1::DeleteExperimentResponse del_resp;
  ASSERT_TRUE(stub->DeleteExperiment(Ctx().get(), del, &del_resp).ok());
  ASSERT_TRUE(stub->ListExperiments(Ctx().get(), {}, &list).ok());
  EXPECT_EQ(list.experiments_size(), 0);
}

TEST_F(LearnerServiceTest, EveryRpcAnswersInvalidArgumentNamingTheField) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  struct Case {
    const char* rpc;
    grpc::Status status;
    const char* expected;
  };
  std::vector<Case> cases;
  {
    v1::CreateExperimentRequest req;
    v1::CreateExperimentResponse resp;
    cases.push_back({"CreateExperiment (no config)",
                     stub->CreateExperiment(Ctx().get(), req, &resp), "config is missing"});
    v1::ExperimentConfig bad = SmallConfig("b");
    bad.mutable_observation()->add_periodic_dims(9);
    cases.push_back({"CreateExperiment", Create(stub.get(), bad),
                     "observation.periodic_dims[1] is 9; expected an index < observation.dim = 2"});
  }
  {
    v1::GetExperimentRequest req;
    req.set_experiment("zzz");
    v1::GetExperimentResponse resp;
    cases.push_back({"GetExperiment", stub->GetExperiment(Ctx().get(), req, &resp),
                     "experiment 'zzz' does not exist; known experiments: [a]"});
  }
  {
    v1::DeleteExperimentRequest req;
    req.set_experiment("zzz");
    v1::DeleteExperimentResponse resp;
    cases.push_back({"DeleteExperiment", stub->DeleteExperiment(Ctx().get(), req, &resp),
                     "experiment 'zzz' does not exist"});
  }
  {
    v1::SubmitRolloutsResponse resp;
    std::vector<v1::Rollout> batch = Batch("x", 2);
    batch[1].set_rewards(0, std::nan(""));
    cases.push_back({"SubmitRollouts", Submit(stub.get(), "a", batch, &resp),
                     "rollouts[1]: rollout 'x1': rewards[0] is nan"});
    batch = Batch("x", 1);
    batch[0].add_measurement_names("theta");
    batch[0].add_measurements(1.f);
    cases.push_back({"SubmitRollouts (measurements)", Submit(stub.get(), "a", batch, &resp),
                     "rollouts[0]: rollout 'x0': measurements has 1 values; expected 4 = 4 steps "
                     "x 1 measurement_names"});
    batch = Batch("x", 1);
    for (int i = 0; i < 8; ++i) batch[0].add_measurements(0.f);
    batch[0].add_measurement_names("a");
    batch[0].add_measurement_names("a");
    cases.push_back({"SubmitRollouts (measurement names)", Submit(stub.get(), "a", batch, &resp),
                     "measurement_names[1] 'a' repeats measurement_names[0]"});
    batch = Batch("x", 1);
    batch[0].mutable_observations()->RemoveLast();
    cases.push_back({"SubmitRollouts (shape)", Submit(stub.get(), "a", batch, &resp),
                     "observations has 9 values; expected 10 = (4 steps + 1) x 2 observation dims"});
    cases.push_back({"SubmitRollouts (empty)", Submit(stub.get(), "a", {}, &resp),
                     "rollouts is empty"});
    cases.push_back({"SubmitRollouts (experiment)", Submit(stub.get(), "q", Batch("x", 1), &resp),
                     "experiment 'q' does not exist"});
  }
  {
    v1::GetPolicyRequest req;
    req.set_experiment("a");
    req.set_if_newer_than(-3);
    v1::GetPolicyResponse resp;
    cases.push_back({"GetPolicy", stub->GetPolicy(Ctx().get(), req, &resp), "if_newer_than is -3"});
  }
  {
    // A bad watch ends before its first answer.
    const auto watch_error = [&](const v1::WatchPolicyRequest& req) {
      auto ctx = Ctx();
      auto reader = stub->WatchPolicy(ctx.get(), req);
      v1::GetPolicyResponse resp;
      EXPECT_FALSE(reader->Read(&resp));
      return reader->Finish();
    };
    v1::WatchPolicyRequest req;
    req.set_experiment("zzz");
    cases.push_back({"WatchPolicy", watch_error(req), "experiment 'zzz' does not exist"});
    req.set_experiment("a");
    req.set_if_newer_than(-2);
    cases.push_back({"WatchPolicy (if_newer_than)", watch_error(req), "if_newer_than is -2"});
    req.set_if_newer_than(0);
    req.set_worker_id(std::string(129, 'w'));
    cases.push_back({"WatchPolicy (worker_id)", watch_error(req),
                     "worker_id has 129 characters; expected at most 128"});
  }
  {
    v1::SubmitAndGetPolicyRequest req;
    req.mutable_submit()->set_experiment("a");
    *req.mutable_submit()->add_rollouts() = MakeRolloutProto("s", 4);
    req.mutable_policy()->set_experiment("other");
    v1::SubmitAndGetPolicyResponse resp;
    cases.push_back({"SubmitAndGetPolicy", stub->SubmitAndGetPolicy(Ctx().get(), req, &resp),
                     "policy.experiment 'other' differs from submit.experiment 'a'"});
    req.mutable_policy()->clear_experiment();
    req.mutable_submit()->mutable_rollouts(0)->add_actions(1.f);
    cases.push_back({"SubmitAndGetPolicy (roll-out)",
                     stub->SubmitAndGetPolicy(Ctx().get(), req, &resp),
                     "submit.rollouts[0]: rollout 's': actions has 5 values; expected 4"});
    // A bad policy query with a valid batch: refused before the batch is stored (before, the
    // roll-outs were stored and the call still answered INVALID_ARGUMENT).
    req.mutable_submit()->mutable_rollouts(0)->mutable_actions()->RemoveLast();
    req.mutable_policy()->set_if_newer_than(-1);
    cases.push_back({"SubmitAndGetPolicy (policy.if_newer_than)",
                     stub->SubmitAndGetPolicy(Ctx().get(), req, &resp),
                     "policy.if_newer_than is -1"});
    req.mutable_policy()->set_if_newer_than(0);
    req.mutable_policy()->set_worker_id(std::string(129, 'w'));
    cases.push_back({"SubmitAndGetPolicy (policy.worker_id)",
                     stub->SubmitAndGetPolicy(Ctx().get(), req, &resp),
                     "policy.worker_id has 129 characters"});
  }
  {
    // A 200 000-character id: the answer still names the field and says what is expected (before,
    // the message echoing it was too large for gRPC's header, and the client got
    // RESOURCE_EXHAUSTED "received initial metadata size exceeds limit").
    v1::SubmitRolloutsRequest req;
    req.set_experiment("a");
    *req.add_rollouts() = MakeRolloutProto(std::string(200000, 'i'), 4);
    v1::SubmitRolloutsResponse resp;
    const grpc::Status s = stub->SubmitRollouts(Ctx().get(), req, &resp);
    EXPECT_LT(s.error_message().size(), kMaxStatusMessageBytes + 64);
    cases.push_back({"SubmitRollouts (a huge id)", s, "rollouts[0].id 'iiii"});
    cases.push_back(
        {"SubmitRollouts (a huge id, the tail)", s, "without spaces, chosen by the client"});
  }
  {
    v1::GetStatusRequest req;
    req.set_experiment("zzz");
    v1::GetStatusResponse resp;
    cases.push_back({"GetStatus", stub->GetStatus(Ctx().get(), req, &resp),
                     "experiment 'zzz' does not exist"});
  }
  {
    v1::ListRolloutsRequest req;
    v1::ListRolloutsResponse resp;
    req.set_newest(5);
    cases.push_back({"ListRollouts (no experiment)", stub->ListRollouts(Ctx().get(), req, &resp),
                     "experiment is empty"});
    req.set_experiment("zzz");
    cases.push_back({"ListRollouts (experiment)", stub->ListRollouts(Ctx().get(), req, &resp),
                     "experiment 'zzz' does not exist"});
    req.set_experiment("a");
    req.set_newest(0);
    cases.push_back({"ListRollouts (newest 0)", stub->ListRollouts(Ctx().get(), req, &resp),
                     "newest is 0; expected 1 to 1000 roll-outs"});
    req.set_newest(1001);
    cases.push_back({"ListRollouts (newest 1001)", stub->ListRollouts(Ctx().get(), req, &resp),
                     "newest is 1001; expected 1 to 1000"});
    req.set_newest(5);
    req.set_min_policy_version(-1);
    cases.push_back({"ListRollouts (version)", stub->ListRollouts(Ctx().get(), req, &resp),
                     "min_policy_version is -1"});
  }
  for (const Case& c : cases) {
    SCOPED_TRACE(c.rpc);
    EXPECT_EQ(c.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.status.error_message();
    EXPECT_THAT(c.status.error_message(), HasSubstr(c.expected));
  }
  // Nothing was stored by any of them.
  v1::GetStatusRequest req;
  v1::GetStatusResponse resp;
  ASSERT_TRUE(stub->GetStatus(Ctx().get(), req, &resp).ok());
  ASSERT_EQ(resp.experiments_size(), 1);
  EXPECT_EQ(resp.experiments(0).rollouts_total(), 0);
}

// Measurements travel with a roll-out into the store and back out of ListRollouts; the filters
// (newest, policy version, observations left out) apply.
TEST_F(LearnerServiceTest, ListRolloutsReturnsStoredMeasurementsAndFilters) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  std::vector<v1::Rollout> batch = Batch("m", 2);
  for (v1::Rollout& r : batch) {
    r.add_measurement_names("theta");
    r.add_measurement_names("torque");
    for (int i = 0; i < 8; ++i) r.add_measurements(0.25f * static_cast<float>(i));
  }
  batch[1].set_policy_version(1);
  batch[0].set_policy_version(0);
  v1::SubmitRolloutsResponse submitted;
  ASSERT_TRUE(Submit(stub.get(), "a", batch, &submitted).ok());

  v1::ListRolloutsRequest req;
  req.set_experiment("a");
  req.set_newest(10);
  req.set_omit_observations(true);
  v1::ListRolloutsResponse resp;
  ASSERT_TRUE(stub->ListRollouts(Ctx().get(), req, &resp).ok());
  ASSERT_EQ(resp.rollouts_size(), 2);
  const v1::Rollout& back = resp.rollouts(1);
  EXPECT_EQ(back.id(), "m1");
  EXPECT_EQ(back.observations_size(), 0);  // omitted
  EXPECT_EQ(back.rewards_size(), 4);
  ASSERT_EQ(back.measurement_names_size(), 2);
  EXPECT_EQ(back.measurement_names(1), "torque");
  ASSERT_EQ(back.measurements_size(), 8);
  EXPECT_EQ(back.measurements(7), 1.75f);

  req.set_omit_observations(false);
  req.set_min_policy_version(1);
  ASSERT_TRUE(stub->ListRollouts(Ctx().get(), req, &resp).ok());
  ASSERT_EQ(resp.rollouts_size(), 1);
  EXPECT_EQ(resp.rollouts(0).id(), "m1");
  EXPECT_EQ(resp.rollouts(0).observations_size(), 10);
  EXPECT_EQ(resp.rollouts_total(), 2);
}

TEST_F(LearnerServiceTest, ResubmittedIdsAnswerOkAndAreNotStoredTwice) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a", 10, 2, 10)).ok());
  v1::SubmitRolloutsResponse resp;
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 3), &resp).ok());
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 3), &resp).ok());
  EXPECT_EQ(resp.accepted(), 0u);
  EXPECT_EQ(resp.duplicate_ids_size(), 3);
  v1::GetStatusRequest sreq;
  v1::GetStatusResponse status;
  ASSERT_TRUE(stub->GetStatus(Ctx().get(), sreq, &status).ok());
  EXPECT_EQ(status.experiments(0).rollouts_total(), 3);
}

TEST_F(LearnerServiceTest, WatchPolicyStreamsEachNewVersion) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  v1::WatchPolicyRequest req;
  req.set_experiment("a");
  req.set_worker_id("watcher");
  auto reader = stub->WatchPolicy(&ctx, req);
  v1::GetPolicyResponse resp;
  ASSERT_TRUE(reader->Read(&resp));
  EXPECT_EQ(resp.version(), 1);
  EXPECT_TRUE(resp.policy().has_feature_matrices());  // the watcher listed no fingerprint
  v1::SubmitRolloutsResponse sresp;
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 4), &sresp).ok());
  ASSERT_TRUE(reader->Read(&resp));
  EXPECT_EQ(resp.version(), 2);
  EXPECT_EQ(resp.policy().iteration(), 1);
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("y", 2), &sresp).ok());
  ASSERT_TRUE(reader->Read(&resp));
  EXPECT_EQ(resp.version(), 3);
  ctx.TryCancel();
  while (reader->Read(&resp)) {
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::CANCELLED);
}

TEST_F(LearnerServiceTest, WatchPolicyAheadOfTheLatestVersionGetsTheLatestFirst) {
  // As GetPolicy: a watcher that holds a version this store never reached (its store was
  // replaced) is sent the latest one instead of waiting until the store passes it.
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  v1::WatchPolicyRequest req;
  req.set_experiment("a");
  req.set_if_newer_than(50);
  auto reader = stub->WatchPolicy(&ctx, req);
  v1::GetPolicyResponse resp;
  ASSERT_TRUE(reader->Read(&resp));
  EXPECT_EQ(resp.version(), 1);
  EXPECT_TRUE(resp.has_policy());
  v1::SubmitRolloutsResponse sresp;
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 4), &sresp).ok());
  ASSERT_TRUE(reader->Read(&resp));
  EXPECT_EQ(resp.version(), 2);  // then each newer one, as for any watcher
  ctx.TryCancel();
  while (reader->Read(&resp)) {
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::CANCELLED);
}

TEST(ShortenMessageTest, KeepsShortMessagesAndTheHeadAndTailOfLongOnes) {
  EXPECT_EQ(ShortenMessage("rollouts[0].id 'x' is not valid", 100),
            "rollouts[0].id 'x' is not valid");
  const std::string head = "rollouts[3].id '";
  const std::string tail = "' is not valid; expected 1-128 printable ASCII characters";
  const std::string message = head + std::string(10000, 'v') + tail;
  const std::string s = ShortenMessage(message, 600);
  EXPECT_LE(s.size(), 600u + 40);
  EXPECT_THAT(s, ::testing::StartsWith(head));
  EXPECT_THAT(s, ::testing::EndsWith(tail));
  // What is kept plus what it says it left out is the whole message.
  const size_t open = s.find(" [... "), close = s.find(" bytes left out ...] ");
  ASSERT_NE(open, std::string::npos);
  ASSERT_NE(close, std::string::npos);
  const size_t omitted = std::stoul(s.substr(open + 6, close - open - 6));
  const size_t kept = open + (s.size() - close - std::strlen(" bytes left out ...] "));
  EXPECT_EQ(kept + omitted, message.size());
  EXPECT_EQ(message.substr(0, open), s.substr(0, open));
  // A cut never splits a UTF-8 character (here 3-byte ones; with 605 both cuts, at 403 and 5849,
  // fall inside one).
  std::string wide;
  for (int i = 0; i < 2000; ++i) wide += "\xe2\x82\xac";  // U+20AC
  const std::string w = ShortenMessage(wide, 605);
  const size_t cut = w.find(" [... ");
  ASSERT_NE(cut, std::string::npos);
  EXPECT_EQ(cut, 402u);
  const size_t rest = w.find("...] ") + 5;
  EXPECT_EQ(w.size() - rest, 6000u - 5847u);
  EXPECT_EQ(static_cast<unsigned char>(w[rest]), 0xe2);
  // Invalid UTF-8 (only continuation bytes) is still shortened, cut near the same places.
  const std::string bad = ShortenMessage(std::string(20000, '\x80'), 600);
  EXPECT_LE(bad.size(), 600u + 40);
  EXPECT_THAT(bad, HasSubstr(" bytes left out ...] "));
}

// Each open WatchPolicy stream holds a server thread: past --max_watch_streams a further one is
// refused at once, and the calls workers make keep answering. Before, 600 streams from one client
// took every thread, and workers' SubmitRollouts were refused with RESOURCE_EXHAUSTED.
TEST_F(LearnerServiceTest, WatchStreamsBeyondTheLimitAreRefusedAndWorkersKeepAnswering) {
  LearnerServerOptions options;
  options.max_watch_streams = 2;
  StartServer(options);
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  v1::WatchPolicyRequest req;
  req.set_experiment("a");
  struct Open {
    std::unique_ptr<grpc::ClientContext> ctx = std::make_unique<grpc::ClientContext>();
    std::unique_ptr<grpc::ClientReader<v1::GetPolicyResponse>> reader;
  };
  const auto open = [&]() {
    Open o;
    o.ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    o.reader = stub->WatchPolicy(o.ctx.get(), req);
    return o;
  };
  v1::GetPolicyResponse resp;
  Open first = open(), second = open();
  ASSERT_TRUE(first.reader->Read(&resp));
  ASSERT_TRUE(second.reader->Read(&resp));
  Open third = open();
  EXPECT_FALSE(third.reader->Read(&resp));
  const grpc::Status refused = third.reader->Finish();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(refused.error_message(), HasSubstr("2 WatchPolicy streams are open"));
  EXPECT_THAT(refused.error_message(), HasSubstr("--max_watch_streams"));
  v1::SubmitRolloutsResponse sresp;
  EXPECT_TRUE(Submit(stub.get(), "a", Batch("x", 2), &sresp).ok());
  v1::GetPolicyRequest get;
  get.set_experiment("a");
  v1::GetPolicyResponse got;
  EXPECT_TRUE(stub->GetPolicy(Ctx().get(), get, &got).ok());
  // A closed stream frees its place (the handler sees the cancellation within watch_poll).
  first.ctx->TryCancel();
  while (first.reader->Read(&resp)) {
  }
  first.reader->Finish();
  bool reopened = false;
  const absl::Time end = absl::Now() + absl::Seconds(30);
  while (!reopened && absl::Now() < end) {
    Open again = open();
    reopened = again.reader->Read(&resp);
    again.ctx->TryCancel();
    while (again.reader->Read(&resp)) {
    }
    again.reader->Finish();
    if (!reopened) absl::SleepFor(absl::Milliseconds(20));
  }
  EXPECT_TRUE(reopened);
  second.ctx->TryCancel();
  while (second.reader->Read(&resp)) {
  }
  second.reader->Finish();
}

TEST_F(LearnerServiceTest, GetPolicyAnswersWhileAnUpdateIsRunning) {
  fake_->SetBlock(true);
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  v1::SubmitRolloutsResponse sresp;
  ASSERT_TRUE(Submit(stub.get(), "a", Batch("x", 4), &sresp).ok());
  ASSERT_TRUE(WaitUntil([&] { return fake_->Blocked(); }));
  for (int i = 0; i < 20; ++i) {
    v1::GetPolicyRequest req;
    req.set_experiment("a");
    req.set_if_newer_than(1);
    v1::GetPolicyResponse resp;
    ASSERT_TRUE(stub->GetPolicy(Ctx().get(), req, &resp).ok());
    EXPECT_EQ(resp.version(), 1);
    ASSERT_TRUE(Submit(stub.get(), "a", Batch(absl::StrCat("during", i, "-"), 1), &sresp).ok());
  }
  EXPECT_TRUE(fake_->Blocked());  // still inside the update the whole time
  fake_->SetBlock(false);
}

class AuthTest : public LearnerServiceTest {
 protected:
  void SetUp() override {
    const std::string tokens = dir_.File("tokens");
    std::ofstream(tokens) << "# role token name\nadmin " << kAdminToken << " ops\nworker "
                          << kWorkerToken << " sim-fleet\n";
    LearnerServerOptions options;
    options.tokens_file = tokens;
    StartServer(options);
  }
};

TEST_F(AuthTest, NoTokenIsUnauthenticated) {
  auto stub = Stub();
  v1::ListExperimentsResponse list;
  grpc::Status s = stub->ListExperiments(Ctx().get(), {}, &list);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(s.error_message(), HasSubstr("missing 'authorization: Bearer <token>'"));
  s = stub->ListExperiments(Ctx("not-a-known-token-at-all").get(), {}, &list);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  v1::SubmitRolloutsResponse resp;
  EXPECT_EQ(Submit(stub.get(), "a", Batch("x", 1), &resp).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  v1::ListRolloutsRequest lreq;
  lreq.set_experiment("a");
  lreq.set_newest(1);
  v1::ListRolloutsResponse listed;
  EXPECT_EQ(stub->ListRollouts(Ctx().get(), lreq, &listed).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
}

TEST_F(AuthTest, WorkerTokenOnAdminRpcIsPermissionDenied) {
  auto stub = Stub();
  grpc::Status s = Create(stub.get(), SmallConfig("a"), kWorkerToken);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_THAT(s.error_message(), HasSubstr("CreateExperiment needs the admin role; token "
                                           "'sim-fleet' has the worker role"));
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a"), kAdminToken).ok());
  v1::DeleteExperimentRequest del;
  del.set_experiment("a");
  v1::DeleteExperimentResponse del_resp;
  EXPECT_EQ(stub->DeleteExperiment(Ctx(kWorkerToken).get(), del, &del_resp).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  // The worker role submits and reads.
  v1::SubmitRolloutsResponse resp;
  EXPECT_TRUE(Submit(stub.get(), "a", Batch("x", 1), &resp, kWorkerToken).ok());
  v1::GetPolicyRequest get;
  get.set_experiment("a");
  v1::GetPolicyResponse policy;
  EXPECT_TRUE(stub->GetPolicy(Ctx(kWorkerToken).get(), get, &policy).ok());
  v1::GetStatusResponse status;
  EXPECT_TRUE(stub->GetStatus(Ctx(kWorkerToken).get(), {}, &status).ok());
  // Workers may read the stored roll-outs (they submit them; the plots run on worker tokens).
  v1::ListRolloutsRequest lreq;
  lreq.set_experiment("a");
  lreq.set_newest(5);
  v1::ListRolloutsResponse listed;
  EXPECT_TRUE(stub->ListRollouts(Ctx(kWorkerToken).get(), lreq, &listed).ok());
  EXPECT_EQ(listed.rollouts_size(), 1);
  EXPECT_TRUE(stub->DeleteExperiment(Ctx(kAdminToken).get(), del, &del_resp).ok());
}

TEST(LearnerServerTest, WithoutTlsAndTokensListensOnLoopbackOnlyAndSaysSoFirst) {
  TempDir dir;
  std::vector<std::string> lines;
  absl::Mutex mu;
  SetLogSink([&](const std::string& line) {
    absl::MutexLock lock(&mu);
    lines.push_back(line);
  });
  LearnerServerOptions options;
  options.listen_address = "0.0.0.0:0";
  options.data_dir = dir.File("data");
  auto server = LearnerServer::Start(options, FakeFactory(std::make_shared<FakeLearnerState>()));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_THAT((*server)->address(), ::testing::StartsWith("127.0.0.1:"));
  EXPECT_TRUE((*server)->Shutdown());
  SetLogSink(nullptr);
  absl::MutexLock lock(&mu);
  ASSERT_FALSE(lines.empty());
  EXPECT_THAT(lines[0], HasSubstr("INSECURE: no TLS certificate and no tokens file, so listening "
                                  "on loopback only (127.0.0.1:0)"));
  EXPECT_THAT(lines[0], HasSubstr("requested '0.0.0.0:0'"));
}

TEST(LearnerServerTest, RefusesBadOptionsNamingThem) {
  TempDir dir;
  auto factory = FakeFactory(std::make_shared<FakeLearnerState>());
  LearnerServerOptions o;
  o.data_dir = dir.File("d");
  o.tls_cert_file = "c.pem";
  EXPECT_THAT(std::string(LearnerServer::Start(o, factory).status().message()),
              HasSubstr("tls_cert and tls_key: give both"));
  o = {};
  o.data_dir = dir.File("d");
  o.listen_address = "nonsense";
  EXPECT_THAT(std::string(LearnerServer::Start(o, factory).status().message()),
              HasSubstr("address 'nonsense' is not host:port"));
  o = {};
  o.data_dir = dir.File("d");
  o.listen_address = "127.0.0.1:0";
  o.tokens_file = dir.File("missing-tokens");
  EXPECT_EQ(LearnerServer::Start(o, factory).status().code(), absl::StatusCode::kNotFound);
  o = {};
  o.data_dir = dir.File("d");
  o.listen_address = "127.0.0.1:0";
  o.experiment_files = {dir.File("missing.textproto")};
  EXPECT_THAT(std::string(LearnerServer::Start(o, factory).status().message()),
              HasSubstr("cannot open experiment config"));
  // Two files naming one experiment (the deployed pendulum.textproto and pendulum-demo.textproto
  // both name "pendulum"): refused before the store is touched (before, the second was dropped
  // and the log called the first "the stored config").
  const std::string deployed = std::string(REPS_SOURCE_DIR) + "/deploy/experiments/";
  o.data_dir = dir.File("dup");
  o.experiment_files = {deployed + "pendulum-demo.textproto", deployed + "pendulum.textproto"};
  const absl::Status twice = LearnerServer::Start(o, factory).status();
  EXPECT_EQ(twice.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(twice.message()),
              HasSubstr("pendulum-demo.textproto and " + deployed +
                        "pendulum.textproto both name experiment 'pendulum'"));
  EXPECT_FALSE(std::filesystem::exists(dir.File("dup") + "/learner.db"));
  // A file the learner refuses (here a factory that refuses one name) creates none of them
  // (before, the files before it were created, then the server stopped).
  const std::string good = dir.File("good.textproto"), bad = dir.File("bad.textproto");
  {
    std::ofstream(good) << "name: \"good\" observation { dim: 2 } action_bounds { low: -1 high: 1 }"
                           " gamma: 0.98 epsilon: 0.5 exploration_std: 1";
    std::ofstream(bad) << "name: \"bad\" observation { dim: 2 } action_bounds { low: -1 high: 1 }"
                          " gamma: 0.98 epsilon: 0.5 exploration_std: 1";
  }
  PolicyUpdaterFactory refusing =
      [inner = factory](const v1::ExperimentConfig& c)
      -> absl::StatusOr<std::unique_ptr<PolicyUpdater>> {
    if (c.name() == "bad") return absl::InvalidArgumentError("search_sweeps must be in [1, 10]");
    return inner(c);
  };
  o.data_dir = dir.File("none");
  o.experiment_files = {good, bad};
  const absl::Status refused = LearnerServer::Start(o, refusing).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(refused.message()),
              HasSubstr("bad.textproto: the learner refuses this config: search_sweeps"));
  EXPECT_FALSE(std::filesystem::exists(dir.File("none") + "/learner.db"));
}

TEST(LearnerServerTest, TlsWithASelfSignedCertificate) {
  TempDir dir;
  const std::string key = dir.File("key.pem");
  const std::string cert = dir.File("cert.pem");
  const std::string cmd = absl::StrCat(
      "openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 1 "
      "-subj /CN=localhost -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout '",
      key, "' -out '", cert, "' 2>/dev/null");
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "openssl could not make a test certificate";
  LearnerServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.data_dir = dir.File("data");
  options.tls_cert_file = cert;
  options.tls_key_file = key;
  auto server = LearnerServer::Start(options, FakeFactory(std::make_shared<FakeLearnerState>()));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_THAT((*server)->security_summary(), HasSubstr("TLS on"));

  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs = ReadAll(cert);
  auto secure = v1::Learner::NewStub(
      grpc::CreateChannel((*server)->address(), grpc::SslCredentials(ssl)));
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::ListExperimentsResponse list;
  grpc::Status s = secure->ListExperiments(&ctx, {}, &list);
  EXPECT_TRUE(s.ok()) << s.error_message();

  // A plain-text client cannot talk to it.
  auto plain = v1::Learner::NewStub(
      grpc::CreateChannel((*server)->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext ctx2;
  ctx2.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  EXPECT_FALSE(plain->ListExperiments(&ctx2, {}, &list).ok());
  EXPECT_TRUE((*server)->Shutdown());
}

// Raw protobuf encoding of a string field, for the standard services we have no headers for.
std::string StringField(int number, const std::string& value) {
  std::string out;
  out += static_cast<char>((number << 3) | 2);
  out += static_cast<char>(value.size());
  out += value;
  return out;
}

std::string Flatten(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  std::string out;
  if (!buffer.Dump(&slices).ok()) return out;
  for (const grpc::Slice& s : slices) out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

TEST_F(LearnerServiceTest, HealthCheckingAndReflectionAreOn) {
  StartServer();
  auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  grpc::GenericStub generic(channel);
  {
    // grpc.health.v1.Health/Check {service: "reps.v1.Learner"} -> {status: SERVING (1)}.
    const std::string body = StringField(1, "reps.v1.Learner");
    grpc::Slice slice(body);
    grpc::ByteBuffer request(&slice, 1), response;
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    absl::Notification done;
    grpc::Status status;
    generic.UnaryCall(&ctx, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request,
                      &response, [&](grpc::Status s) {
                        status = s;
                        done.Notify();
                      });
    ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(30)));
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(Flatten(response), std::string("\x08\x01", 2));
  }
  {
    // grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo {list_services: ""}.
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    grpc::CompletionQueue cq;
    auto call = generic.PrepareCall(
        &ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
    ASSERT_NE(call, nullptr);
    void* tag = nullptr;
    bool ok = false;
    auto step = [&](intptr_t expected) {
      const bool got = cq.Next(&tag, &ok);
      return got && ok && reinterpret_cast<intptr_t>(tag) == expected;
    };
    call->StartCall(reinterpret_cast<void*>(1));
    ASSERT_TRUE(step(1));
    const std::string body = StringField(7, "");
    grpc::Slice slice(body);
    grpc::ByteBuffer request(&slice, 1), response;
    call->Write(request, reinterpret_cast<void*>(2));
    ASSERT_TRUE(step(2));
    call->Read(&response, reinterpret_cast<void*>(3));
    ASSERT_TRUE(step(3));
    const std::string listed = Flatten(response);
    EXPECT_THAT(listed, HasSubstr("reps.v1.Learner"));
    EXPECT_THAT(listed, HasSubstr("grpc.health.v1.Health"));
    call->WritesDone(reinterpret_cast<void*>(4));
    ASSERT_TRUE(step(4));
    grpc::Status status;
    call->Finish(&status, reinterpret_cast<void*>(5));
    ASSERT_TRUE(cq.Next(&tag, &ok));
    cq.Shutdown();
    while (cq.Next(&tag, &ok)) {
    }
  }
}

// A connected socket to 127.0.0.1:port, or -1; reads on it give up after `timeout`.
int ConnectLoopback(int port, absl::Duration timeout) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  timeval tv{static_cast<time_t>(absl::ToInt64Seconds(timeout)), 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// GET `path` from the metrics page: the whole answer, or what came before `timeout`.
std::string HttpGet(int port, const std::string& path, absl::Duration timeout = absl::Seconds(30)) {
  const int fd = ConnectLoopback(port, timeout);
  if (fd < 0) return "";
  const std::string req = absl::StrCat("GET ", path, " HTTP/1.0\r\n\r\n");
  std::string page;
  if (write(fd, req.data(), req.size()) == static_cast<ssize_t>(req.size())) {
    char buf[4096];
    ssize_t n;
    while ((n = read(fd, buf, sizeof buf)) > 0) page.append(buf, static_cast<std::size_t>(n));
  }
  close(fd);
  return page;
}

TEST_F(LearnerServiceTest, MetricsPageServesPrometheusText) {
  StartServer();
  auto stub = Stub();
  ASSERT_TRUE(Create(stub.get(), SmallConfig("a")).ok());
  ASSERT_GT(server_->metrics_port(), 0);
  const std::string page = HttpGet(server_->metrics_port(), "/metrics");
  EXPECT_THAT(page, ::testing::StartsWith("HTTP/1.0 200 OK\r\n"));
  EXPECT_THAT(page, HasSubstr("text/plain; version=0.0.4"));
  EXPECT_THAT(page, HasSubstr("reps_policy_version{experiment=\"a\"} 1\n"));
  EXPECT_THAT(page, HasSubstr("reps_rpc_calls_total{method=\"CreateExperiment\",code=\"OK\"} 1\n"));
}

// The page has one responder: a client that sends its request a byte at a time (each within
// the old per-read timeout of 2 s) is cut off after the request's 2 s, and /healthz answers.
// Before, it held the responder until it stopped (here 60 s, past the probe's 30 s: the probe
// got nothing), and the server's shutdown, which joins the responder, waited as long.
TEST_F(LearnerServiceTest, ASlowMetricsClientDoesNotHoldTheHealthProbe) {
  StartServer();
  const int port = server_->metrics_port();
  ASSERT_GT(port, 0);
  std::atomic<bool> stop{false};
  std::atomic<bool> started{false}, failed{false};
  std::thread trickle([&] {
    const int fd = ConnectLoopback(port, absl::Seconds(1));
    if (fd < 0) {
      failed = true;
      return;
    }
    const std::string req = "GET /metrics HTTP/1.0\r\nX-Padding: ";
    for (int i = 0; i < 120 && !stop; ++i) {
      const char c = i < static_cast<int>(req.size()) ? req[i] : 'x';
      if (send(fd, &c, 1, MSG_NOSIGNAL) != 1) break;
      started = true;
      absl::SleepFor(absl::Milliseconds(500));
    }
    close(fd);
  });
  while (!started && !failed) absl::SleepFor(absl::Milliseconds(10));
  if (failed) {
    trickle.join();
    FAIL() << "could not connect to the metrics port " << port;
  }
  absl::SleepFor(absl::Milliseconds(200));  // the responder has taken the trickling connection
  const std::string health = HttpGet(port, "/healthz");
  stop = true;
  trickle.join();
  EXPECT_THAT(health, ::testing::StartsWith("HTTP/1.0 200 OK\r\n"));
  EXPECT_THAT(health, HasSubstr("\r\n\r\nok\n"));
}

TEST_F(LearnerServiceTest, ExperimentFilesAreCreatedAtStartAndResumedOnRestart) {
  LearnerServerOptions options;
  options.experiment_files = {std::string(REPS_SOURCE_DIR) +
                              "/deploy/experiments/pendulum.textproto"};
  options.data_dir = dir_.File("data");
  StartServer(options);
  EXPECT_EQ(server_->manager()->num_experiments(), 1);
  auto stub = Stub();
  v1::SubmitRolloutsResponse resp;
  ASSERT_TRUE(Submit(stub.get(), "pendulum", Batch("p", 2), &resp).ok());
  ASSERT_TRUE(server_->Shutdown());
  server_.reset();
  StartServer(options);
  v1::GetStatusRequest sreq;
  sreq.set_experiment("pendulum");
  v1::GetStatusResponse status;
  ASSERT_TRUE(Stub()->GetStatus(Ctx().get(), sreq, &status).ok());
  EXPECT_EQ(status.experiments(0).rollouts_total(), 2);
}

}  // namespace
}  // namespace reps
