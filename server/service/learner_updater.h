// The production PolicyUpdater: the NP-REPS Learner (server/learner) configured from the
// experiment config. One Learner per experiment keeps its warm starts between updates; after a
// server restart the learner starts fresh (the stored policy and iteration count still resume).
#ifndef REPS_SERVER_SERVICE_LEARNER_UPDATER_H_
#define REPS_SERVER_SERVICE_LEARNER_UPDATER_H_

#include "server/service/policy_updater.h"

namespace reps {

// Creates a Learner per experiment (Learner::Create validates the options).
PolicyUpdaterFactory LearnerUpdaterFactory();

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_LEARNER_UPDATER_H_
