// The worker library's pure parts: the environment/experiment layout check and the mean-policy
// evaluation (the demo's swing-up verdict), with hand-made controllers.
#include <algorithm>
#include <cmath>
#include <memory>
#include <utility>
#include <vector>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/rpc/convert.h"
#include "client/rpc/learner_client.h"
#include "client/rpc/rollout_uploader.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/environments.h"
#include "sim/pendulum.h"
#include "sim/worker.h"
#include "sim/worker_eval.h"
#include "tests/client/rpc_fake_stub.h"
#include "tests/sim/test_policies.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_sim::ConstantPolicy;
using testing_sim::FunctionPolicy;

ActionBounds PendulumBounds() { return (*Pendulum::Create({}))->action_bounds(); }

v1::ExperimentConfig PendulumConfig() {
  v1::ExperimentConfig c;
  c.set_name("p");
  c.mutable_observation()->set_dim(2);
  c.mutable_observation()->add_periodic_dims(0);
  c.mutable_action_bounds()->add_low(-30);
  c.mutable_action_bounds()->add_high(30);
  return c;
}

// A fake learner serving the pendulum's exploratory policy (version 1, zero mean, `stddev`),
// a client on it and an uploader to experiment "p".
struct FakeLearnerRig {
  std::shared_ptr<testing_util::FakeLearnerStub> stub =
      std::make_shared<testing_util::FakeLearnerStub>();
  std::unique_ptr<LearnerClient> client;
  std::unique_ptr<RolloutUploader> uploader;

  explicit FakeLearnerRig(double stddev, int queue_capacity = 256) {
    v1::Policy p;
    PolicyToProto(*GaussianPolicy::Exploratory(2, PendulumBounds(), stddev), {"p", 1, 0, 0},
                  false, &p);
    stub->Publish(p);
    LearnerClientOptions co;
    co.address = "fake:1";
    client = *LearnerClient::FromStub(stub, co);
    RolloutUploaderOptions uo;
    uo.experiment = "p";
    uo.queue_capacity = queue_capacity;
    uo.linger = absl::ZeroDuration();
    uploader = std::make_unique<RolloutUploader>(client.get(), uo);
  }
};

// A worker pool on the rig's fake learner, started and joined within `bound`; one that has not
// ended by then is stopped and cancelled (finished false), so a regression fails, not hangs.
struct JoinedPool {
  std::unique_ptr<Canceller> cancel = std::make_unique<Canceller>();  // outlives the pool
  std::unique_ptr<SimWorkerPool> pool;
  bool finished = false;
};
JoinedPool StartAndJoin(FakeLearnerRig& rig, const SimWorkerOptions& wo, absl::Duration bound) {
  JoinedPool j;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool = SimWorkerPool::Start(
      rig.client.get(), rig.uploader.get(), PendulumConfig(), wo, j.cancel.get());
  EXPECT_TRUE(pool.ok()) << pool.status();
  if (!pool.ok()) return j;
  j.pool = *std::move(pool);
  j.finished = j.pool->Join(bound);
  if (!j.finished) {
    j.pool->RequestStop();
    j.cancel->Cancel();
    j.pool->Join(absl::Seconds(30));
  }
  return j;
}

// Energy pumping far from upright, a PD catch near it (theta = 0 is upright).
Eigen::VectorXd SwingUp(const Eigen::VectorXd& s) {
  const double theta = std::atan2(std::sin(s(0)), std::cos(s(0)));
  const double omega = s(1);
  const double energy = 0.5 * Pendulum::kInertia * omega * omega +
                        Pendulum::kGravityTorque * std::cos(theta);
  double u;
  if (std::cos(theta) > 0.85) {
    u = -120.0 * theta - 25.0 * omega;
  } else {
    const double pump = Pendulum::kGravityTorque - energy;  // > 0: needs energy
    u = (omega >= 0 ? 1.0 : -1.0) * (pump > 0 ? 30.0 : -5.0);
  }
  return Eigen::VectorXd::Constant(1, std::clamp(u, -30.0, 30.0));
}

TEST(WorkerEvalTest, AngleFromUprightWrapsAroundTheCircle) {
  EXPECT_DOUBLE_EQ(AngleFromUpright(0.0), 0.0);
  EXPECT_NEAR(AngleFromUpright(M_PI), M_PI, 1e-12);
  EXPECT_NEAR(AngleFromUpright(2 * M_PI - 0.1), 0.1, 1e-12);
  EXPECT_NEAR(AngleFromUpright(-0.2), 0.2, 1e-12);
}

