#include "server/service/tls_files.h"

#include <cstdlib>
#include <string>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/service/process_util.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_util::TempDir;

// A self-signed certificate and its key in `dir` as <name>.pem / <name>.key (openssl, which
// deploy/setup.sh installs).
void MakePair(const TempDir& dir, const std::string& name) {
  const std::string cmd = absl::StrCat(
      "openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 1 "
      "-subj /CN=localhost -keyout '", dir.File(name + ".key"), "' -out '",
      dir.File(name + ".pem"), "' 2>/dev/null");
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "openssl could not make a test certificate";
}

TEST(TlsFilesTest, AcceptsAMatchingPairAndNamesTheFlagOfEachBadOne) {
  TempDir dir;
  MakePair(dir, "a");
  MakePair(dir, "b");
  const std::string a_pem = testing_util::ReadFileOrEmpty(dir.File("a.pem"));
  const std::string a_key = testing_util::ReadFileOrEmpty(dir.File("a.key"));
  const std::string b_key = testing_util::ReadFileOrEmpty(dir.File("b.key"));
  ASSERT_FALSE(a_pem.empty() || a_key.empty() || b_key.empty());
  EXPECT_TRUE(CheckTlsKeyPair(a_pem, "a.pem", a_key, "a.key").ok());
  // A chain: the first certificate is the server's.
  EXPECT_TRUE(CheckTlsKeyPair(a_pem + testing_util::ReadFileOrEmpty(dir.File("b.pem")), "a.pem",
                              a_key, "a.key")
                  .ok());

  absl::Status s = CheckTlsKeyPair(a_pem, "a.pem", b_key, "b.key");
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "--tls_key 'b.key' is not the key of the certificate in --tls_cert 'a.pem'");
  // The two swapped, and files that are not PEM at all.
  EXPECT_EQ(CheckTlsKeyPair(a_key, "a.key", a_pem, "a.pem").message(),
            "--tls_cert 'a.key' holds no PEM certificate");
  EXPECT_THAT(CheckTlsKeyPair(a_pem, "a.pem", "not a key\n", "k").message(),
              HasSubstr("--tls_key 'k' holds no PEM private key"));
  EXPECT_THAT(CheckTlsKeyPair("", "empty.pem", a_key, "a.key").message(),
              HasSubstr("--tls_cert 'empty.pem' holds no PEM certificate"));
  // An encrypted key is refused (no passphrase prompt on a daemon).
  const std::string enc = dir.File("enc.key");
  ASSERT_EQ(std::system(absl::StrCat("openssl pkey -in '", dir.File("a.key"),
                                     "' -aes256 -passout pass:secret -out '", enc,
                                     "' 2>/dev/null")
                            .c_str()),
            0);
  EXPECT_THAT(CheckTlsKeyPair(a_pem, "a.pem", testing_util::ReadFileOrEmpty(enc), "enc.key")
                  .message(),
              HasSubstr("(or an encrypted one; the server needs it unencrypted)"));
}

}  // namespace
}  // namespace reps
