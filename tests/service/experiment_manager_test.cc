#include "server/service/experiment_manager.h"

#include <sqlite3.h>

#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "client/rpc/convert.h"
#include "client/runtime/policy_divergence.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/service/fake_updater.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing_util::FakeFactory;
using testing_util::ExploratoryPolicyProto;
using testing_util::FakeLearnerState;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;
using testing_util::WaitUntil;

class ExperimentManagerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    fake_ = std::make_shared<FakeLearnerState>();
    Open();
  }
  void TearDown() override {
    fake_->SetBlock(false);
    Close();
  }
  void Open() {
    RolloutStoreOptions store_options{dir_.File("learner.db")};
    store_options.max_pages = max_pages_;
    store_options.busy_timeout = busy_timeout_;
    auto store = RolloutStore::Open(store_options);
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = std::shared_ptr<RolloutStore>(std::move(*store));
    ExperimentManagerOptions options;
    options.idle_poll = absl::Milliseconds(50);
    options.max_message_bytes = 1 << 20;
    options.active_worker_window = active_worker_window_;
    auto m = ExperimentManager::Create(options, store_, FakeFactory(fake_));
    ASSERT_TRUE(m.ok()) << m.status();
    manager_ = std::move(*m);
  }
  void Close() {
    if (manager_) {
      EXPECT_TRUE(manager_->Shutdown(absl::Seconds(30)));
    }
    manager_.reset();
    if (store_) store_->Close();
    store_.reset();
  }

  absl::StatusOr<v1::SubmitRolloutsResponse> Submit(const std::string& experiment,
                                                    std::vector<v1::Rollout> rollouts) {
    v1::SubmitRolloutsRequest req;
    req.set_experiment(experiment);
    for (v1::Rollout& r : rollouts) *req.add_rollouts() = std::move(r);
    return manager_->SubmitRollouts(req);
  }
  // Submits n valid roll-outs with ids prefix0..prefix(n-1).
  void SubmitN(const std::string& experiment, const std::string& prefix, int n,
               int64_t version = 1, const std::string& worker = "w0") {
    std::vector<v1::Rollout> batch;
    for (int i = 0; i < n; ++i) {
      batch.push_back(MakeRolloutProto(absl::StrCat(prefix, i), 3 + i % 4, 2, 1, version, worker));
    }
    auto r = Submit(experiment, std::move(batch));
    ASSERT_TRUE(r.ok()) << r.status();
  }
  v1::ExperimentStatus Status(const std::string& experiment) {
    v1::GetStatusRequest req;
    req.set_experiment(experiment);
    req.set_include_curve(true);
    auto s = manager_->GetStatus(req);
    EXPECT_TRUE(s.ok()) << s.status();
    return s.ok() ? s->experiments(0) : v1::ExperimentStatus();
  }
  int64_t Version(const std::string& experiment) { return Status(experiment).policy_version(); }
  bool WaitVersion(const std::string& experiment, int64_t v) {
    return WaitUntil([&] { return Version(experiment) >= v; });
  }
  void Create(const v1::ExperimentConfig& c) {
    auto r = manager_->CreateExperiment(c);
    ASSERT_TRUE(r.ok()) << r.status();
  }

  TempDir dir_;
  absl::Duration active_worker_window_ = absl::Minutes(2);
  int64_t max_pages_ = 0;  // the store's size cap at the next Open()
  absl::Duration busy_timeout_ = absl::Seconds(10);  // the store's, at the next Open()
  std::shared_ptr<FakeLearnerState> fake_;
  std::shared_ptr<RolloutStore> store_;
  std::unique_ptr<ExperimentManager> manager_;
};

TEST_F(ExperimentManagerTest, NewExperimentServesExploratoryPolicyVersionOne) {
  Create(SmallConfig("a"));
  v1::GetPolicyRequest req;
  req.set_experiment("a");
  auto p = manager_->GetPolicy(req);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->version(), 1);
  ASSERT_TRUE(p->has_policy());
  EXPECT_TRUE(p->policy().exploratory());
  EXPECT_EQ(p->policy().noise_variance(), 1.0);  // exploration_std 1
  EXPECT_EQ(p->policy().iteration(), 0);
  auto e = manager_->GetExperiment("a");
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->config().window_rollouts(), 4u);
  EXPECT_EQ(e->config().method(), v1::METHOD_FOURIER_FEATURES);  // defaults filled in
}

TEST_F(ExperimentManagerTest, UpdatesAfterInitialThenEveryBatchOnTheNewestWindow) {
  Create(SmallConfig("a", /*initial=*/4, /*per_update=*/2, /*window=*/4));
  SubmitN("a", "x", 3);
  EXPECT_EQ(Status("a").rollouts_until_update(), 1);
  EXPECT_EQ(fake_->Calls(), 0);
  SubmitN("a", "y", 1);
  ASSERT_TRUE(WaitVersion("a", 2));
  {
    absl::MutexLock lock(&fake_->mu);
    ASSERT_EQ(fake_->windows.size(), 1u);
    EXPECT_EQ(fake_->windows[0], (std::vector<std::string>{"x0", "x1", "x2", "y0"}));
  }
  v1::ExperimentStatus s = Status("a");
  EXPECT_EQ(s.iteration(), 1);
  EXPECT_EQ(s.rollouts_waiting(), 0);
  EXPECT_EQ(s.rollouts_until_update(), 2);
  ASSERT_EQ(s.curve_size(), 1);
  EXPECT_EQ(s.curve(0).policy_version(), 2);
  EXPECT_EQ(s.curve(0).num_rollouts(), 4u);
  EXPECT_EQ(s.curve(0).window_last_seq(), 4);
  SubmitN("a", "z", 1, /*version=*/2);
  EXPECT_EQ(Status("a").rollouts_until_update(), 1);
  SubmitN("a", "q", 1, 2);
  ASSERT_TRUE(WaitVersion("a", 3));
  absl::MutexLock lock(&fake_->mu);
  ASSERT_EQ(fake_->windows.size(), 2u);
  EXPECT_EQ(fake_->windows[1], (std::vector<std::string>{"x2", "y0", "z0", "q0"}));
}