TEST(WorkerEvalTest, NoTorqueLeavesThePendulumHanging) {
  FunctionPolicy none = ConstantPolicy(2, PendulumBounds(), 0.0);
  EvaluationOptions o;
  o.episodes = 3;
  absl::StatusOr<EvaluationResult> r = EvaluateMeanPolicy(none, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->is_pendulum);
  EXPECT_FALSE(r->swings_up);
  EXPECT_NEAR(r->final_angle_from_upright, M_PI, 1e-9);
  EXPECT_EQ(r->first_upright_seconds, -1.0);
  EXPECT_EQ(r->noisy_swing_ups, 0);
  // Hanging costs -10 pi^2 per step (reward of Sec. 3.5, theta in [-pi/2, 3pi/2)), noise aside.
  EXPECT_LT(r->mean_reward_per_step, -50);
}

TEST(WorkerEvalTest, AnEnergyPumpingControllerSwingsUp) {
  FunctionPolicy controller(2, PendulumBounds(), SwingUp);
  EvaluationOptions o;
  o.episodes = 5;
  absl::StatusOr<EvaluationResult> r = EvaluateMeanPolicy(controller, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->swings_up) << r->final_angle_from_upright;
  EXPECT_LT(r->final_angle_from_upright, 0.05);
  EXPECT_GT(r->first_upright_seconds, 0.0);
  EXPECT_GT(r->noisy_swing_ups, 0);
}

TEST(WorkerEvalTest, RefusesAPolicyForAnotherEnvironment) {
  FunctionPolicy none = ConstantPolicy(3, PendulumBounds(), 0.0);
  EXPECT_THAT(std::string(EvaluateMeanPolicy(none, {}).status().message()),
              HasSubstr("the policy maps 3 observation dims"));
  EvaluationOptions bad;
  bad.steps = 0;
  EXPECT_THAT(std::string(EvaluateMeanPolicy(none, bad).status().message()),
              HasSubstr("steps = 0"));
}

TEST(WorkerTest, EnvironmentMustMatchTheExperimentsLayout) {
  std::unique_ptr<Environment> pendulum = *MakeEnvironment("pendulum");
  EXPECT_TRUE(CheckEnvironmentMatchesExperiment(*pendulum, PendulumConfig()).ok());
  v1::ExperimentConfig c = PendulumConfig();
  c.mutable_observation()->clear_periodic_dims();
  EXPECT_THAT(std::string(CheckEnvironmentMatchesExperiment(*pendulum, c).message()),
              HasSubstr("observation.periodic_dims is [] but the environment's angles are [0]"));
  c = PendulumConfig();
  c.mutable_action_bounds()->set_high(0, 40);
  EXPECT_THAT(std::string(CheckEnvironmentMatchesExperiment(*pendulum, c).message()),
              HasSubstr("action_bounds[0] = [-30, 40] is not inside the environment's [-30, 30]"));
  c = PendulumConfig();
  c.mutable_observation()->set_dim(3);
  EXPECT_THAT(std::string(CheckEnvironmentMatchesExperiment(*pendulum, c).message()),
              HasSubstr("observation.dim is 3 but the environment observes 2"));
}

TEST(WorkerTest, OptionsAreValidatedNamingTheField) {
  SimWorkerOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.workers = 0;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("workers = 0"));
  o.workers = 1;
  o.rate_hz = -1;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("rate_hz = -1"));
  o.rate_hz = 10;
  o.worker_prefix = "has space";
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("worker_prefix 'has space'"));
  o.worker_prefix = "w";
  o.until_iteration = -1;
  EXPECT_THAT(std::string(o.Validate().message()), HasSubstr("until_iteration = -1"));
}

