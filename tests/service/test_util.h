// Helpers shared by the service tests: a temporary directory removed afterwards, a small
// experiment config, and roll-out / policy messages of the right shapes.
#ifndef REPS_TESTS_SERVICE_TEST_UTIL_H_
#define REPS_TESTS_SERVICE_TEST_UTIL_H_

#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <string>

#include "absl/strings/str_cat.h"
#include "client/rpc/convert.h"
#include "client/runtime/gaussian_policy.h"
#include "reps/v1/experiment.pb.h"
#include "reps/v1/policy.pb.h"
#include "reps/v1/rollout.pb.h"

namespace reps {
namespace testing_util {

// mkdtemp under $TMPDIR (or /tmp); removed recursively on destruction.
class TempDir {
 public:
  TempDir() {
    const char* base = std::getenv("TMPDIR");
    std::string tmpl = absl::StrCat(base != nullptr ? base : "/tmp", "/reps_service_test.XXXXXX");
    char* made = mkdtemp(tmpl.data());
    path_ = made != nullptr ? made : "";
  }
  ~TempDir() {
    if (!path_.empty()) {
      const std::string cmd = absl::StrCat("rm -rf '", path_, "'");
      if (std::system(cmd.c_str()) != 0) {
        // Leaving a temporary directory behind is harmless.
      }
    }
  }
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return absl::StrCat(path_, "/", name); }

 private:
  std::string path_;
};

// A 2-dim observation (one periodic), 1 action in [-2, 2], small schedule.
inline v1::ExperimentConfig SmallConfig(const std::string& name, int initial = 4,
                                        int per_update = 2, int window = 4) {
  v1::ExperimentConfig c;
  c.set_name(name);
  c.mutable_observation()->set_dim(2);
  c.mutable_observation()->add_periodic_dims(0);
  c.mutable_action_bounds()->add_low(-2);
  c.mutable_action_bounds()->add_high(2);
  c.set_gamma(0.9);
  c.set_epsilon(0.5);
  c.set_exploration_std(1.0);
  c.mutable_features()->set_value(20);
  c.mutable_features()->set_embedding(20);
  c.mutable_features()->set_policy(20);
  c.set_initial_rollouts(initial);
  c.set_rollouts_per_update(per_update);
  c.set_window_rollouts(window);
  c.set_max_rollout_steps(100);
  return c;
}

// A valid roll-out of `steps` steps for obs_dim / action_dim with deterministic contents.
inline v1::Rollout MakeRolloutProto(const std::string& id, int steps, int obs_dim = 2,
                                    int action_dim = 1, int64_t policy_version = 1,
                                    const std::string& worker = "w0") {
  v1::Rollout r;
  r.set_id(id);
  r.set_worker_id(worker);
  r.set_policy_version(policy_version);
  for (int t = 0; t <= steps; ++t) {
    for (int d = 0; d < obs_dim; ++d) r.add_observations(static_cast<float>(std::sin(t + 0.1 * d)));
  }
  for (int t = 0; t < steps; ++t) {
    for (int d = 0; d < action_dim; ++d) r.add_actions(static_cast<float>(std::cos(t + d)));
    r.add_rewards(-0.5 * t);
    r.add_clipped(t % 3 == 0);
  }
  r.set_ended_by_reset(true);
  return r;
}

inline v1::Policy ExploratoryPolicyProto(const std::string& experiment, int state_dim,
                                         double stddev, int64_t version = 1) {
  ActionBounds b;
  b.low = Eigen::VectorXd::Constant(1, -2);
  b.high = Eigen::VectorXd::Constant(1, 2);
  v1::Policy p;
  PolicyToProto(*GaussianPolicy::Exploratory(state_dim, b, stddev), {experiment, version, 0, 0},
                false, &p);
  return p;
}

}  // namespace testing_util
}  // namespace reps

#endif  // REPS_TESTS_SERVICE_TEST_UTIL_H_