// The policy's draws before clipping travel from the worker through storage to the learner's
// window; roll-outs without them arrive without them.
TEST_F(ExperimentManagerTest, RawActionsReachTheLearnersWindow) {
  Create(SmallConfig("a", /*initial=*/2, /*per_update=*/2, /*window=*/2));
  std::vector<v1::Rollout> batch = {MakeRolloutProto("d0", 3), MakeRolloutProto("n0", 3)};
  for (float v : {41.5f, -0.5f, 1.75f}) batch[0].add_raw_actions(v);
  ASSERT_TRUE(Submit("a", std::move(batch)).ok());
  ASSERT_TRUE(WaitVersion("a", 2));
  absl::MutexLock lock(&fake_->mu);
  ASSERT_EQ(fake_->raw_actions.size(), 1u);
  ASSERT_EQ(fake_->raw_actions[0].size(), 2u);
  Eigen::MatrixXd want(3, 1);
  want << 41.5, -0.5, 1.75;
  EXPECT_EQ(fake_->raw_actions[0][0], want);
  EXPECT_EQ(fake_->raw_actions[0][1].size(), 0);
}

// Each published version's KL from the version served before it, over the states of the
// update's window, is in the curve (and survives a restart); an update that publishes nothing
// has none.
TEST_F(ExperimentManagerTest, ThePolicyKlIsTheNewVersionsFromTheOneServedBeforeOverTheWindow) {
  Create(SmallConfig("a", /*initial=*/2, /*per_update=*/2, /*window=*/2));
  const auto newest = [&]() -> GaussianPolicy {
    v1::GetPolicyRequest get;
    get.set_experiment("a");
    auto p = manager_->GetPolicy(get);
    EXPECT_TRUE(p.ok()) << p.status();
    absl::StatusOr<GaussianPolicy> decoded = PolicyFromProto(p->policy());
    EXPECT_TRUE(decoded.ok()) << decoded.status();
    return *std::move(decoded);
  };
  const auto states_of = [](const std::vector<v1::Rollout>& protos) {
    std::vector<Rollout> window;
    for (const v1::Rollout& p : protos) window.push_back(*RolloutFromProto(p, 2, 1));
    return WindowActionStates(window);
  };
  const GaussianPolicy v1 = newest();
  ASSERT_TRUE(v1.is_exploratory());
  std::vector<v1::Rollout> first = {MakeRolloutProto("x0", 3), MakeRolloutProto("x1", 5)};
  ASSERT_TRUE(Submit("a", first).ok());
  ASSERT_TRUE(WaitVersion("a", 2));
  const GaussianPolicy v2 = newest();
  std::vector<v1::Rollout> second = {MakeRolloutProto("y0", 4, 2, 1, 2),
                                     MakeRolloutProto("y1", 2, 2, 1, 2)};
  ASSERT_TRUE(Submit("a", second).ok());
  ASSERT_TRUE(WaitVersion("a", 3));
  const GaussianPolicy v3 = newest();
  const double want_2 = *MeanPolicyKl(v2, v1, states_of(first));
  const double want_3 = *MeanPolicyKl(v3, v2, states_of(second));
  EXPECT_GT(std::abs(want_2 - want_3), 1e-6);  // the two updates moved differently
  v1::ExperimentStatus s = Status("a");
  ASSERT_EQ(s.curve_size(), 2);
  ASSERT_TRUE(s.curve(0).has_policy_kl());
  ASSERT_TRUE(s.curve(1).has_policy_kl());
  EXPECT_NEAR(s.curve(0).policy_kl(), want_2, 1e-12 * (1 + want_2));
  EXPECT_NEAR(s.curve(1).policy_kl(), want_3, 1e-12 * (1 + want_3));
  EXPECT_THAT(manager_->RenderMetrics(), HasSubstr("reps_last_update_policy_kl{experiment=\"a\"} "));

  fake_->SetMode(FakeLearnerState::Mode::kInfeasible);
  SubmitN("a", "z", 2, 3);
  ASSERT_TRUE(WaitUntil([&] { return Status("a").iteration() == 3; }));
  Close();
  Open();
  s = Status("a");
  ASSERT_EQ(s.curve_size(), 3);
  EXPECT_NEAR(s.curve(1).policy_kl(), want_3, 1e-12 * (1 + want_3));
  EXPECT_FALSE(s.curve(2).has_policy_kl());
}