// With until_iteration, the workers stop by themselves on the policy of that iteration. The fake
// learner updates after every 3 roll-outs; before, the pool ran on until its caller's status
// poll, up to a second later, saw the target (reps-sim --until_iteration=20 ended after 21
// updates), and here it would run until the Join bound.
TEST(WorkerTest, PacedWorkersStopOnThePolicyOfTheTargetIteration) {
  FakeLearnerRig rig(5.0);
  rig.stub->SetLearner(3);
  SimWorkerOptions wo;
  wo.workers = 4;
  wo.until_iteration = 5;
  wo.demand_poll = absl::Milliseconds(5);
  const JoinedPool j = StartAndJoin(rig, wo, absl::Seconds(60));
  ASSERT_NE(j.pool, nullptr);
  ASSERT_TRUE(j.finished) << "the workers ran past iteration 5: "
                          << rig.stub->StoredIds().size() << " roll-outs";
  EXPECT_TRUE(j.pool->until_iteration_reached());
  EXPECT_TRUE(j.pool->status().ok()) << j.pool->status();
  ASSERT_TRUE(rig.uploader->Flush(absl::Seconds(30)).ok());
  // Exactly five updates of 3: paced workers run only what the learner asks for. Before the pool
  // reserved each slot as it saw it, and waited for demand again under a newer policy, every
  // waiting worker started on a new version (4 where 3 were wanted): 16 to 18 stored, and now
  // and then a sixth update.
  EXPECT_EQ(rig.stub->StoredIds().size(), 15u);
}

// Workers paced by the learner's demand keep producing through many policy versions: the
// fake learner publishes a new version after every 3 roll-outs and asks for 3 more, so the pool
// alternates between "newer policy" and "demand known" on every version (this once left a
// status poll claimed forever and the pool waiting).
TEST(WorkerTest, PacedWorkersFollowTheLearnerThroughManyVersions) {
  FakeLearnerRig rig(5.0);
  auto& stub = rig.stub;
  stub->SetLearner(3);
  SimWorkerOptions wo;
  wo.workers = 4;
  wo.max_rollouts = 90;
  wo.demand_poll = absl::Milliseconds(5);
  const JoinedPool j = StartAndJoin(rig, wo, absl::Seconds(60));  // a bound against a hang
  ASSERT_NE(j.pool, nullptr);
  ASSERT_TRUE(j.finished) << "the workers stopped producing at " << stub->StoredIds().size();
  EXPECT_TRUE(j.pool->status().ok()) << j.pool->status();
  ASSERT_TRUE(rig.uploader->Flush(absl::Seconds(30)).ok());
  EXPECT_EQ(stub->StoredIds().size(), 90u);
  EXPECT_GE(j.pool->TakeProgress().max_version, 25);  // ~30 versions; the last ones in use
}

// After the server's store is replaced, its versions start again below the newest one the
// uploader saw acknowledged; paced workers still run only what is asked for. Before, every
// worker took that old version for a newer policy it could not fetch and ran unpaced until the
// new store's versions passed it. Two pools on one uploader: 4 updates, the store replaced, 3
// more (the fake's iterations go on counting, so the second pool stops at iteration 7).
TEST(WorkerTest, PacingHoldsAfterTheServersStoreIsReplaced) {
  FakeLearnerRig rig(5.0);
  rig.stub->SetLearner(3);
  const auto run_until = [&](int64_t iteration) {
    SimWorkerOptions wo;
    wo.workers = 4;
    wo.until_iteration = iteration;
    wo.demand_poll = absl::Milliseconds(5);
    const JoinedPool j = StartAndJoin(rig, wo, absl::Seconds(60));
    ASSERT_NE(j.pool, nullptr);
    ASSERT_TRUE(j.finished) << "no stop at iteration " << iteration;
    ASSERT_TRUE(rig.uploader->Flush(absl::Seconds(30)).ok());
  };
  run_until(4);
  ASSERT_EQ(rig.stub->StoredIds().size(), 12u);
  ASSERT_EQ(rig.uploader->stats().latest_policy_version, 5);
  v1::Policy fresh;  // the replaced store's first policy: version 1 again
  PolicyToProto(*GaussianPolicy::Exploratory(2, PendulumBounds(), 5.0), {"p", 1, 0, 0}, false,
                &fresh);
  rig.stub->Publish(fresh);
  run_until(7);
  EXPECT_EQ(rig.stub->StoredIds().size(), 21u);
}

