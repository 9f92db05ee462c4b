#include "client/rpc/experiment_name.h"

#include <cstddef>

#include "absl/strings/str_cat.h"

namespace reps {

absl::Status ValidateExperimentName(const std::string& name, const char* field) {
  if (name.empty() || name.size() > 64) {
    return absl::InvalidArgumentError(absl::StrCat(field, " '", name, "' has ", name.size(),
                                                   " characters; expected 1-64 of [a-z0-9_-]"));
  }
  for (std::size_t i = 0; i < name.size(); ++i) {
    const char ch = name[i];
    const bool alnum = (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9');
    if (!(alnum || (i > 0 && (ch == '_' || ch == '-')))) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, " '", name, "': character ", i + 1,
                       " is not allowed; expected [a-z0-9_-], first a letter or digit"));
    }
  }
  return absl::OkStatus();
}

}  // namespace reps