// METHOD_EXACT's policy is a kernel GP no worker can run: refused at creation, and an update
// that yields no feature policy (a stored METHOD_EXACT experiment) publishes nothing and is not
// counted feasible.
TEST_F(ExperimentManagerTest, MethodExactIsRefusedAndAnUpdateWithoutAFeaturePolicyIsNotFeasible) {
  v1::ExperimentConfig exact = SmallConfig("e");
  exact.set_method(v1::METHOD_EXACT);
  auto refused = manager_->CreateExperiment(exact);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(refused.status().message(), HasSubstr("method is METHOD_EXACT"));
  EXPECT_THAT(refused.status().message(), HasSubstr("METHOD_FEATURES_EXACT_DUAL"));
  exact.set_method(v1::METHOD_FEATURES_EXACT_DUAL);
  Create(exact);

  fake_->SetMode(FakeLearnerState::Mode::kKernelOnly);
  SubmitN("e", "x", 4);
  ASSERT_TRUE(WaitUntil([&] { return Status("e").iteration() == 1; }));
  const v1::ExperimentStatus s = Status("e");
  EXPECT_EQ(s.policy_version(), 1);
  ASSERT_EQ(s.curve_size(), 1);
  EXPECT_FALSE(s.curve(0).feasible());
  EXPECT_EQ(s.curve(0).policy_version(), 0);
  EXPECT_FALSE(s.curve(0).has_policy_kl());
  EXPECT_THAT(s.curve(0).message(), HasSubstr("no feature policy"));
  EXPECT_THAT(manager_->RenderMetrics(), HasSubstr("reps_last_update_feasible{experiment=\"e\"} 0\n"));
}

// An experiment stored with METHOD_EXACT before the refusal still loads, and the file that
// created it is still accepted at the next start (it finds the stored experiment).
TEST_F(ExperimentManagerTest, AMethodExactExperimentStoredBeforeTheRefusalStillLoads) {
  v1::ExperimentConfig exact = SmallConfig("old-exact");
  exact.set_method(v1::METHOD_EXACT);
  ASSERT_TRUE(store_
                  ->CreateExperiment(WithDefaults(exact),
                                     ExploratoryPolicyProto("old-exact", 2, 1.0), 1)
                  .ok());
  Close();
  Open();
  auto loaded = manager_->GetExperiment("old-exact");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->config().method(), v1::METHOD_EXACT);
  auto again = manager_->CreateExperiment(exact);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_FALSE(again->created());
}

// The policy's size check counts the feature matrices a worker that does not regenerate maps
// receives (Omega: L x 601 here, and b): with the test's 1 MiB limit and 601 observation dims,
// 186 policy features fit and 187 do not (without the matrices up to 508 would have passed).
TEST_F(ExperimentManagerTest, ThePolicySizeCheckCountsTheFeatureMatrices) {
  v1::ExperimentConfig c = SmallConfig("big");
  c.mutable_observation()->set_dim(601);
  c.mutable_observation()->clear_periodic_dims();
  c.mutable_features()->set_policy(187);
  auto refused = manager_->CreateExperiment(c);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(refused.status().message(), HasSubstr("features.policy is 187"));
  EXPECT_THAT(refused.status().message(), HasSubstr("feature matrices"));
  EXPECT_THAT(refused.status().message(), HasSubstr("raise --max_message_bytes"));
  c.mutable_features()->set_policy(186);
  Create(c);
}

TEST_F(ExperimentManagerTest, InfeasibleUpdateKeepsThePreviousPolicyAndSaysWhy) {
  fake_->SetMode(FakeLearnerState::Mode::kInfeasible);
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4);
  ASSERT_TRUE(WaitUntil([&] { return Status("a").iteration() == 1; }));
  v1::ExperimentStatus s = Status("a");
  EXPECT_EQ(s.policy_version(), 1);
  EXPECT_FALSE(s.last_update().feasible());
  EXPECT_FALSE(s.last_update().update_failed());  // the dual ran: eta, KL and ESS are its own
  EXPECT_EQ(s.last_update().policy_version(), 0);
  EXPECT_THAT(s.state(), HasSubstr("published no policy: fake: no eta meets the KL bound"));
  EXPECT_THAT(s.state(), HasSubstr("version 1 stays"));
  // A learner error is recorded the same way and does not stop the next iteration.
  fake_->SetMode(FakeLearnerState::Mode::kError);
  SubmitN("a", "y", 2);
  ASSERT_TRUE(WaitUntil([&] { return Status("a").iteration() == 2; }));
  EXPECT_THAT(Status("a").last_update().message(), HasSubstr("fake learner error"));
  EXPECT_TRUE(Status("a").last_update().update_failed());
  fake_->SetMode(FakeLearnerState::Mode::kFeasible);
  SubmitN("a", "z", 2);
  ASSERT_TRUE(WaitVersion("a", 2));
  EXPECT_EQ(Status("a").iteration(), 3);
}

TEST_F(ExperimentManagerTest, RpcsKeepAnsweringWhileAnUpdateRuns) {
  fake_->SetBlock(true);
  Create(SmallConfig("a"));
  Create(SmallConfig("b"));
  SubmitN("a", "x", 4);
  ASSERT_TRUE(WaitUntil([&] { return fake_->Blocked(); }));
  EXPECT_TRUE(Status("a").update_running());
  EXPECT_THAT(Status("a").state(), HasSubstr("updating"));
  // The learner thread is inside Update(): every other path still answers.
  v1::GetPolicyRequest get;
  get.set_experiment("a");
  get.set_if_newer_than(1);
  auto p = manager_->GetPolicy(get);
  ASSERT_TRUE(p.ok());
  EXPECT_FALSE(p->has_policy());
  SubmitN("a", "more", 3);
  SubmitN("b", "other", 2);
  EXPECT_EQ(Status("a").rollouts_total(), 7);
  EXPECT_EQ(manager_->ListExperiments().experiments_size(), 2);
  fake_->SetBlock(false);
  ASSERT_TRUE(WaitVersion("a", 2));
  // The 3 roll-outs that arrived during the update are waiting; the next needs 2 → it runs.
  ASSERT_TRUE(WaitVersion("a", 3));
}

