// Learning end to end with the real NP-REPS learner: a LearnerServer on a free loopback port,
// one on-policy worker that fetches each policy over gRPC, decodes it with client/rpc, runs it
// on a small stochastic regulation task (1-D point mass: s' = clip(s + 0.2 a) + noise, reward
// -s^2 - 0.01 a^2, reset with probability 1 - gamma) and submits its roll-outs; after each batch
// that completes an update it waits for the new version, so the run is deterministic. Small
// feature counts keep it fast. Two tests: the default method learns over several iterations,
// and METHOD_FEATURES_EXACT_DUAL publishes a feature policy on its own map.
#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/rpc/convert.h"
#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "server/service/learner_server.h"
#include "server/service/learner_updater.h"
#include "tests/service/fake_updater.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using testing_util::TempDir;

v1::ExperimentConfig PointMass() {
  v1::ExperimentConfig c;
  c.set_name("point-mass");
  c.mutable_observation()->set_dim(1);
  c.mutable_action_bounds()->add_low(-1);
  c.mutable_action_bounds()->add_high(1);
  c.set_gamma(0.9);
  c.set_epsilon(0.5);
  c.set_exploration_std(1.0);
  c.mutable_features()->set_value(40);
  c.mutable_features()->set_embedding(40);
  c.mutable_features()->set_policy(40);
  c.set_initial_rollouts(20);
  c.set_rollouts_per_update(10);
  c.set_window_rollouts(20);
  c.set_max_rollout_steps(200);
  c.set_seed(3);
  return c;
}

std::unique_ptr<grpc::ClientContext> Ctx() {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  return ctx;
}

Rollout RunRollout(const GaussianPolicy& policy, int64_t version, Rng& rng, const std::string& id) {
  std::vector<double> obs{rng.Uniform(-2, 2)};
  std::vector<double> acts, rewards;
  std::vector<uint8_t> clipped;
  for (int t = 0; t < 200; ++t) {
    Eigen::VectorXd s(1);
    s(0) = obs.back();
    const ActionSample a = policy.Sample(s, rng);
    const double reward = -s(0) * s(0) - 0.01 * a.action(0) * a.action(0);
    const double next = std::clamp(s(0) + 0.2 * a.action(0), -3.0, 3.0) + rng.Normal(0, 0.05);
    acts.push_back(a.action(0));
    rewards.push_back(reward);
    clipped.push_back(a.clipped ? 1 : 0);
    obs.push_back(next);
    if (rng.Uniform() > 0.9) break;
  }
  Rollout r;
  r.id = id;
  r.worker_id = "e2e";
  r.policy_version = version;
  r.observations = Eigen::Map<Eigen::MatrixXd>(obs.data(), static_cast<Eigen::Index>(obs.size()), 1);
  r.actions = Eigen::Map<Eigen::MatrixXd>(acts.data(), static_cast<Eigen::Index>(acts.size()), 1);
  r.rewards = Eigen::Map<Eigen::VectorXd>(rewards.data(), static_cast<Eigen::Index>(rewards.size()));
  r.clipped = clipped;
  return r;
}

struct Service {
  TempDir dir;
  std::unique_ptr<LearnerServer> server;
  std::unique_ptr<v1::Learner::Stub> stub;
};

