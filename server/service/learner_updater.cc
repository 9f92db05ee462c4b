#include "server/service/learner_updater.h"

#include <memory>
#include <utility>

#include "client/runtime/status_macros.h"
#include "server/service/experiment_config.h"

namespace reps {
namespace {

class LearnerUpdater : public PolicyUpdater {
 public:
  explicit LearnerUpdater(Learner learner) : learner_(std::move(learner)) {}
  absl::StatusOr<UpdateResult> Update(const std::vector<Rollout>& window) override {
    return learner_.Update(window);
  }

 private:
  Learner learner_;
};

}  // namespace

PolicyUpdaterFactory LearnerUpdaterFactory() {
  return [](const v1::ExperimentConfig& config)
             -> absl::StatusOr<std::unique_ptr<PolicyUpdater>> {
    ASSIGN_OR_RETURN(LearnerOptions options, ToLearnerOptions(config));
    ASSIGN_OR_RETURN(Learner learner, Learner::Create(std::move(options)));
    return std::unique_ptr<PolicyUpdater>(new LearnerUpdater(std::move(learner)));
  };
}

}  // namespace reps