TEST_F(ExperimentManagerTest, RestartResumesIterationVersionRolloutsAndWorkers) {
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4, 1, "robot-1");
  ASSERT_TRUE(WaitVersion("a", 2));
  SubmitN("a", "y", 1, 2, "sim-2");
  const v1::ExperimentStatus before = Status("a");
  Close();
  Open();
  const v1::ExperimentStatus after = Status("a");
  EXPECT_EQ(after.iteration(), before.iteration());
  EXPECT_EQ(after.policy_version(), 2);
  EXPECT_EQ(after.rollouts_total(), 5);
  EXPECT_EQ(after.rollouts_waiting(), 1);
  EXPECT_EQ(after.window_rollouts(), 4u);
  EXPECT_EQ(after.window_transitions(), before.window_transitions());
  ASSERT_EQ(after.workers_size(), 2);
  EXPECT_EQ(after.workers(0).worker_id(), "sim-2");
  EXPECT_EQ(after.workers(0).policy_lag(), 0);
  EXPECT_EQ(after.workers(1).policy_lag(), 1);
  EXPECT_EQ(after.curve_size(), 1);
  v1::GetPolicyRequest get;
  get.set_experiment("a");
  auto p = manager_->GetPolicy(get);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->policy().version(), 2);
  EXPECT_EQ(p->policy().iteration(), 1);
  // Learning continues from there.
  SubmitN("a", "z", 1, 2);
  ASSERT_TRUE(WaitVersion("a", 3));
  EXPECT_EQ(Status("a").iteration(), 2);
}

// Clipped actions travel as floats: one at a bound that is not a float (0.1) is stored, and so is
// one a float's rounding past it; past the slack it is refused (the table of bad submissions).
TEST_F(ExperimentManagerTest, ActionsAtTheBoundsAreStoredWhateverTheFloatRounding) {
  v1::ExperimentConfig c = SmallConfig("a", 10, 2, 10);
  c.mutable_action_bounds()->set_low(0, -0.1);
  c.mutable_action_bounds()->set_high(0, 0.1);
  Create(c);
  v1::Rollout r = MakeRolloutProto("edge", 3);
  r.set_actions(0, static_cast<float>(0.1));   // 0.100000001 as a float
  r.set_actions(1, static_cast<float>(-0.1));
  r.set_actions(2, 0.f);
  auto ok = Submit("a", {r});
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->accepted(), 1u);
  r.set_id("past");
  r.set_actions(0, 0.1001f);
  EXPECT_EQ(Submit("a", {r}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(ExperimentManagerTest, DuplicateIdsAreAcknowledgedButNotStoredTwice) {
  Create(SmallConfig("a", 10, 2, 10));
  SubmitN("a", "x", 3);
  std::vector<v1::Rollout> again;
  for (int i = 0; i < 3; ++i) again.push_back(MakeRolloutProto(absl::StrCat("x", i), 5));
  again.push_back(MakeRolloutProto("new", 5));
  auto r = Submit("a", again);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->accepted(), 1u);
  EXPECT_EQ(r->duplicate_ids_size(), 3);
  EXPECT_EQ(Status("a").rollouts_total(), 4);
  EXPECT_EQ(*store_->CountRollouts(1), 4);
}

// A full disk is the learner's trouble, not the batch's: it answers UNAVAILABLE, which clients
// retry with the same roll-outs, stores nothing of the batch, and stores it once there is room.
// Before, the store's RESOURCE_EXHAUSTED / INTERNAL went out as they were: final refusals, so
// workers dropped the roll-outs and the robot bridge deleted them from its disk buffer.
TEST_F(ExperimentManagerTest, AFullStoreAnswersUnavailableAndTheSameBatchIsStoredLater) {
  Create(SmallConfig("a", 1000, 10, 30));
  SubmitN("a", "before", 2);
  Close();
  max_pages_ = 1;  // no room beyond the file's size at open
  Open();
  std::vector<v1::Rollout> batch;
  for (int i = 0; i < 100; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("x", i), 100));
  auto full = Submit("a", batch);
  EXPECT_EQ(full.status().code(), absl::StatusCode::kUnavailable) << full.status();
  EXPECT_THAT(std::string(full.status().message()),
              HasSubstr("could not store the batch (sqlite"));
  EXPECT_THAT(std::string(full.status().message()), HasSubstr("full"));
  EXPECT_EQ(Status("a").rollouts_total(), 2);
  EXPECT_EQ(*store_->CountRollouts(1), 2);
  Close();
  max_pages_ = 0;
  Open();
  auto later = Submit("a", batch);
  ASSERT_TRUE(later.ok()) << later.status();
  EXPECT_EQ(later->accepted(), 100u);
  EXPECT_EQ(Status("a").rollouts_total(), 102);
}

