#include "client/cli/connection_flags.h"

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "absl/strings/ascii.h"
#include "client/cli/help_flags.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051",
          "The learner (reps-server) as host:port.");
ABSL_FLAG(std::string, tls_ca, "",
          "PEM file of the root certificate(s) that signed the server's TLS certificate; set it "
          "to talk TLS (the server runs with --tls_cert/--tls_key). Empty: plain text (loopback "
          "demo only).");
ABSL_FLAG(std::string, tls_server_name, "",
          "With --tls_ca: the name to check the server certificate against instead of the host "
          "of --server (e.g. localhost).");
ABSL_FLAG(std::string, token, "",
          "Bearer token for a server with --tokens_file (worker or admin role). Visible in the "
          "process list: prefer --token_file or $REPS_TOKEN.");
ABSL_FLAG(std::string, token_file, "",
          "File whose first line is the bearer token (used when --token is empty; then "
          "$REPS_TOKEN is tried).");
ABSL_FLAG(absl::Duration, rpc_timeout, absl::Seconds(10),
          "Deadline of each attempt of each call (failed attempts with UNAVAILABLE or "
          "DEADLINE_EXCEEDED are retried with exponential backoff).");

namespace reps {

absl::StatusOr<LearnerClientOptions> ClientOptionsFromFlags() {
  LearnerClientOptions o;
  o.address = absl::GetFlag(FLAGS_server);
  o.root_cert_file = absl::GetFlag(FLAGS_tls_ca);
  if (!o.root_cert_file.empty() && !std::ifstream(o.root_cert_file)) {
    // Named by the flag (the client library would say "root_cert_file").
    return absl::InvalidArgumentError(
        absl::StrCat("--tls_ca: cannot open '", o.root_cert_file, "'"));
  }
  o.tls_server_name = absl::GetFlag(FLAGS_tls_server_name);
  o.token = absl::GetFlag(FLAGS_token);
  o.rpc_timeout = absl::GetFlag(FLAGS_rpc_timeout);
  if (o.token.empty() && !absl::GetFlag(FLAGS_token_file).empty()) {
    const std::string path = absl::GetFlag(FLAGS_token_file);
    std::ifstream in(path);
    if (!in) return absl::InvalidArgumentError(absl::StrCat("--token_file: cannot open '", path, "'"));
    std::string line;
    std::getline(in, line);
    o.token = std::string(absl::StripAsciiWhitespace(line));
    if (o.token.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--token_file: '", path, "' has no token on its first line"));
    }
  }
  if (o.token.empty()) {
    if (const char* env = std::getenv("REPS_TOKEN")) o.token = std::string(absl::StripAsciiWhitespace(env));
  }
  if (absl::Status s = o.Validate(); !s.ok()) {
    std::string msg(s.message());
    if (absl::StartsWith(msg, "address")) msg = absl::StrCat("--server: ", msg);
    if (absl::StartsWith(msg, "rpc_timeout")) msg = absl::StrCat("--", msg);
    if (absl::StartsWith(msg, "tls_server_name")) msg = absl::StrCat("--", msg, " (give --tls_ca)");
    return absl::InvalidArgumentError(msg);
  }
  return o;
}

void LimitHelpToConnectionFlagsAnd(const char* main_file, const char* program) {
  LimitHelpToFlagsFrom({main_file, "connection_flags.cc"}, program);
}

}  // namespace reps
