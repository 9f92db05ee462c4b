// The wire contract's rule for experiment names, shared by the server (which refuses a config
// named otherwise) and the clients (the robot bridge also uses the name as a directory of its
// offline buffer). No gRPC.
#ifndef REPS_CLIENT_RPC_EXPERIMENT_NAME_H_
#define REPS_CLIENT_RPC_EXPERIMENT_NAME_H_

#include <string>

#include "absl/status/status.h"

namespace reps {

// Validates an experiment name: 1-64 characters of [a-z0-9_-], first a letter or digit.
// InvalidArgument naming `field` and the name otherwise.
absl::Status ValidateExperimentName(const std::string& name, const char* field);

}  // namespace reps

#endif  // REPS_CLIENT_RPC_EXPERIMENT_NAME_H_
