// The bridge's learner link against the client library's fake stub (tests/client): the
// RolloutSender never queues an id twice however often the UploadPump retries while the learner
// is away, reports done only once the learner acknowledged, names (and counts) each roll-out the
// server refuses for good; the PolicySource serves nothing before the first refresh, then the
// cached policy, and records contact on the loop's clock.
#include <memory>
#include <string>
#include <vector>

#include "absl/time/clock.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/policy_cache.h"
#include "client/rpc/rollout_uploader.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "robot_bridge/clock.h"
#include "robot_bridge/learner_link.h"
#include "tests/client/rpc_fake_stub.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::ElementsAre;
using testing_util::FakeLearnerStub;

Rollout MakeRollout(const std::string& id) {
  Rollout r;
  r.id = id;
  r.worker_id = "bridge";
  r.policy_version = 1;
  r.observations = Eigen::MatrixXd::Constant(3, 2, 0.5);
  r.actions = Eigen::MatrixXd::Constant(2, 1, 0.1);
  r.rewards = Eigen::VectorXd::Constant(2, -0.1);
  return r;
}

struct Link {
  std::shared_ptr<FakeLearnerStub> stub = std::make_shared<FakeLearnerStub>();
  std::unique_ptr<LearnerClient> client;
  std::unique_ptr<RolloutUploader> uploader;
  Link() {
    LearnerClientOptions o;
    o.address = "fake:1";
    o.jitter_seed = 7;
    // Short real backoffs: the uploader retries a transient failure without end.
    client = *LearnerClient::FromStub(stub, o, [](absl::Duration, const std::function<bool()>&) {
      absl::SleepFor(absl::Milliseconds(2));
      return true;
    });
    RolloutUploaderOptions uo;
    uo.experiment = "robot";
    uo.keep_refusals = true;  // as the bridge's
    uploader = std::make_unique<RolloutUploader>(client.get(), uo);
  }
  ~Link() { uploader->Close(absl::ZeroDuration()); }
};

TEST(ClientRolloutSenderTest, RetriedUploadsWhileTheLearnerIsAwayQueueEachIdOnce) {
  Link l;
  l.stub->FailAlways("SubmitRollouts", grpc::StatusCode::UNAVAILABLE);
  ClientRolloutSender sender(l.uploader.get(), RealClock());
  const std::vector<Rollout> batch = {MakeRollout("a"), MakeRollout("b")};
  for (int attempt = 0; attempt < 3; ++attempt) {
    const absl::Status s =
        sender.Upload(batch, RealClock()->Now() + absl::Milliseconds(30)).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable) << s;
  }
  EXPECT_EQ(l.uploader->stats().enqueued, 2);
  l.stub->FailAlways("SubmitRollouts", grpc::StatusCode::OK);
  EXPECT_TRUE(sender.Upload(batch, RealClock()->Now() + absl::Seconds(30)).ok());
  EXPECT_THAT(l.stub->StoredIds(), ElementsAre("a", "b"));
  EXPECT_EQ(l.uploader->stats().enqueued, 2);
  EXPECT_EQ(sender.refused(), 0);
}

// The fingerprint a roll-out carries (from its policy, through the disk buffer) is what is
// sent, so the server can refuse roll-outs of another feature map.
TEST(ClientRolloutSenderTest, SendsEachRolloutsOwnFingerprint) {
  Link l;
  ClientRolloutSender sender(l.uploader.get(), RealClock());
  Rollout a = MakeRollout("a"), b = MakeRollout("b");
  a.feature_map_fingerprint = 0xabcdef12345ULL;
  ASSERT_TRUE(sender.Upload({a, b}, RealClock()->Now() + absl::Seconds(30)).ok());
  const std::vector<v1::Rollout> stored = l.stub->StoredRollouts();
  ASSERT_EQ(stored.size(), 2u);
  EXPECT_EQ(stored[0].feature_map_fingerprint(), 0xabcdef12345ULL);
  EXPECT_EQ(stored[1].feature_map_fingerprint(), 0u);
}

TEST(ClientRolloutSenderTest, ARefusedRolloutCountsAsDoneAndIsReportedById) {
  Link l;
  l.stub->RefuseId("bad");
  int acks = 0;
  ClientRolloutSender sender(l.uploader.get(), RealClock(), [&acks] { ++acks; });
  absl::StatusOr<UploadOutcome> out = sender.Upload({MakeRollout("good"), MakeRollout("bad")},
                                                    RealClock()->Now() + absl::Seconds(30));
  ASSERT_TRUE(out.ok()) << out.status();
  EXPECT_THAT(l.stub->StoredIds(), ElementsAre("good"));
  ASSERT_EQ(out->refused.size(), 1u);
  EXPECT_FALSE(out->refused.at("bad").empty());
  EXPECT_EQ(sender.refused(), 1);
  EXPECT_EQ(sender.last_refusal(), out->refused.at("bad"));
  EXPECT_EQ(acks, 1);
}