// A LearnerServer with the real learner on a free loopback port, and the experiment created.
void StartWith(const v1::ExperimentConfig& config, Service* service) {
  LearnerServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.data_dir = service->dir.File("data");
  options.manager.idle_poll = absl::Milliseconds(50);
  auto server = LearnerServer::Start(options, LearnerUpdaterFactory());
  ASSERT_TRUE(server.ok()) << server.status();
  service->server = *std::move(server);
  service->stub = v1::Learner::NewStub(
      grpc::CreateChannel(service->server->address(), grpc::InsecureChannelCredentials()));
  v1::CreateExperimentRequest req;
  *req.mutable_config() = config;
  v1::CreateExperimentResponse resp;
  grpc::Status s = service->stub->CreateExperiment(Ctx().get(), req, &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
}

// The worker: `iterations` rounds of fetching the newest policy (the feature map regenerated
// from its spec) and submitting the roll-outs that complete the next update (20, then 10), each
// round waiting for that update, so the run is deterministic; then the last policy is fetched.
void RunWorker(v1::Learner::Stub& stub, const std::string& experiment, int iterations,
               std::optional<GaussianPolicy>* policy) {
  Rng rng(7);
  int64_t version = 0;
  int next_id = 0;
  for (int round = 0; round <= iterations; ++round) {
    v1::GetPolicyRequest get;
    get.set_experiment(experiment);
    get.set_if_newer_than(version);
    get.set_regenerates_feature_maps(true);
    get.set_worker_id("e2e");
    v1::GetPolicyResponse got;
    ASSERT_TRUE(stub.GetPolicy(Ctx().get(), get, &got).ok());
    ASSERT_TRUE(got.has_policy()) << "round " << round;
    absl::StatusOr<GaussianPolicy> decoded = PolicyFromProto(got.policy());
    ASSERT_TRUE(decoded.ok()) << decoded.status();
    *policy = *std::move(decoded);
    version = got.version();
    if (round == iterations) break;
    const int n = round == 0 ? 20 : 10;
    v1::SubmitRolloutsRequest submit;
    submit.set_experiment(experiment);
    for (int i = 0; i < n; ++i) {
      Rollout r = RunRollout(**policy, version, rng, absl::StrCat("r", next_id++));
      RolloutToProto(r, (*policy)->features().fingerprint(), submit.add_rollouts());
    }
    v1::SubmitRolloutsResponse submitted;
    grpc::Status s = stub.SubmitRollouts(Ctx().get(), submit, &submitted);
    ASSERT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(submitted.accepted(), static_cast<uint32_t>(n));
    // Wait (bounded) for the update this batch completed; it may publish nothing, then the
    // version stays.
    ASSERT_TRUE(testing_util::WaitUntil(
        [&] {
          v1::GetStatusRequest sreq;
          sreq.set_experiment(experiment);
          v1::GetStatusResponse status;
          return stub.GetStatus(Ctx().get(), sreq, &status).ok() &&
                 status.experiments(0).iteration() == round + 1;
        },
        absl::Seconds(300)));
  }
}

TEST(LearningEndToEndTest, LearningProgressesOverSeveralIterations) {
  Service service;
  ASSERT_NO_FATAL_FAILURE(StartWith(PointMass(), &service));
  v1::Learner::Stub* stub = service.stub.get();
  std::optional<GaussianPolicy> policy;
  const int kIterations = 8;
  ASSERT_NO_FATAL_FAILURE(RunWorker(*stub, "point-mass", kIterations, &policy));
  v1::GetStatusRequest sreq;
  sreq.set_experiment("point-mass");
  sreq.set_include_curve(true);
  v1::GetStatusResponse status;
  ASSERT_TRUE(stub->GetStatus(Ctx().get(), sreq, &status).ok());
  const v1::ExperimentStatus& st = status.experiments(0);
  EXPECT_EQ(st.iteration(), kIterations);
  ASSERT_EQ(st.curve_size(), kIterations);
  int feasible = 0;
  for (const v1::IterationMetrics& m : st.curve()) {
    SCOPED_TRACE(absl::StrCat("iteration ", m.iteration(), ": ", m.message()));
    feasible += m.feasible() ? 1 : 0;
    if (m.feasible()) {
      EXPECT_GT(m.eta(), 0);
      EXPECT_LE(m.kl(), 0.5 * 1.05);  // the KL bound of Eq. 4 holds
      EXPECT_GT(m.ess(), 1);
    }
    EXPECT_EQ(m.num_rollouts(), 20u);
  }
  EXPECT_GE(feasible, kIterations - 1);
  EXPECT_EQ(st.policy_version(), 1 + feasible);
  // The learned policy pushes the state towards 0, and the training reward improved on the
  // exploratory policy's.
  ASSERT_TRUE(policy.has_value());
  EXPECT_FALSE(policy->is_exploratory());
  EXPECT_LT(policy->Mean(Eigen::VectorXd::Constant(1, 1.5))(0),
            policy->Mean(Eigen::VectorXd::Constant(1, -1.5))(0));
  // Iteration 1 learned from the exploratory roll-outs; later ones from the learned policies.
  const double exploratory = st.curve(0).mean_reward_new();
  double late = 0;
  for (int i = kIterations - 3; i < kIterations; ++i) late += st.curve(i).mean_reward_new() / 3;
  EXPECT_GT(late, exploratory);
  EXPECT_TRUE(service.server->Shutdown());
}

// METHOD_FEATURES_EXACT_DUAL through the service (deploy/experiments/pendulum-exact-dual.textproto
// ships 1500 policy features against V's 500): each update's dual on exact kernels, and what
// workers get is a feature policy on the policy's own, larger map, which they rebuild from its
// spec and run. The same config with METHOD_FOURIER_FEATURES learns from the same first window
// (the exploratory roll-outs do not depend on the method) and solves another dual there.
TEST(LearningEndToEndTest, TheExactDualMethodPublishesAFeaturePolicyOnItsOwnMap) {
  auto run = [](v1::Method method, v1::ExperimentStatus* st, std::optional<GaussianPolicy>* p) {
    v1::ExperimentConfig config = PointMass();
    config.set_method(method);
    config.mutable_features()->set_policy(120);  // V's and the embedding's maps keep 40
    Service service;
    ASSERT_NO_FATAL_FAILURE(StartWith(config, &service));
    ASSERT_NO_FATAL_FAILURE(RunWorker(*service.stub, "point-mass", 3, p));
    v1::GetStatusRequest sreq;
    sreq.set_experiment("point-mass");
    sreq.set_include_curve(true);
    v1::GetStatusResponse status;
    ASSERT_TRUE(service.stub->GetStatus(Ctx().get(), sreq, &status).ok());
    *st = status.experiments(0);
    EXPECT_TRUE(service.server->Shutdown());
  };
  v1::ExperimentStatus exact_dual, features;
  std::optional<GaussianPolicy> policy, features_policy;
  ASSERT_NO_FATAL_FAILURE(run(v1::METHOD_FEATURES_EXACT_DUAL, &exact_dual, &policy));
  ASSERT_NO_FATAL_FAILURE(run(v1::METHOD_FOURIER_FEATURES, &features, &features_policy));
  ASSERT_EQ(exact_dual.curve_size(), 3);
  for (const v1::IterationMetrics& m : exact_dual.curve()) {
    SCOPED_TRACE(absl::StrCat("iteration ", m.iteration(), ": ", m.message()));
    EXPECT_TRUE(m.feasible());
    EXPECT_LE(m.kl(), 0.5 * 1.05);
  }
  EXPECT_EQ(exact_dual.policy_version(), 4);
  ASSERT_GE(features.curve_size(), 1);
  EXPECT_EQ(exact_dual.curve(0).num_transitions(), features.curve(0).num_transitions());
  EXPECT_EQ(exact_dual.curve(0).mean_reward_new(), features.curve(0).mean_reward_new());
  EXPECT_NE(exact_dual.curve(0).eta(), features.curve(0).eta()) << "the method did not arrive";
  ASSERT_TRUE(features_policy.has_value());
  EXPECT_NE(policy->Mean(Eigen::VectorXd::Constant(1, 1.0))(0),
            features_policy->Mean(Eigen::VectorXd::Constant(1, 1.0))(0));
  ASSERT_TRUE(policy.has_value());
  EXPECT_FALSE(policy->is_exploratory());
  EXPECT_EQ(policy->features().num_features(), 120);
  EXPECT_LT(policy->Mean(Eigen::VectorXd::Constant(1, 1.5))(0),
            policy->Mean(Eigen::VectorXd::Constant(1, -1.5))(0));
}

}  // namespace
}  // namespace reps