struct BadRollout {
  const char* what;
  void (*mutate)(v1::SubmitRolloutsRequest*);
  const char* expected;
};

TEST_F(ExperimentManagerTest, BadSubmissionsAreRefusedNamingTheFieldAndChangeNothing) {
  Create(SmallConfig("a", 10, 2, 10));
  SubmitN("a", "ok", 2);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const BadRollout cases[] = {
      {"unknown experiment", [](v1::SubmitRolloutsRequest* r) { r->set_experiment("nope"); },
       "experiment 'nope' does not exist; known experiments: [a]"},
      {"empty batch", [](v1::SubmitRolloutsRequest* r) { r->clear_rollouts(); },
       "rollouts is empty"},
      {"empty id", [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->clear_id(); },
       "rollouts[1].id '' is not valid"},
      {"id with space", [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(0)->set_id("a b"); },
       "rollouts[0].id 'a b' is not valid"},
      {"repeated id",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->set_id(r->rollouts(0).id()); },
       "rollouts[1].id 'b0' repeats rollouts[0].id"},
      {"wrong observation dims",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->add_observations(0.f); },
       "rollouts[1]: rollout 'b1': observations has 9 values; expected 8 = (3 steps + 1) x 2"},
      {"wrong action dims",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(0)->add_actions(0.f); },
       "actions has 4 values; expected 3 = 3 steps x 1 action dims"},
      {"wrong raw action count",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(0)->add_raw_actions(0.f); },
       "raw_actions has 1 values; expected 0 or 3 = 3 steps x 1 action dims"},
      {"NaN raw action",
       [](v1::SubmitRolloutsRequest* r) {
         v1::Rollout* x = r->mutable_rollouts(1);
         for (int t = 0; t < 3; ++t) x->add_raw_actions(x->actions(t));
         x->set_raw_actions(1, std::numeric_limits<float>::quiet_NaN());
       },
       "rollouts[1]: rollout 'b1': raw_actions[1][0] is nan"},
      {"NaN observation",
       [](v1::SubmitRolloutsRequest* r) {
         r->mutable_rollouts(1)->set_observations(5, std::numeric_limits<float>::quiet_NaN());
       },
       "rollouts[1]: rollout 'b1': observations[2][1] is nan"},
      {"Inf reward",
       [](v1::SubmitRolloutsRequest* r) {
         r->mutable_rollouts(0)->set_rewards(2, std::numeric_limits<double>::infinity());
       },
       "rewards[2] is inf"},
      {"reward beyond 1e100",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->set_rewards(0, -3e120); },
       "rollouts[1]: rollout 'b1': rewards[0] is -3e+120; |reward| must be at most 1e100"},
      {"no steps",
       [](v1::SubmitRolloutsRequest* r) {
         v1::Rollout* x = r->mutable_rollouts(0);
         x->clear_rewards();
         x->clear_actions();
         x->clear_clipped();
       },
       "rewards is empty"},
      {"too long",
       [](v1::SubmitRolloutsRequest* r) {
         *r->mutable_rollouts(0) = MakeRolloutProto("long", 101);
       },
       "101 steps is longer than the maximum of 100"},
      {"future version",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(0)->set_policy_version(7); },
       "rollouts[0].policy_version is 7; expected 0 (unknown) or a published version 1..1"},
      {"fingerprint",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->set_feature_map_fingerprint(99); },
       "rollouts[1].feature_map_fingerprint is 0000000000000063 but policy version 1"},
      // Bounds [-2, 2]: an action recorded unclipped (its draw belongs in raw_actions).
      {"action outside the bounds",
       [](v1::SubmitRolloutsRequest* r) { r->mutable_rollouts(1)->set_actions(2, 2.5f); },
       "rollouts[1].actions: step 2, dim 0 is 2.5, outside the experiment's action_bounds [-2, 2]"},
  };
  (void)nan;
  for (const BadRollout& bad : cases) {
    SCOPED_TRACE(bad.what);
    v1::SubmitRolloutsRequest req;
    req.set_experiment("a");
    *req.add_rollouts() = MakeRolloutProto("b0", 3);
    *req.add_rollouts() = MakeRolloutProto("b1", 3);
    bad.mutate(&req);
    auto r = manager_->SubmitRollouts(req);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(r.status().message()), HasSubstr(bad.expected));
    EXPECT_EQ(Status("a").rollouts_total(), 2);  // nothing stored, nothing changed
    EXPECT_EQ(*store_->CountRollouts(1), 2);
  }
  // The valid batch is still accepted afterwards.
  v1::SubmitRolloutsRequest req;
  req.set_experiment("a");
  *req.add_rollouts() = MakeRolloutProto("b0", 3);
  v1::GetPolicyRequest get;
  get.set_experiment("a");
  req.mutable_rollouts(0)->set_feature_map_fingerprint(
      manager_->GetPolicy(get)->policy().feature_map().fingerprint());
  EXPECT_TRUE(manager_->SubmitRollouts(req).ok());
}