// Workers reset as the experiment says: exactly its fixed_rollout_steps (before, the
// environment's random resets, whatever the experiment said).
TEST(WorkerTest, RolloutsFollowTheExperimentsFixedSteps) {
  FakeLearnerRig rig(5.0);
  v1::ExperimentConfig c = PendulumConfig();
  c.set_fixed_rollout_steps(7);
  c.set_gamma(1.0);
  SimWorkerOptions wo;
  wo.workers = 1;
  wo.pace = SimWorkerOptions::Pace::kFree;
  wo.max_rollouts = 6;
  Canceller cancel;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool =
      SimWorkerPool::Start(rig.client.get(), rig.uploader.get(), c, wo, &cancel);
  ASSERT_TRUE(pool.ok()) << pool.status();
  ASSERT_TRUE((*pool)->Join(absl::Seconds(60)));
  ASSERT_TRUE(rig.uploader->Flush(absl::Seconds(30)).ok());
  const std::vector<v1::Rollout> stored = rig.stub->StoredRollouts();
  ASSERT_EQ(stored.size(), 6u);
  for (const v1::Rollout& r : stored) {
    EXPECT_EQ(r.rewards_size(), 7) << r.id();
    EXPECT_TRUE(r.ended_by_reset()) << r.id();
  }
}

// Paced workers whose experiment is deleted stop with the server's error: it says
// INVALID_ARGUMENT "does not exist" for a name it does not know (before, only NOT_FOUND ended
// the wait, so reps-sim printed "waiting for the learner" every second, for ever).
TEST(WorkerTest, PacedWorkersStopWhenTheExperimentIsGone) {
  FakeLearnerRig rig(5.0);
  rig.stub->FailAlways("GetStatus", grpc::StatusCode::INVALID_ARGUMENT);
  SimWorkerOptions wo;
  wo.workers = 2;
  wo.demand_poll = absl::Milliseconds(5);
  const JoinedPool j = StartAndJoin(rig, wo, absl::Seconds(30));  // a bound against the old hang
  ASSERT_NE(j.pool, nullptr);
  ASSERT_TRUE(j.finished) << "the workers kept waiting for a learner that cannot answer";
  EXPECT_EQ(j.pool->status().code(), absl::StatusCode::kInvalidArgument) << j.pool->status();
}

// A worker that cannot reach the server says so, flagged as an unreachable-server warning, which
// reps-sim's progress line drops once the server answers again (before, the first line after
// the server was back still ended in "policy refresh: cannot reach ...").
TEST(WorkerTest, AWarningFromAnUnreachableServerIsFlaggedAsSuch) {
  FakeLearnerRig rig(5.0);
  rig.stub->FailAlways("GetPolicy", grpc::StatusCode::UNAVAILABLE);
  SimWorkerOptions wo;
  wo.workers = 1;
  wo.pace = SimWorkerOptions::Pace::kFree;
  Canceller cancel;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool =
      SimWorkerPool::Start(rig.client.get(), rig.uploader.get(), PendulumConfig(), wo, &cancel);
  ASSERT_TRUE(pool.ok()) << pool.status();
  SimWorkerProgress p;
  for (int i = 0; i < 200 && p.last_warning.empty(); ++i) {
    absl::SleepFor(absl::Milliseconds(20));
    p = (*pool)->TakeProgress();
  }
  (*pool)->RequestStop();
  cancel.Cancel();
  EXPECT_TRUE((*pool)->Join(absl::Seconds(30)));
  EXPECT_THAT(p.last_warning, HasSubstr("policy refresh: "));
  EXPECT_TRUE(p.last_warning_unreachable);
  // Taken: the next window starts without it.
  EXPECT_FALSE((*pool)->TakeProgress().last_warning_unreachable);
}

// A roll-out finished while the worker waits for queue room (the learner away) and the stop comes
// is counted as not queued, so reps-sim reports it unsent. Before, it was dropped uncounted.
TEST(WorkerTest, ARolloutFinishedWhileTheQueueIsFullAndTheStopComesIsCounted) {
  FakeLearnerRig rig(5.0, /*queue_capacity=*/1);
  rig.stub->FailAlways("SubmitRollouts", grpc::StatusCode::UNAVAILABLE);
  SimWorkerOptions wo;
  wo.workers = 1;
  wo.pace = SimWorkerOptions::Pace::kFree;
  wo.enqueue_wait = absl::Milliseconds(20);
  Canceller cancel;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool =
      SimWorkerPool::Start(rig.client.get(), rig.uploader.get(), PendulumConfig(), wo, &cancel);
  ASSERT_TRUE(pool.ok()) << pool.status();
  // One roll-out in flight (retried), one queued, the third waiting for room.
  SimWorkerProgress p;
  for (int i = 0; i < 1500 && p.waiting == 0; ++i) {
    absl::SleepFor(absl::Milliseconds(20));
    p = (*pool)->TakeProgress();
  }
  ASSERT_EQ(p.waiting, 1);
  (*pool)->RequestStop();
  cancel.Cancel();
  EXPECT_TRUE((*pool)->Join(absl::Seconds(30)));
  p = (*pool)->TakeProgress();
  EXPECT_EQ(p.not_queued, 1);
  EXPECT_EQ(p.rollouts, rig.uploader->stats().enqueued);
  rig.uploader->Close(absl::ZeroDuration());
}

