// A minimal HTTP/1.0 responder for Prometheus scrapes: GET /metrics answers the text exposition
// format produced by `render`, GET /healthz answers "ok", anything else 404/405. One connection
// at a time, with 2 s for the whole request and 5 s for the whole answer (a slow client cannot
// hold the responder longer); the accept loop polls its stop flag every 200 ms.
// Thread-safe: render is called on the responder's own thread.
#ifndef REPS_SERVER_SERVICE_METRICS_HTTP_H_
#define REPS_SERVER_SERVICE_METRICS_HTTP_H_

#include <netinet/in.h>

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "absl/status/statusor.h"

namespace reps {

// The IPv4 address of a metrics host: an IPv4 literal, or "localhost" (127.0.0.1). False for
// anything else. What MetricsHttpServer::Start listens on, and what the server's options check
// before anything starts.
bool MetricsHostAddress(const std::string& host, in_addr* address);

class MetricsHttpServer {
 public:
  // Listens on host:port (IPv4 literal or "localhost"; port 0 picks a free one).
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Start(
      const std::string& host, int port, std::function<std::string()> render);
  ~MetricsHttpServer();
  MetricsHttpServer(const MetricsHttpServer&) = delete;
  MetricsHttpServer& operator=(const MetricsHttpServer&) = delete;

  int port() const { return port_; }
  // Stops accepting and joins the thread. Idempotent.
  void Stop();

 private:
  MetricsHttpServer(int fd, int port, std::function<std::string()> render)
      : fd_(fd), port_(port), render_(std::move(render)) {}
  void Loop();
  void Serve(int client);

  const int fd_;
  const int port_;
  const std::function<std::string()> render_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_METRICS_HTTP_H_