TEST_F(ExperimentManagerTest, GetPolicyOmitsUnchangedPayloadAndShipsMatricesOnlyWhenUnknown) {
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4);
  ASSERT_TRUE(WaitVersion("a", 2));
  v1::GetPolicyRequest req;
  req.set_experiment("a");
  req.set_if_newer_than(2);
  auto same = manager_->GetPolicy(req);
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(same->version(), 2);
  EXPECT_FALSE(same->has_policy());

  req.set_if_newer_than(1);
  auto newer = manager_->GetPolicy(req);
  ASSERT_TRUE(newer->has_policy());
  ASSERT_TRUE(newer->policy().has_feature_matrices());  // the worker listed no fingerprint
  EXPECT_EQ(newer->policy().feature_matrices().rows(), 3u);
  const uint64_t fp = newer->policy().feature_map().fingerprint();
  absl::StatusOr<GaussianPolicy> decoded = PolicyFromProto(newer->policy());
  ASSERT_TRUE(decoded.ok()) << decoded.status();

  req.add_known_fingerprints(fp);
  EXPECT_FALSE(manager_->GetPolicy(req)->policy().has_feature_matrices());
  req.clear_known_fingerprints();
  req.set_regenerates_feature_maps(true);
  EXPECT_FALSE(manager_->GetPolicy(req)->policy().has_feature_matrices());

  // A worker ahead of the server (its store was replaced) gets the server's latest too.
  req.set_if_newer_than(50);
  auto ahead = manager_->GetPolicy(req);
  ASSERT_TRUE(ahead.ok()) << ahead.status();
  EXPECT_EQ(ahead->version(), 2);
  EXPECT_TRUE(ahead->has_policy());

  req.set_if_newer_than(-1);
  auto bad = manager_->GetPolicy(req);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("if_newer_than is -1"));
  req.set_if_newer_than(0);
  req.set_experiment("missing");
  EXPECT_THAT(std::string(manager_->GetPolicy(req).status().message()),
              HasSubstr("experiment 'missing' does not exist"));
}

TEST_F(ExperimentManagerTest, WatchSeesNewVersionsAndEndsOnDelete) {
  Create(SmallConfig("a"));
  auto watch = manager_->Watch("a");
  ASSERT_TRUE(watch.ok());
  auto first = (*watch)->Next(0, absl::Now() + absl::Seconds(5));
  ASSERT_TRUE(first.ok() && *first != nullptr);
  EXPECT_EQ((*first)->version(), 1);
  auto none = (*watch)->Next(1, absl::Now() + absl::Milliseconds(20));
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(*none, nullptr);
  SubmitN("a", "x", 4);
  auto next = (*watch)->Next(1, absl::Now() + absl::Seconds(60));
  ASSERT_TRUE(next.ok() && *next != nullptr);
  EXPECT_EQ((*next)->version(), 2);
  ASSERT_TRUE(manager_->DeleteExperiment("a").ok());
  EXPECT_EQ((*watch)->Next(2, absl::Now() + absl::Seconds(5)).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(manager_->GetExperiment("a").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(manager_->Watch("a").status().code(), absl::StatusCode::kInvalidArgument);
  // Recreating starts from scratch.
  Create(SmallConfig("a"));
  EXPECT_EQ(Version("a"), 1);
  EXPECT_EQ(Status("a").rollouts_total(), 0);
}

// A delete whose store step fails (here the database is locked by another connection) leaves the
// experiment stopped and unserved; the error says so, and deleting again finishes it. Before, the
// retry answered "does not exist" and the experiment came back at the next restart.
TEST_F(ExperimentManagerTest, ADeleteTheStoreRefusesCanBeFinishedByDeletingAgain) {
  Close();
  busy_timeout_ = absl::Milliseconds(100);
  Open();
  Create(SmallConfig("a"));
  SubmitN("a", "x", 2);
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(dir_.File("learner.db").c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  const absl::Status failed = manager_->DeleteExperiment("a");
  EXPECT_EQ(failed.code(), absl::StatusCode::kUnavailable) << failed;
  EXPECT_THAT(std::string(failed.message()),
              HasSubstr("experiment 'a' is stopped and no longer served, but the store could not "
                        "delete it"));
  EXPECT_EQ(manager_->GetExperiment("a").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(manager_->CreateExperiment(SmallConfig("a")).status().code(),
            absl::StatusCode::kFailedPrecondition);
  ASSERT_EQ(sqlite3_exec(other, "ROLLBACK", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(other);
  ASSERT_TRUE(manager_->DeleteExperiment("a").ok());
  EXPECT_EQ(manager_->DeleteExperiment("a").code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(*store_->CountRollouts(1), 0);
  // Gone from the store too: a restart does not bring it back, and the name is free.
  Close();
  Open();
  EXPECT_EQ(manager_->GetExperiment("a").status().code(), absl::StatusCode::kInvalidArgument);
  Create(SmallConfig("a"));
  EXPECT_EQ(Status("a").rollouts_total(), 0);
}

TEST_F(ExperimentManagerTest, CreateIsIdempotentForTheSameConfigOnly) {
  auto first = manager_->CreateExperiment(SmallConfig("a"));
  ASSERT_TRUE(first.ok());
  EXPECT_TRUE(first->created());
  auto again = manager_->CreateExperiment(SmallConfig("a"));
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->created());
  v1::ExperimentConfig other = SmallConfig("a");
  other.set_epsilon(0.9);
  EXPECT_EQ(manager_->CreateExperiment(other).status().code(), absl::StatusCode::kAlreadyExists);
  v1::ExperimentConfig bad = SmallConfig("b");
  bad.set_gamma(2);
  auto refused = manager_->CreateExperiment(bad);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(refused.status().message()), HasSubstr("gamma is 2"));
  v1::ExperimentConfig huge = SmallConfig("c");
  huge.mutable_observation()->set_dim(5000);
  huge.clear_observation();
  huge.mutable_observation()->set_dim(5000);
  huge.set_max_rollout_steps(1000);  // ~20 MB per roll-out, over the 1 MiB test limit
  auto too_big = manager_->CreateExperiment(huge);
  EXPECT_THAT(std::string(too_big.status().message()), HasSubstr("over the server's message limit"));
  EXPECT_EQ(manager_->num_experiments(), 1);
}

TEST_F(ExperimentManagerTest, CreateMatchesAConfigStoredBeforeNewerFieldsExisted) {
  // A server before 2026-12-23 stored configs without features.value_draw / embedding_draw
  // (WithDefaults fills them in now). Creating the same experiment from the same file again must
  // find it unchanged, not "a different config"; a real difference is still refused.
  v1::ExperimentConfig old = WithDefaults(SmallConfig("old"));
  old.mutable_features()->clear_value_draw();
  old.mutable_features()->clear_embedding_draw();
  ASSERT_TRUE(store_->CreateExperiment(old, ExploratoryPolicyProto("old", 2, 1.0), 1).ok());
  Close();
  Open();
  auto loaded = manager_->GetExperiment("old");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->config().features().value_draw(), v1::FEATURE_DRAW_IID);  // filled at load
  auto again = manager_->CreateExperiment(SmallConfig("old"));
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_FALSE(again->created());
  v1::ExperimentConfig other = SmallConfig("old");
  other.mutable_features()->set_value_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
  const absl::Status refused = manager_->CreateExperiment(other).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kAlreadyExists);
  // The refusal says which field differs and how (before: only "a different config").
  EXPECT_THAT(std::string(refused.message()),
              HasSubstr("(stored -> given: modified: features.value_draw: FEATURE_DRAW_IID -> "
                        "FEATURE_DRAW_HALTON_PAIRED)"));
}

TEST_F(ExperimentManagerTest, ShutdownAbandonsAnUpdateThatDoesNotFinishInTime) {
  fake_->SetBlock(true);
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4);
  ASSERT_TRUE(WaitUntil([&] { return fake_->Blocked(); }));
  EXPECT_FALSE(manager_->Shutdown(absl::Milliseconds(50)));
  // Nothing of the abandoned update was stored; the store closes cleanly.
  store_->Close();
  fake_->SetBlock(false);
  WaitUntil([&] { return !fake_->Blocked(); });
  auto reopened = RolloutStore::Open({dir_.File("learner.db")});
  ASSERT_TRUE(reopened.ok());
  auto st = (*reopened)->LoadState(1, 4, 4);
  ASSERT_TRUE(st.ok());
  EXPECT_TRUE(st->iterations.empty());
  EXPECT_EQ(st->total_rollouts, 4);
  manager_.reset();
}

TEST_F(ExperimentManagerTest, ShutdownWaitsForARunningUpdateToFinish) {
  fake_->SetBlock(true);
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4);
  ASSERT_TRUE(WaitUntil([&] { return fake_->Blocked(); }));
  manager_->BeginShutdown();
  fake_->SetBlock(false);
  EXPECT_TRUE(manager_->Shutdown(absl::Seconds(60)));
  auto st = store_->LoadState(1, 4, 4);
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->iterations.size(), 1u);
  EXPECT_EQ(st->latest_policy->version(), 2);
}

