// The experiment manager's view of the learner: one NP-REPS iteration on a window of roll-outs.
// Production uses the real Learner (learner_updater.h); tests inject fakes. An updater is owned
// by one experiment and called only from that experiment's learner thread (not thread-safe).
#ifndef REPS_SERVER_SERVICE_POLICY_UPDATER_H_
#define REPS_SERVER_SERVICE_POLICY_UPDATER_H_

#include <functional>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "client/runtime/rollout.h"
#include "reps/v1/experiment.pb.h"
#include "server/learner/learner.h"

namespace reps {

class PolicyUpdater {
 public:
  virtual ~PolicyUpdater() = default;
  // One iteration on `window` (oldest first). A result without feature_policy (the dual had
  // no usable solution, or a method whose policy is not a feature policy) publishes nothing: the
  // service keeps its previous policy and reports why.
  virtual absl::StatusOr<UpdateResult> Update(const std::vector<Rollout>& window) = 0;
};

// Makes the updater of a (validated, defaults filled in) experiment config. An error refuses
// the experiment (CreateExperiment answers it as INVALID_ARGUMENT).
using PolicyUpdaterFactory =
    std::function<absl::StatusOr<std::unique_ptr<PolicyUpdater>>(const v1::ExperimentConfig&)>;

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_POLICY_UPDATER_H_
