// The command-line flags every client binary (reps-cli, reps-sim) shares to reach a learner:
// --server, --tls_ca, --tls_server_name, --token, --token_file, --rpc_timeout. Defined once here
// so the binaries' --help and behaviour agree. Call after absl::ParseCommandLine.
#ifndef REPS_CLIENT_CLI_CONNECTION_FLAGS_H_
#define REPS_CLIENT_CLI_CONNECTION_FLAGS_H_

#include "absl/status/statusor.h"
#include "client/rpc/learner_client.h"

namespace reps {

// LearnerClientOptions from the flags (the token read from --token_file or $REPS_TOKEN when
// --token is empty), validated. InvalidArgument naming the flag otherwise.
absl::StatusOr<LearnerClientOptions> ClientOptionsFromFlags();

// Makes --help and --helpshort list only the flags defined in `main_file` (the binary's own
// source file name, e.g. "reps_sim_main.cc") and these connection flags, not Abseil's and
// gRPC's internal ones; --version prints "<program> <version>". Call before
// absl::ParseCommandLine.
void LimitHelpToConnectionFlagsAnd(const char* main_file, const char* program);

}  // namespace reps

#endif  // REPS_CLIENT_CLI_CONNECTION_FLAGS_H_