// ListRollouts answers only what fits the message limit (1 MiB here): the newest roll-outs,
// flagged as truncated; without observations all of them fit.
TEST_F(ExperimentManagerTest, ListRolloutsKeepsTheNewestThatFitTheMessageLimit) {
  v1::ExperimentConfig c = SmallConfig("big", 100, 10, 100);
  c.mutable_observation()->set_dim(500);
  c.set_max_rollout_steps(50);
  Create(c);
  for (int b = 0; b < 3; ++b) {
    std::vector<v1::Rollout> batch;
    for (int i = 0; i < 5; ++i) {
      batch.push_back(MakeRolloutProto(absl::StrCat("r", 5 * b + i), 50, 500, 1, 1));
    }
    ASSERT_TRUE(Submit("big", std::move(batch)).ok());
  }
  v1::ListRolloutsRequest req;
  req.set_experiment("big");
  req.set_newest(15);
  absl::StatusOr<v1::ListRolloutsResponse> r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->truncated());
  EXPECT_EQ(r->rollouts_total(), 15);
  ASSERT_GE(r->rollouts_size(), 5);
  ASSERT_LT(r->rollouts_size(), 15);
  EXPECT_LE(static_cast<int64_t>(r->ByteSizeLong()), int64_t{1} << 20);
  EXPECT_EQ(r->rollouts(r->rollouts_size() - 1).id(), "r14");  // the newest are kept
  EXPECT_EQ(r->seqs(r->seqs_size() - 1), 15);

  req.set_omit_observations(true);
  r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->truncated());
  ASSERT_EQ(r->rollouts_size(), 15);
  EXPECT_EQ(r->rollouts(0).id(), "r0");
  EXPECT_EQ(r->rollouts(0).observations_size(), 0);

  req.set_omit_observations(false);  // fewer asked than fit: not truncated
  req.set_newest(3);
  r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->truncated());
  EXPECT_EQ(r->rollouts_size(), 3);
}

