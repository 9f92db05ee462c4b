// reps-server's command line with the fake learner (tests/service/fake_updater.h) instead of
// NP-REPS, for cross-process tests that must not depend on the learner's speed. Environment:
// REPS_FAKE_UPDATE_MS makes every update take that long; REPS_FAKE_INFEASIBLE=1 makes every
// update infeasible (no policy published), as a dual with no feasible eta answers;
// REPS_FAKE_ERROR=1 makes every update fail with an error.
#include <cstdlib>
#include <memory>

#include "server/service/server_main.h"
#include "tests/service/fake_updater.h"

int main(int argc, char** argv) {
  auto state = std::make_shared<reps::testing_util::FakeLearnerState>();
  if (const char* ms = std::getenv("REPS_FAKE_UPDATE_MS")) {
    absl::MutexLock lock(&state->mu);
    state->delay = absl::Milliseconds(std::atoi(ms));
  }
  if (const char* inf = std::getenv("REPS_FAKE_INFEASIBLE"); inf != nullptr && inf[0] == '1') {
    state->SetMode(reps::testing_util::FakeLearnerState::Mode::kInfeasible);
  }
  if (const char* err = std::getenv("REPS_FAKE_ERROR"); err != nullptr && err[0] == '1') {
    state->SetMode(reps::testing_util::FakeLearnerState::Mode::kError);
  }
  return reps::ServerMain(argc, argv, reps::testing_util::FakeFactory(state));
}
