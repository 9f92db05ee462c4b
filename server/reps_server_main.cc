// reps-server: the NP-REPS learning service daemon (see server/service/learner_server.h and
// `reps-server --help`).
#include "server/service/learner_updater.h"
#include "server/service/server_main.h"

int main(int argc, char** argv) {
  return reps::ServerMain(argc, argv, reps::LearnerUpdaterFactory());
}
