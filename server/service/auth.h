// Bearer-token authorisation for the learner service. A tokens file holds one token per line,
// "<role> <token> [name]" with role `worker` or `admin`; blank lines and lines starting with '#'
// are ignored; tokens are at least 16 printable characters and unique. A call carries
// `authorization: Bearer <token>` metadata. Without a tokens file (AllowAll) every caller is
// admin. Immutable after construction; thread-safe.
#ifndef REPS_SERVER_SERVICE_AUTH_H_
#define REPS_SERVER_SERVICE_AUTH_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace reps {

enum class Role { kWorker = 0, kAdmin = 1 };
const char* RoleName(Role role);

struct Principal {
  Role role = Role::kWorker;
  std::string name;  // the token's name from the file, or "anonymous"
};

class TokenAuthenticator {
 public:
  // Every caller is admin (no tokens file).
  static TokenAuthenticator AllowAll();
  static absl::StatusOr<TokenAuthenticator> FromText(const std::string& text,
                                                     const std::string& source);
  static absl::StatusOr<TokenAuthenticator> LoadFile(const std::string& path);

  bool enabled() const { return enabled_; }
  int num_tokens(Role role) const;

  // `authorization` is the metadata value (empty if absent). Unauthenticated for a missing,
  // malformed or unknown token; PermissionDenied when the role is below `required`.
  absl::StatusOr<Principal> Authorize(const std::string& authorization, Role required,
                                      const char* method) const;

 private:
  struct Entry {
    std::string token;
    Principal principal;
  };
  TokenAuthenticator() = default;
  bool enabled_ = false;
  std::vector<Entry> entries_;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_AUTH_H_
