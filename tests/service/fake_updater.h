// A PolicyUpdater for tests: records the windows it is given and answers with a small feature
// policy, no policy (an infeasible dual), an error, or blocks until released.
#ifndef REPS_TESTS_SERVICE_FAKE_UPDATER_H_
#define REPS_TESTS_SERVICE_FAKE_UPDATER_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/runtime/gaussian_policy.h"
#include "server/service/experiment_config.h"
#include "server/service/policy_updater.h"

namespace reps {
namespace testing_util {

struct FakeLearnerState {
  // kKernelOnly: a policy but no feature policy, as METHOD_EXACT's learner answers.
  enum class Mode { kFeasible, kInfeasible, kError, kKernelOnly };
  absl::Mutex mu;
  Mode mode ABSL_GUARDED_BY(mu) = Mode::kFeasible;
  bool block ABSL_GUARDED_BY(mu) = false;     // Update waits while true
  bool blocked ABSL_GUARDED_BY(mu) = false;   // an Update is waiting now
  absl::Duration delay ABSL_GUARDED_BY(mu) = absl::ZeroDuration();  // each Update takes this long
  bool burn_cpu ABSL_GUARDED_BY(mu) = false;  // ... spinning on a core instead of sleeping
  int calls ABSL_GUARDED_BY(mu) = 0;
  std::vector<std::vector<std::string>> windows ABSL_GUARDED_BY(mu);  // roll-out ids per call
  // The roll-outs' raw_actions per call (empty matrices where a roll-out carried none).
  std::vector<std::vector<Eigen::MatrixXd>> raw_actions ABSL_GUARDED_BY(mu);

  void SetMode(Mode m) {
    absl::MutexLock lock(&mu);
    mode = m;
  }
  void SetBlock(bool b) {
    absl::MutexLock lock(&mu);
    block = b;
  }
  int Calls() {
    absl::MutexLock lock(&mu);
    return calls;
  }
  bool Blocked() {
    absl::MutexLock lock(&mu);
    return blocked;
  }
};

class FakeUpdater : public PolicyUpdater {
 public:
  FakeUpdater(std::shared_ptr<FakeLearnerState> state, v1::ExperimentConfig config)
      : state_(std::move(state)), config_(std::move(config)) {}

  absl::StatusOr<UpdateResult> Update(const std::vector<Rollout>& window) override {
    const absl::Time start = absl::Now();
    FakeLearnerState::Mode mode;
    absl::Duration delay;
    bool burn = false;
    {
      absl::MutexLock lock(&state_->mu);
      ++state_->calls;
      std::vector<std::string> ids;
      std::vector<Eigen::MatrixXd> raws;
      for (const Rollout& r : window) {
        ids.push_back(r.id);
        raws.push_back(r.raw_actions);
      }
      state_->windows.push_back(std::move(ids));
      state_->raw_actions.push_back(std::move(raws));
      state_->blocked = true;
      const auto released = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(state_->mu) {
        return !state_->block;
      };
      // Bounded: a test that forgets to release fails instead of hanging.
      state_->mu.AwaitWithTimeout(absl::Condition(&released), absl::Seconds(60));
      state_->blocked = false;
      mode = state_->mode;
      delay = state_->delay;
      burn = state_->burn_cpu;
    }
    if (burn) {
      const absl::Time end = absl::Now() + delay;
      volatile double sink = 0;
      while (absl::Now() < end) {
        for (int i = 0; i < 10000; ++i) sink = sink + 1e-9 * i;
      }
    } else {
      absl::SleepFor(delay);
    }
    ++updates_;
    if (mode == FakeLearnerState::Mode::kError) {
      return absl::InvalidArgumentError("fake learner error");
    }
    UpdateResult result;
    result.diagnostics.num_rollouts = static_cast<int>(window.size());
    result.diagnostics.num_transitions = CountTransitions(window);
    result.diagnostics.dual.eta = 1.0 + updates_;
    result.diagnostics.dual.kl = 0.5;
    result.diagnostics.dual.ess = 10;
    result.diagnostics.dual_dimension = 3 + updates_;  // 4 at the first update
    result.diagnostics.seconds.total = absl::ToDoubleSeconds(absl::Now() - start);
    if (mode == FakeLearnerState::Mode::kInfeasible) {
      result.diagnostics.dual.feasible = false;
      result.diagnostics.dual.message = "fake: no eta meets the KL bound";
      return result;
    }
    result.diagnostics.dual.feasible = true;
    const int dim = static_cast<int>(config_.observation().dim());
    FeatureMapSpec spec{PeriodicDims(config_), std::vector<double>(dim, 1.0 + updates_), 3,
                        config_.seed()};
    absl::StatusOr<FeatureMap> map = FeatureMap::Create(spec);
    if (!map.ok()) return map.status();
    const ActionBounds bounds = ConfigActionBounds(config_);
    absl::StatusOr<GaussianPolicy> p = GaussianPolicy::Create(
        *std::move(map), Eigen::MatrixXd::Constant(3, bounds.dim(), 0.1 * updates_),
        Eigen::MatrixXd::Identity(3, 3) * 0.1, 0.5, bounds);
    if (!p.ok()) return p.status();
    result.policy = std::make_shared<GaussianPolicy>(*p);
    if (mode != FakeLearnerState::Mode::kKernelOnly) result.feature_policy = *p;
    return result;
  }

 private:
  std::shared_ptr<FakeLearnerState> state_;
  v1::ExperimentConfig config_;
  int updates_ = 0;
};

inline PolicyUpdaterFactory FakeFactory(std::shared_ptr<FakeLearnerState> state) {
  return [state](const v1::ExperimentConfig& c) -> absl::StatusOr<std::unique_ptr<PolicyUpdater>> {
    return std::unique_ptr<PolicyUpdater>(new FakeUpdater(state, c));
  };
}

// Polls `done` every few milliseconds until it holds or `timeout` passes (a progress bound
// against hangs, not a timing assertion).
template <typename F>
bool WaitUntil(F done, absl::Duration timeout = absl::Seconds(60)) {
  const absl::Time deadline = absl::Now() + timeout;
  while (!done()) {
    if (absl::Now() > deadline) return false;
    absl::SleepFor(absl::Milliseconds(2));
  }
  return true;
}

}  // namespace testing_util
}  // namespace reps

#endif  // REPS_TESTS_SERVICE_FAKE_UPDATER_H_
