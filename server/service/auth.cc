#include "server/service/auth.h"

#include <sys/stat.h>

#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "server/service/logging.h"

namespace reps {
namespace {

// Compares without an early exit, so the time taken does not reveal a matching prefix.
bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const std::size_t n = std::min(a.size(), b.size());
  for (std::size_t i = 0; i < n; ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

const char* RoleName(Role role) { return role == Role::kAdmin ? "admin" : "worker"; }

TokenAuthenticator TokenAuthenticator::AllowAll() { return TokenAuthenticator(); }

absl::StatusOr<TokenAuthenticator> TokenAuthenticator::FromText(const std::string& text,
                                                                const std::string& source) {
  TokenAuthenticator auth;
  auth.enabled_ = true;
  std::set<std::string> seen;
  int line_no = 0;
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    ++line_no;
    absl::string_view line = absl::StripAsciiWhitespace(raw);
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> parts = absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    const std::string where = absl::StrCat(source, ":", line_no);
    if (parts.size() < 2 || parts.size() > 3) {
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": expected \"<worker|admin> <token> [name]\", got ", parts.size(), " fields"));
    }
    Entry e;
    if (parts[0] == "admin") {
      e.principal.role = Role::kAdmin;
    } else if (parts[0] == "worker") {
      e.principal.role = Role::kWorker;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": role '", parts[0], "' is not worker or admin"));
    }
    e.token = parts[1];
    if (e.token.size() < 16) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": the token has ", e.token.size(),
                                                     " characters; use at least 16"));
    }
    if (!seen.insert(e.token).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": the token repeats an earlier one"));
    }
    e.principal.name = parts.size() == 3 ? parts[2] : absl::StrCat(parts[0], "@line", line_no);
    auth.entries_.push_back(std::move(e));
  }
  if (auth.entries_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": no tokens"));
  }
  return auth;
}

absl::StatusOr<TokenAuthenticator> TokenAuthenticator::LoadFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open tokens file '", path, "'"));
  struct stat st;
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & (S_IROTH | S_IWOTH)) != 0) {
    REPS_LOG(WARNING) << "tokens file '" << path
                      << "' is readable by other users; chmod 600 it";
  }
  std::ostringstream text;
  text << in.rdbuf();
  return FromText(text.str(), path);
}

int TokenAuthenticator::num_tokens(Role role) const {
  int n = 0;
  for (const Entry& e : entries_) n += e.principal.role == role ? 1 : 0;
  return n;
}

absl::StatusOr<Principal> TokenAuthenticator::Authorize(const std::string& authorization,
                                                        Role required, const char* method) const {
  if (!enabled_) return Principal{Role::kAdmin, "anonymous"};
  if (authorization.empty()) {
    return absl::UnauthenticatedError(
        absl::StrCat(method, ": missing 'authorization: Bearer <token>' metadata"));
  }
  absl::string_view value = authorization;
  if (!absl::ConsumePrefix(&value, "Bearer ")) {
    return absl::UnauthenticatedError(
        absl::StrCat(method, ": the authorization metadata must be 'Bearer <token>'"));
  }
  const std::string token(absl::StripAsciiWhitespace(value));
  const Entry* found = nullptr;
  for (const Entry& e : entries_) {
    if (ConstantTimeEquals(e.token, token)) found = &e;
  }
  if (found == nullptr) return absl::UnauthenticatedError(absl::StrCat(method, ": unknown token"));
  if (static_cast<int>(found->principal.role) < static_cast<int>(required)) {
    return absl::PermissionDeniedError(absl::StrCat(method, " needs the ", RoleName(required),
                                                    " role; token '", found->principal.name,
                                                    "' has the ", RoleName(found->principal.role),
                                                    " role"));
  }
  return found->principal;
}

}  // namespace reps
