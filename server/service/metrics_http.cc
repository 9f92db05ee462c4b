#include "server/service/metrics_http.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstring>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "server/service/logging.h"

namespace reps {
namespace {

constexpr absl::Duration kReadTimeout = absl::Seconds(2);   // the whole request
constexpr absl::Duration kWriteTimeout = absl::Seconds(5);  // the whole answer

// Waits until fd is ready for `events` or `deadline` passes (false then).
bool WaitReady(int fd, short events, absl::Time deadline) {
  for (;;) {
    const int64_t ms = absl::ToInt64Milliseconds(deadline - absl::Now());
    if (ms <= 0) return false;
    pollfd p{fd, events, 0};
    const int ready = poll(&p, 1, static_cast<int>(std::min<int64_t>(ms, 1000)));
    if (ready > 0) return true;
    if (ready < 0 && errno != EINTR) return false;
  }
}

// Sends what it can within kWriteTimeout: a scraper that stops reading cannot hold the
// responder.
void SendAll(int fd, const std::string& data) {
  const absl::Time deadline = absl::Now() + kWriteTimeout;
  const char* p = data.data();
  std::size_t left = data.size();
  while (left > 0) {
    if (!WaitReady(fd, POLLOUT, deadline)) return;
    const ssize_t n = send(fd, p, left, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) continue;
    if (n <= 0) return;  // the scraper went away; nothing to do
    p += n;
    left -= static_cast<std::size_t>(n);
  }
}

std::string Response(int code, const char* reason, const char* type, const std::string& body) {
  return absl::StrCat("HTTP/1.0 ", code, " ", reason, "\r\nContent-Type: ", type,
                      "\r\nContent-Length: ", body.size(), "\r\nConnection: close\r\n\r\n", body);
}

}  // namespace

bool MetricsHostAddress(const std::string& host, in_addr* address) {
  return inet_pton(AF_INET, host == "localhost" ? "127.0.0.1" : host.c_str(), address) == 1;
}

absl::StatusOr<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(
    const std::string& host, int port, std::function<std::string()> render) {
  if (port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("metrics port is ", port, "; expected 0..65535"));
  }
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (!MetricsHostAddress(host, &addr.sin_addr)) {
    return absl::InvalidArgumentError(
        absl::StrCat("metrics host '", host, "' is not an IPv4 address or 'localhost'"));
  }
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return absl::InternalError(absl::StrCat("metrics socket: ", std::strerror(errno)));
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || listen(fd, 16) != 0) {
    const std::string err = std::strerror(errno);
    close(fd);
    return absl::UnavailableError(
        absl::StrCat("cannot listen for metrics on ", host, ":", port, ": ", err));
  }
  socklen_t len = sizeof addr;
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  std::unique_ptr<MetricsHttpServer> s(
      new MetricsHttpServer(fd, ntohs(addr.sin_port), std::move(render)));
  s->thread_ = std::thread([p = s.get()] { p->Loop(); });
  return s;
}

MetricsHttpServer::~MetricsHttpServer() {
  Stop();
  close(fd_);
}

void MetricsHttpServer::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void MetricsHttpServer::Loop() {
  while (!stop_) {
    pollfd p{fd_, POLLIN, 0};
    const int ready = poll(&p, 1, 200);
    if (ready <= 0) continue;
    const int client = accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0) continue;
    Serve(client);
    close(client);
  }
}

void MetricsHttpServer::Serve(int client) {
  // Deadlines for the whole request and the whole answer, not per read or write: before, a
  // client sending a byte every 1.5 s held the only responder (and /healthz, and the server's
  // shutdown, which joins it) for as long as it liked.
  const absl::Time read_deadline = absl::Now() + kReadTimeout;
  std::string request;
  char buf[1024];
  while (request.size() < 8192 && request.find("\r\n\r\n") == std::string::npos &&
         request.find("\n\n") == std::string::npos) {
    if (!WaitReady(client, POLLIN, read_deadline)) break;
    const ssize_t n = recv(client, buf, sizeof buf, MSG_DONTWAIT);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) continue;
    if (n <= 0) break;
    request.append(buf, static_cast<std::size_t>(n));
  }
  const std::string line = request.substr(0, request.find_first_of("\r\n"));
  if (!absl::StartsWith(line, "GET ")) {
    SendAll(client, Response(405, "Method Not Allowed", "text/plain", "only GET\n"));
    return;
  }
  const std::size_t end = line.find(' ', 4);
  const std::string path = line.substr(4, end == std::string::npos ? std::string::npos : end - 4);
  if (path == "/metrics") {
    SendAll(client, Response(200, "OK", "text/plain; version=0.0.4; charset=utf-8", render_()));
  } else if (path == "/healthz") {
    SendAll(client, Response(200, "OK", "text/plain", "ok\n"));
  } else if (path == "/") {
    SendAll(client, Response(200, "OK", "text/plain", "reps-server: metrics at /metrics\n"));
  } else {
    SendAll(client, Response(404, "Not Found", "text/plain", "not found\n"));
  }
}

}  // namespace reps