// An Upload() whose wait gave up leaves the roll-outs with the uploader, which goes on sending;
// a refusal that comes before the next Upload() is reported by that one. Before, each Upload()
// counted only the refusals during its own wait, so this one read as acknowledged (and the pump
// deleted the roll-out).
TEST(ClientRolloutSenderTest, ARefusalBetweenTwoUploadsIsReportedByTheNext) {
  Link l;
  l.stub->FailAlways("SubmitRollouts", grpc::StatusCode::UNAVAILABLE);
  ClientRolloutSender sender(l.uploader.get(), RealClock());
  const std::vector<Rollout> batch = {MakeRollout("good"), MakeRollout("bad")};
  EXPECT_EQ(sender.Upload(batch, RealClock()->Now() + absl::Milliseconds(30)).status().code(),
            absl::StatusCode::kUnavailable);
  l.stub->RefuseId("bad");
  l.stub->FailAlways("SubmitRollouts", grpc::StatusCode::OK);
  const absl::Time end = absl::Now() + absl::Seconds(30);
  while (l.uploader->stats().refused < 1 && absl::Now() < end) {
    absl::SleepFor(absl::Milliseconds(5));
  }
  ASSERT_EQ(l.uploader->stats().refused, 1);
  absl::StatusOr<UploadOutcome> out = sender.Upload(batch, RealClock()->Now() + absl::Seconds(30));
  ASSERT_TRUE(out.ok()) << out.status();
  EXPECT_EQ(out->refused.size(), 1u);
  EXPECT_EQ(out->refused.count("bad"), 1u);
  EXPECT_EQ(sender.refused(), 1);
  EXPECT_THAT(l.stub->StoredIds(), ElementsAre("good"));
  EXPECT_EQ(l.uploader->stats().enqueued, 2);
}

TEST(CachedPolicySourceTest, ServesNothingBeforeTheFirstRefreshThenTheCachedPolicy) {
  Link l;
  ManualClock clock;
  PolicyCache cache(l.client.get(), {"robot", "bridge", 2, 1});
  CachedPolicySource source(&cache, &clock);
  EXPECT_EQ(source.GetPolicy().policy, nullptr);
  EXPECT_EQ(source.LastContact(), absl::InfinitePast());
  l.stub->Publish(testing_util::ExploratoryPolicyProto("robot", 2, 1.0, 3));
  clock.AdvanceBy(absl::Seconds(5));
  CallOptions once;
  once.max_attempts = 1;
  absl::StatusOr<bool> r = source.RefreshNow(once);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(*r);
  const PolicySource::Current c = source.GetPolicy();
  ASSERT_NE(c.policy, nullptr);
  EXPECT_EQ(c.version, 3);
  EXPECT_EQ(c.policy->state_dim(), 2);
  EXPECT_EQ(c.fingerprint, static_cast<const GaussianPolicy&>(*c.policy).features().fingerprint());
  EXPECT_NE(c.fingerprint, 0u);
  EXPECT_EQ(source.LastContact(), clock.Now());
  // A failed refresh keeps the policy and the last contact, and says why.
  l.stub->FailNext("GetPolicy", {grpc::StatusCode::UNAVAILABLE});
  clock.AdvanceBy(absl::Seconds(5));
  EXPECT_FALSE(source.RefreshNow(once).ok());
  EXPECT_EQ(source.GetPolicy().version, 3);
  EXPECT_EQ(source.LastContact(), clock.Now() - absl::Seconds(5));
  EXPECT_FALSE(source.last_error().empty());
}

// With a contact clock of its own (a --lockstep bridge: the loop's clock runs ahead of real
// time), the last contact's age is the contact clock's, given on the loop's clock (before, ten
// seconds of simulated time made a learner that answered a second ago "unreachable").
TEST(CachedPolicySourceTest, TheContactsAgeIsMeasuredOnTheContactClock) {
  Link l;
  ManualClock loop_clock, real_clock;
  PolicyCache cache(l.client.get(), {"robot", "bridge", 2, 1});
  CachedPolicySource source(&cache, &loop_clock, &real_clock);
  EXPECT_EQ(source.LastContact(), absl::InfinitePast());
  source.NoteContact();
  loop_clock.AdvanceBy(absl::Seconds(10));
  real_clock.AdvanceBy(absl::Seconds(1));
  EXPECT_EQ(source.LastContact(), loop_clock.Now() - absl::Seconds(1));
  source.NoteContact();
  EXPECT_EQ(source.LastContact(), loop_clock.Now());
}

// An evaluation's source keeps the first version it got (a newer one published mid-evaluation
// must not take over its later roll-outs); before it has one, it asks as usual.
TEST(CachedPolicySourceTest, FrozenOnceHeldKeepsTheFirstVersion) {
  Link l;
  ManualClock clock;
  PolicyCache cache(l.client.get(), {"robot", "bridge", 2, 1});
  CachedPolicySource source(&cache, &clock);
  source.FreezeOnceHeld();
  CallOptions once;
  once.max_attempts = 1;
  l.stub->Publish(testing_util::ExploratoryPolicyProto("robot", 2, 1.0, 3));
  ASSERT_TRUE(*source.RefreshNow(once));
  l.stub->Publish(testing_util::ExploratoryPolicyProto("robot", 2, 1.0, 4));
  EXPECT_FALSE(*source.RefreshNow(once));
  EXPECT_EQ(source.GetPolicy().version, 3);
  EXPECT_EQ(source.version(), 3);
  // It needs the learner no more, so it never looks unreachable (in --lockstep nothing else
  // noted contact between roll-outs, and the loop cut evaluation roll-outs with a hold).
  clock.AdvanceBy(absl::Hours(1));
  EXPECT_EQ(source.LastContact(), clock.Now());
  // Not frozen: the newer one is taken.
  PolicyCache other_cache(l.client.get(), {"robot", "bridge", 2, 1});
  CachedPolicySource other(&other_cache, &clock);
  ASSERT_TRUE(*other.RefreshNow(once));
  EXPECT_EQ(other.GetPolicy().version, 4);
}

}  // namespace
}  // namespace reps
