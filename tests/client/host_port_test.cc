#include "client/rpc/host_port.h"

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

// A loopback TCP socket on a free port, listening or only bound; closed at the end.
struct LoopbackSocket {
  explicit LoopbackSocket(bool listening) {
    fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    EXPECT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    socklen_t len = sizeof(a);
    EXPECT_EQ(getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len), 0);
    port = ntohs(a.sin_port);
    if (listening) {
      EXPECT_EQ(listen(fd, 4), 0);
    }
  }
  ~LoopbackSocket() { close(fd); }
  int fd = -1;
  int port = 0;
};

// Loopback is localhost, ::1 or an IPv4 address in 127.0.0.0/8, parsed (before, any name that
// started with "127.", so "127.0.0.1.example.com" was served without TLS or tokens).
TEST(IsLoopbackHostTest, OnlyLoopbackAddressesAndLocalhost) {
  for (const char* host : {"localhost", "::1", "127.0.0.1", "127.1.2.3", "127.255.255.255",
                           "0:0:0:0:0:0:0:1", "::ffff:127.0.0.1"}) {
    EXPECT_TRUE(IsLoopbackHost(host)) << host;
  }
  for (const char* host : {"127.0.0.1.example.com", "127.evil", "127.", "128.0.0.1", "0.0.0.0",
                           "10.0.0.1", "example.com", "", "::", "127.0.0.256", "::2",
                           "::ffff:10.0.0.1"}) {
    EXPECT_FALSE(IsLoopbackHost(host)) << host;
  }
}

TEST(TcpAcceptsTest, TellsAListeningPortFromOneWhereNothingListens) {
  LoopbackSocket open(/*listening=*/true);
  EXPECT_EQ(TcpAccepts(absl::StrCat("127.0.0.1:", open.port), absl::Seconds(1)), true);
  EXPECT_EQ(TcpAccepts(absl::StrCat("localhost:", open.port), absl::Seconds(1)), true);
  LoopbackSocket bound(/*listening=*/false);  // holds the port, accepts nothing
  EXPECT_EQ(TcpAccepts(absl::StrCat("127.0.0.1:", bound.port), absl::Seconds(1)), false);
  // Not probed: a name that needs DNS (no timeout on a lookup), not an address, or port 0.
  EXPECT_EQ(TcpAccepts(absl::StrCat("learner.example:", open.port), absl::Seconds(1)),
            std::nullopt);
  EXPECT_EQ(TcpAccepts("127.0.0.1", absl::Seconds(1)), std::nullopt);
  EXPECT_EQ(TcpAccepts("127.0.0.1:0", absl::Seconds(1)), std::nullopt);
}

}  // namespace
}  // namespace reps