// One free-running worker against the fake learner until it has sent `rollouts` roll-outs:
// the roll-outs as stored.
std::vector<v1::Rollout> StoredRolloutsOfOneWorker(const v1::ExperimentConfig& config,
                                                   int rollouts) {
  FakeLearnerRig rig(30.0);
  SimWorkerOptions wo;
  wo.workers = 1;
  wo.max_rollouts = rollouts;
  wo.pace = SimWorkerOptions::Pace::kFree;
  Canceller cancel;
  absl::StatusOr<std::unique_ptr<SimWorkerPool>> pool =
      SimWorkerPool::Start(rig.client.get(), rig.uploader.get(), config, wo, &cancel);
  EXPECT_TRUE(pool.ok()) << pool.status();
  if (!pool.ok()) return {};
  EXPECT_TRUE((*pool)->Join(absl::Seconds(60)));
  EXPECT_TRUE((*pool)->status().ok()) << (*pool)->status();
  EXPECT_TRUE(rig.uploader->Flush(absl::Seconds(30)).ok());
  return rig.stub->StoredRollouts();
}

// Each uploaded roll-out carries the wall time its worker finished it (Rollout.finished_unix_ms,
// which `reps-cli rollouts list` shows), in the order they were run.
TEST(WorkerTest, UploadedRolloutsCarryTheirFinishTime) {
  const int64_t before_ms = absl::ToUnixMillis(absl::Now());
  const std::vector<v1::Rollout> stored = StoredRolloutsOfOneWorker(PendulumConfig(), 3);
  const int64_t after_ms = absl::ToUnixMillis(absl::Now());
  ASSERT_EQ(stored.size(), 3u);
  int64_t previous = before_ms;
  for (const v1::Rollout& r : stored) {
    EXPECT_GE(r.finished_unix_ms(), previous) << r.id();
    EXPECT_LE(r.finished_unix_ms(), after_ms) << r.id();
    previous = r.finished_unix_ms();
  }
}

// ExperimentConfig.exploration_hold_steps: the exploratory policy's draws are held for that
// many steps in the roll-outs a worker sends; without it every step draws anew.
TEST(WorkerTest, HeldExplorationKeepsEachDrawForTheConfiguredSteps) {
  auto run = [](uint32_t hold) {
    v1::ExperimentConfig config = PendulumConfig();
    config.set_exploration_hold_steps(hold);
    return StoredRolloutsOfOneWorker(config, 6);
  };
  // Per roll-out: steps whose draw differs from the previous step's, and steps in all.
  auto changes = [](const std::vector<v1::Rollout>& rollouts) {
    int changed = 0, steps = 0;
    for (const v1::Rollout& r : rollouts) {
      EXPECT_GT(r.raw_actions_size(), 0);
      for (int t = 1; t < r.raw_actions_size(); ++t) {
        changed += r.raw_actions(t) != r.raw_actions(t - 1);
      }
      steps += std::max(r.raw_actions_size() - 1, 0);
    }
    return std::make_pair(changed, steps);
  };
  const std::vector<v1::Rollout> held = run(4), white = run(0);
  ASSERT_EQ(held.size(), 6u);
  ASSERT_EQ(white.size(), 6u);
  // Held: the worker wraps each roll-out in a fresh HeldDrawPolicy, so a roll-out of n steps
  // changes its draw at steps 4, 8, ...: floor((n - 1) / 4) of its n - 1 step boundaries, a
  // quarter within one per roll-out; white: a new draw every step.
  const auto [held_changed, held_steps] = changes(held);
  EXPECT_GT(held_steps, 40);
  EXPECT_LE(held_changed, held_steps / 4 + 6);
  EXPECT_GE(held_changed, held_steps / 4 - 6);
  const auto [white_changed, white_steps] = changes(white);
  EXPECT_EQ(white_changed, white_steps);
}

}  // namespace
}  // namespace reps
