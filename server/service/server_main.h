// The reps-server command line: Abseil flags -> LearnerServerOptions, signal handling (SIGTERM /
// SIGINT start a graceful shutdown), the port file. The binary passes the updater factory, so a
// test binary can run the same main with a fake learner.
#ifndef REPS_SERVER_SERVICE_SERVER_MAIN_H_
#define REPS_SERVER_SERVICE_SERVER_MAIN_H_

#include "server/service/policy_updater.h"

namespace reps {

// Parses flags, runs the server until SIGTERM or SIGINT, shuts it down. Returns the exit code.
int ServerMain(int argc, char** argv, PolicyUpdaterFactory factory);

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_SERVER_MAIN_H_
