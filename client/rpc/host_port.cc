#include "client/rpc/host_port.h"

#include <algorithm>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace reps {

absl::Status SplitHostPort(const std::string& address, std::string* host, int* port) {
  std::size_t colon;
  if (!address.empty() && address[0] == '[') {
    const std::size_t close = address.find(']');
    if (close == std::string::npos || close + 1 >= address.size() || address[close + 1] != ':') {
      return absl::InvalidArgumentError(
          absl::StrCat("address '", address, "' is not [ipv6]:port"));
    }
    *host = address.substr(1, close - 1);
    colon = close + 1;
  } else {
    colon = address.rfind(':');
    if (colon == std::string::npos || colon == 0) {
      return absl::InvalidArgumentError(absl::StrCat("address '", address, "' is not host:port"));
    }
    *host = address.substr(0, colon);
    if (absl::StrContains(*host, ':')) {  // "::1" would read as host ":" and port 1
      return absl::InvalidArgumentError(absl::StrCat(
          "address '", address, "' is not host:port (write an IPv6 address as [addr]:port)"));
    }
  }
  const std::string digits = address.substr(colon + 1);
  if (digits.empty() || digits.size() > 5 ||
      !std::all_of(digits.begin(), digits.end(), absl::ascii_isdigit) ||
      !absl::SimpleAtoi(digits, port) || *port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("address '", address, "': the port must be 0..65535"));
  }
  return absl::OkStatus();
}

bool IsLoopbackHost(const std::string& host) {
  return host == "localhost" || host == "::1" || absl::StartsWith(host, "127.");
}

}  // namespace reps
