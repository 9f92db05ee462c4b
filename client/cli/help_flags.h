// --help and --helpshort of a binary list only the flags defined in its own source files, not
// Abseil's and gRPC's internal ones. Header-only (Abseil flags only), for every binary's main.
#ifndef REPS_CLIENT_CLI_HELP_FLAGS_H_
#define REPS_CLIENT_CLI_HELP_FLAGS_H_

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/flags/parse.h"
#include "absl/flags/usage_config.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"

namespace reps {

#ifndef REPS_VERSION
#define REPS_VERSION "unknown"
#endif

// "<program> <project version>", e.g. "reps-cli 0.1.0": what --version prints.
inline std::string VersionLine(const std::string& program) {
  return program + " " + REPS_VERSION;
}

// Flags whose defining file's path contains one of `files` (e.g. "reps_sim_main.cc") are listed,
// and --version prints VersionLine(program) (not Abseil's default, which names the build type
// wrongly for Debian's Abseil). Call before absl::ParseCommandLine.
inline void LimitHelpToFlagsFrom(std::vector<std::string> files, const std::string& program) {
  absl::FlagsUsageConfig usage;
  usage.contains_help_flags = [files](absl::string_view file) {
    for (const std::string& f : files) {
      if (absl::StrContains(file, f)) return true;
    }
    return false;
  };
  usage.contains_helpshort_flags = usage.contains_help_flags;
  const std::string version = VersionLine(program) + "\n";
  usage.version_string = [version] { return version; };
  absl::SetFlagsUsageConfig(usage);
}

// absl::ParseCommandLine for a binary that takes flags only: an argument that is not a flag is
// refused, "<program>: unexpected argument 'X' ...", exit status `exit_code` (before, it was
// dropped without a word, so "--search false" ran with the searches on: the parser takes
// "--search" as true and leaves "false" over).
inline void ParseFlagsOnly(int argc, char** argv, const std::string& program, int exit_code) {
  const std::vector<char*> rest = absl::ParseCommandLine(argc, argv);
  if (rest.size() <= 1) return;
  const std::string arg = absl::AsciiStrToLower(rest[1]);
  const bool boolean = arg == "true" || arg == "false" || arg == "yes" || arg == "no" ||
                       arg == "1" || arg == "0" || arg == "t" || arg == "f";
  std::fprintf(stderr, "%s: unexpected argument '%s': it takes flags only%s; see --help\n",
               program.c_str(), rest[1],
               boolean ? " (a boolean flag takes its value as --flag=false, not '--flag false')"
                       : "");
  std::exit(exit_code);
}

}  // namespace reps

#endif  // REPS_CLIENT_CLI_HELP_FLAGS_H_
