// --help and --helpshort of a binary list only the flags defined in its own source files, not
// Abseil's and gRPC's internal ones. Header-only (Abseil flags only), for every binary's main.
#ifndef REPS_CLIENT_CLI_HELP_FLAGS_H_
#define REPS_CLIENT_CLI_HELP_FLAGS_H_

#include <string>
#include <vector>

#include "absl/flags/usage_config.h"
#include "absl/strings/match.h"

namespace reps {

// Flags whose defining file's path contains one of `files` (e.g. "reps_sim_main.cc") are listed.
// `version` (optional) is what --version prints. Call before absl::ParseCommandLine.
inline void LimitHelpToFlagsFrom(std::vector<std::string> files, std::string version = "") {
  absl::FlagsUsageConfig usage;
  usage.contains_help_flags = [files](absl::string_view file) {
    for (const std::string& f : files) {
      if (absl::StrContains(file, f)) return true;
    }
    return false;
  };
  usage.contains_helpshort_flags = usage.contains_help_flags;
  if (!version.empty()) {
    usage.version_string = [version] { return version; };
  }
  absl::SetFlagsUsageConfig(usage);
}

}  // namespace reps

#endif  // REPS_CLIENT_CLI_HELP_FLAGS_H_
