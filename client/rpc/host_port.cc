#include "client/rpc/host_port.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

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
  if (host == "localhost" || host == "::1") return true;
  // An IPv4 address in 127.0.0.0/8, parsed: a name that only starts with "127." (such as
  // "127.0.0.1.example.com") may resolve anywhere (before, it counted as loopback, so a server
  // listened there without TLS or tokens).
  in_addr addr{};
  if (inet_pton(AF_INET, host.c_str(), &addr) == 1) return (ntohl(addr.s_addr) >> 24) == 127;
  // IPv6 loopback in any spelling (0:0:0:0:0:0:0:1), and IPv4-mapped 127/8 (::ffff:127.0.0.1).
  in6_addr addr6{};
  if (inet_pton(AF_INET6, host.c_str(), &addr6) != 1) return false;
  return IN6_IS_ADDR_LOOPBACK(&addr6) ||
         (IN6_IS_ADDR_V4MAPPED(&addr6) && addr6.s6_addr[12] == 127);
}

std::optional<bool> AnyAddress(const std::string& host, int port, int flags,
                               const std::function<bool(const addrinfo&)>& use) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = flags;
  addrinfo* found = nullptr;
  if (getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found) != 0 ||
      found == nullptr) {
    return std::nullopt;
  }
  bool used = false;
  for (const addrinfo* a = found; a != nullptr && !used; a = a->ai_next) used = use(*a);
  freeaddrinfo(found);
  return used;
}

namespace {

// One non-blocking connect to `a`, waiting until `end` at most.
bool ConnectsBefore(const addrinfo& a, std::chrono::steady_clock::time_point end) {
  const int fd = socket(a.ai_family, a.ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  bool accepted = false;
  if (connect(fd, a.ai_addr, a.ai_addrlen) == 0) {
    accepted = true;
  } else if (errno == EINPROGRESS) {
    using std::chrono::milliseconds;
    pollfd p{fd, POLLOUT, 0};
    int polled = 0;
    do {  // a signal (EINTR) is not an answer: poll again for what is left
      const auto rest = std::chrono::duration_cast<milliseconds>(
          end - std::chrono::steady_clock::now());
      polled = rest.count() > 0 ? poll(&p, 1, static_cast<int>(rest.count())) : 0;
    } while (polled < 0 && errno == EINTR);
    int error = 0;
    socklen_t len = sizeof(error);
    accepted = polled == 1 && getsockopt(fd, SOL_SOCKET, SO_ERROR, &error, &len) == 0 &&
               error == 0;
  }
  close(fd);
  return accepted;
}

}  // namespace

std::optional<bool> TcpAccepts(const std::string& address, absl::Duration timeout) {
  std::string host;
  int port = 0;
  if (!SplitHostPort(address, &host, &port).ok() || port == 0) return std::nullopt;
  // localhost is the loopback addresses themselves, not what a resolver says (a minimal
  // system may have no /etc/hosts entry for it); any other host must be numeric.
  const std::vector<std::string> hosts = absl::EqualsIgnoreCase(host, "localhost")
                                             ? std::vector<std::string>{"127.0.0.1", "::1"}
                                             : std::vector<std::string>{host};
  const auto end = std::chrono::steady_clock::now() +
                   std::chrono::milliseconds(
                       std::max<int64_t>(1, absl::ToInt64Milliseconds(timeout)));
  bool numeric = false;
  for (const std::string& h : hosts) {
    const std::optional<bool> accepted =
        AnyAddress(h, port, AI_NUMERICSERV | AI_NUMERICHOST,
                   [end](const addrinfo& a) { return ConnectsBefore(a, end); });
    if (!accepted.has_value()) continue;
    numeric = true;
    if (*accepted) return true;
  }
  if (!numeric) return std::nullopt;  // a name (left to DNS) or not an address
  return false;
}

}  // namespace reps
