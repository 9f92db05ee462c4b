// The server's TLS certificate and key, checked before the server starts: gRPC takes any bytes
// and only fails inside BuildAndStart, with "Invalid private key." in its own log and nothing
// the server can tell apart from a port it cannot bind. OpenSSL (which gRPC links) parses them.
#ifndef REPS_SERVER_SERVICE_TLS_FILES_H_
#define REPS_SERVER_SERVICE_TLS_FILES_H_

#include <string>

#include "absl/status/status.h"

namespace reps {

// OK when `cert_pem` holds a PEM certificate (the first of a chain) and `key_pem` an unencrypted
// PEM private key that belongs to it. Otherwise InvalidArgument naming the flag and the file:
// "--tls_cert '<path>' holds no PEM certificate", "--tls_key '<path>' holds no PEM private key
// (or an encrypted one)", "--tls_key '<key path>' is not the key of the certificate in
// --tls_cert '<cert path>'".
absl::Status CheckTlsKeyPair(const std::string& cert_pem, const std::string& cert_path,
                             const std::string& key_pem, const std::string& key_path);

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_TLS_FILES_H_