// Roll-outs far shorter than the config's longest all come back when they fit (before: only as
// many as could fit at max_rollout_steps, here 1 of 15, flagged as truncated).
TEST_F(ExperimentManagerTest, ListRolloutsAnswersAsManyAsFitAtTheirActualSize) {
  v1::ExperimentConfig c = SmallConfig("long", 100, 10, 100);
  c.mutable_observation()->set_dim(20);
  c.set_max_rollout_steps(5000);  // about 0.8 MB at its largest: one fits the 1 MiB limit
  Create(c);
  for (int b = 0; b < 3; ++b) {
    std::vector<v1::Rollout> batch;
    for (int i = 0; i < 5; ++i) {
      batch.push_back(MakeRolloutProto(absl::StrCat("r", 5 * b + i), 10, 20, 1, 1));
    }
    ASSERT_TRUE(Submit("long", std::move(batch)).ok());
  }
  v1::ListRolloutsRequest req;
  req.set_experiment("long");
  req.set_newest(15);
  absl::StatusOr<v1::ListRolloutsResponse> r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->truncated());
  ASSERT_EQ(r->rollouts_size(), 15);
  for (int i = 0; i < 15; ++i) {  // oldest first, each once
    EXPECT_EQ(r->rollouts(i).id(), absl::StrCat("r", i));
    EXPECT_EQ(r->seqs(i), i + 1);
  }
  // The newest 12; and asking for more than are stored answers all of them, not truncated.
  req.set_newest(12);
  r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->rollouts_size(), 12);
  EXPECT_EQ(r->rollouts(0).id(), "r3");
  EXPECT_FALSE(r->truncated());
  req.set_newest(40);
  r = manager_->ListRollouts(req);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->rollouts_size(), 15);
  EXPECT_FALSE(r->truncated());
}

// A worker that stopped stays listed, marked inactive, and drops out of the exported lag (before,
// a stopped worker's lag grew with every update and the log's "policy lag max" with it).
TEST_F(ExperimentManagerTest, AWorkerNotSeenForTheActiveWindowIsListedButNotInTheLag) {
  Close();
  active_worker_window_ = absl::Seconds(3);
  Open();
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4, 1, "stopped");
  ASSERT_TRUE(WaitVersion("a", 2));
  absl::SleepFor(absl::Seconds(3.5));
  SubmitN("a", "y", 2, 2, "running");
  ASSERT_TRUE(WaitVersion("a", 3));
  const v1::ExperimentStatus s = Status("a");
  ASSERT_EQ(s.workers_size(), 2);
  EXPECT_EQ(s.workers(0).worker_id(), "running");  // the last seen first
  EXPECT_TRUE(s.workers(0).active());
  EXPECT_EQ(s.workers(1).worker_id(), "stopped");
  EXPECT_FALSE(s.workers(1).active());
  EXPECT_EQ(s.workers(1).policy_lag(), 2);  // still reported in the list
  const std::string text = manager_->RenderMetrics();
  EXPECT_THAT(text, HasSubstr("reps_worker_policy_lag{experiment=\"a\",worker=\"running\"} 1\n"));
  EXPECT_THAT(text, Not(HasSubstr("worker=\"stopped\"")));
  EXPECT_THAT(text, HasSubstr("reps_active_workers{experiment=\"a\"} 1\n"));
}

// Workers that wait for a long update make no call that names them: while it runs, those seen
// within the window before it started stay active (review find: an update longer than the
// window marked every waiting worker gone).
TEST_F(ExperimentManagerTest, WorkersWaitingForALongUpdateStayActive) {
  Close();
  active_worker_window_ = absl::Seconds(2);
  Open();
  fake_->SetBlock(true);
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4, 1, "waiting");
  ASSERT_TRUE(WaitUntil([&] { return fake_->Blocked(); }));
  absl::SleepFor(absl::Seconds(2.5));
  v1::ExperimentStatus s = Status("a");
  ASSERT_TRUE(s.update_running());
  ASSERT_EQ(s.workers_size(), 1);
  EXPECT_TRUE(s.workers(0).active());
  EXPECT_THAT(manager_->RenderMetrics(), HasSubstr("reps_active_workers{experiment=\"a\"} 1\n"));
  fake_->SetBlock(false);
  ASSERT_TRUE(WaitVersion("a", 2));
  // The update is over and the worker has not been seen since: gone.
  s = Status("a");
  EXPECT_FALSE(s.update_running());
  EXPECT_FALSE(s.workers(0).active());
}

TEST_F(ExperimentManagerTest, MetricsNameEveryExperimentAndWorkerLag) {
  Create(SmallConfig("a"));
  SubmitN("a", "x", 4, 1, "w\"quoted");
  ASSERT_TRUE(WaitVersion("a", 2));
  const std::string text = manager_->RenderMetrics();
  EXPECT_THAT(text, HasSubstr("reps_iteration{experiment=\"a\"} 1\n"));
  EXPECT_THAT(text, HasSubstr("reps_policy_version{experiment=\"a\"} 2\n"));
  EXPECT_THAT(text, HasSubstr("reps_rollouts_total{experiment=\"a\"} 4\n"));
  EXPECT_THAT(text, HasSubstr("reps_last_update_seconds{experiment=\"a\",phase=\"dual\"}"));
  EXPECT_THAT(text, HasSubstr("reps_worker_policy_lag{experiment=\"a\",worker=\"w\\\"quoted\"} 1\n"));
}

}  // namespace
}  // namespace reps
