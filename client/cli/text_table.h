// Numbers for reps-cli's text tables. Header-only (Abseil only), like help_flags.h.
#ifndef REPS_CLIENT_CLI_TEXT_TABLE_H_
#define REPS_CLIENT_CLI_TEXT_TABLE_H_

#include <algorithm>
#include <string>

#include "absl/strings/str_format.h"

namespace reps {

// `v` right-aligned in `width` characters with `decimals` fixed decimals, or in %g form with as
// many significant digits as fit where the fixed form would not (before, a reward of 1e95 per
// step printed 96 digits and shifted every column of `reps-cli curve`).
inline std::string TableNumber(double v, int width, int decimals) {
  const std::string fixed = absl::StrFormat("%*.*f", width, decimals, v);
  if (static_cast<int>(fixed.size()) <= width) return fixed;
  return absl::StrFormat("%*.*g", width, std::max(1, width - 7), v);
}

}  // namespace reps

#endif  // REPS_CLIENT_CLI_TEXT_TABLE_H_
