// "host:port" as both sides of the wire spell an address: reps-server's --listen and the
// clients' --server (reps-cli, reps-sim, the robot bridge). One parser, so a port the server
// would refuse is refused by a client too, before gRPC dials something else (it reduced
// 127.0.0.1:117636 to port 52100 and read "127.0.0.1:abc" as port 0). Pure functions; no gRPC.
#ifndef REPS_CLIENT_RPC_HOST_PORT_H_
#define REPS_CLIENT_RPC_HOST_PORT_H_

#include <netdb.h>

#include <functional>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"

namespace reps {

// "host:port" or "[ipv6]:port" -> host (brackets removed) and port, which must be decimal
// digits in 0..65535; an unbracketed host may not contain ':'. InvalidArgument naming the
// address otherwise.
absl::Status SplitHostPort(const std::string& address, std::string* host, int* port);

// localhost, ::1 or an IPv4 address in 127.0.0.0/8 (parsed, not a prefix of a name).
bool IsLoopbackHost(const std::string& host);

// Calls `use` on each TCP address getaddrinfo gives for host:port with `flags` (AI_*) until it
// returns true: true then, false if it never did, nullopt if the host did not resolve. For the
// server's bind probe and the clients' connect probe.
std::optional<bool> AnyAddress(const std::string& host, int port, int flags,
                               const std::function<bool(const addrinfo&)>& use);

// Whether something accepts a plain TCP connection at `address` (host:port) within `timeout`
// in all (the connection is closed at once). For telling "nothing listens there" from "a server
// listens but the gRPC connection failed" (a TLS mismatch). Only for a numeric host or
// localhost, which resolve without DNS (a lookup has no timeout); nullopt for any other host or
// an address that is not host:port with a port 1..65535.
std::optional<bool> TcpAccepts(const std::string& address, absl::Duration timeout);

}  // namespace reps

#endif  // REPS_CLIENT_RPC_HOST_PORT_H_
