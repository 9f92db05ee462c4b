// The daemon across processes: the reps-server command line (with the fake learner, so the test
// does not depend on the learner's speed) started as a child process on a free loopback port,
// killed with SIGKILL during ingestion and restarted, stopped with SIGTERM, and --help.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "google/protobuf/text_format.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "tests/service/fake_updater.h"
#include "tests/service/process_util.h"
#include "tests/service/test_util.h"

#ifndef REPS_FAKE_SERVER_PATH
#error "REPS_FAKE_SERVER_PATH must name the fake-learner server binary"
#endif

namespace reps {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;
using testing_util::WaitUntil;

// The fake-learner server binary as a child process (killed on destruction if still running);
// `update_ms` > 0 makes each of its updates take that long. Its log is stdout then stderr.
class ServerProcess {
 public:
  ServerProcess(const TempDir& dir, std::vector<std::string> args, int update_ms = 0)
      : server_(REPS_FAKE_SERVER_PATH, dir.path(), std::move(args),
                absl::StrCat("server", ++counter_),
                update_ms > 0
                    ? std::vector<std::string>{absl::StrCat("REPS_FAKE_UPDATE_MS=", update_ms)}
                    : std::vector<std::string>{}) {}

  // Waits for the port file (the server is listening); false if the process died first.
  bool WaitListening(absl::Duration timeout = absl::Seconds(60)) {
    return server_.WaitListening(timeout);
  }
  bool running() { return server_.process().running(); }
  void Signal(int sig) { server_.process().Signal(sig); }
  // Waits for the exit (bounded); returns the wait status, or -1 on timeout.
  int Wait(absl::Duration timeout) { return server_.process().Wait(timeout); }
  const std::string& address() const { return server_.address(); }
  std::string log() { return server_.process().out() + server_.process().err(); }

 private:
  static inline int counter_ = 0;
  testing_util::ServerChild server_;
};

std::unique_ptr<grpc::ClientContext> Ctx(int seconds = 30) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

std::string WriteConfig(const TempDir& dir, const v1::ExperimentConfig& c) {
  std::string text;
  google::protobuf::TextFormat::PrintToString(c, &text);
  const std::string path = dir.File(absl::StrCat(c.name(), ".textproto"));
  std::ofstream(path) << text;
  return path;
}

v1::ExperimentStatus Status(v1::Learner::Stub* stub, const std::string& experiment) {
  v1::GetStatusRequest req;
  req.set_experiment(experiment);
  v1::GetStatusResponse resp;
  grpc::Status s = stub->GetStatus(Ctx().get(), req, &resp);
  EXPECT_TRUE(s.ok()) << s.error_message();
  return s.ok() ? resp.experiments(0) : v1::ExperimentStatus();
}

TEST(ServerProcessTest, KillNineDuringIngestionThenRestartLosesNoAcknowledgedRollout) {
  TempDir dir;
  const std::string config = WriteConfig(dir, SmallConfig("crash", 6, 3, 6));
  const std::vector<std::string> args = {"--listen=127.0.0.1:0",
                                         absl::StrCat("--data_dir=", dir.File("data")),
                                         absl::StrCat("--experiments=", config)};
  std::vector<std::vector<v1::Rollout>> acked;  // every acknowledged batch
  int64_t version_seen = 0;
  {
    ServerProcess server(dir, args, /*update_ms=*/20);
    ASSERT_TRUE(server.WaitListening()) << server.log();
    auto stub = v1::Learner::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    absl::Mutex mu;
    std::atomic<bool> stop{false};
    std::thread client([&] {
      for (int b = 0; !stop; ++b) {
        v1::SubmitRolloutsRequest req;
        req.set_experiment("crash");
        std::vector<v1::Rollout> batch;
        for (int i = 0; i < 5; ++i) {
          batch.push_back(MakeRolloutProto(absl::StrCat("b", b, "-", i), 10));
          *req.add_rollouts() = batch.back();
        }
        v1::SubmitRolloutsResponse resp;
        if (!stub->SubmitRollouts(Ctx(10).get(), req, &resp).ok()) return;
        absl::MutexLock lock(&mu);
        acked.push_back(std::move(batch));
      }
    });
    // Kill once 40 batches are acknowledged and the learner has published at least one update:
    // how soon that comes is the machine's business (on CI once, 40 batches came before any
    // update), so the test waits for both rather than assuming an order.
    const bool ready = WaitUntil([&] {
      {
        absl::MutexLock lock(&mu);
        if (acked.size() < 40) return false;
      }
      version_seen = Status(stub.get(), "crash").policy_version();
      return version_seen > 1;
    });
    if (!ready) {
      stop = true;
      client.join();
      FAIL() << "not both of 40 acknowledged batches and a published update: " << acked.size()
             << " batches, policy version " << version_seen << "\n"
             << server.log();
    }
    server.Signal(SIGKILL);  // the client is mid-stream: the kill lands during ingestion
    const int status = server.Wait(absl::Seconds(30));
    stop = true;
    client.join();
    ASSERT_TRUE(WIFSIGNALED(status));
  }
  ServerProcess server(dir, args);
  ASSERT_TRUE(server.WaitListening()) << server.log();
  EXPECT_THAT(server.log(), HasSubstr("experiment 'crash' resumed"));
  auto stub = v1::Learner::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  const v1::ExperimentStatus after = Status(stub.get(), "crash");
  const int64_t n = static_cast<int64_t>(acked.size()) * 5;
  EXPECT_GE(after.rollouts_total(), n);
  EXPECT_LE(after.rollouts_total(), n + 5);  // at most the one unacknowledged batch in flight
  EXPECT_EQ(after.rollouts_total() % 5, 0);  // batches are atomic
  EXPECT_GE(after.policy_version(), version_seen);
  EXPECT_EQ(after.policy_version(), after.iteration() + 1);  // each update published, atomically
  // Every acknowledged roll-out is stored: resubmitting it is a duplicate.
  for (const auto& batch : acked) {
    v1::SubmitRolloutsRequest req;
    req.set_experiment("crash");
    for (const v1::Rollout& r : batch) *req.add_rollouts() = r;
    v1::SubmitRolloutsResponse resp;
    ASSERT_TRUE(stub->SubmitRollouts(Ctx().get(), req, &resp).ok());
    EXPECT_EQ(resp.accepted(), 0u) << "an acknowledged roll-out of " << batch[0].id() << " was lost";
    EXPECT_EQ(resp.duplicate_ids_size(), 5);
  }
  EXPECT_EQ(Status(stub.get(), "crash").rollouts_total(), after.rollouts_total());
  server.Signal(SIGTERM);
  EXPECT_EQ(server.Wait(absl::Seconds(60)), 0);
}

TEST(ServerProcessTest, SigtermShutsDownGracefullyAndTheStoreReopens) {
  TempDir dir;
  const std::string config = WriteConfig(dir, SmallConfig("g", 4, 2, 4));
  const std::vector<std::string> args = {"--listen=127.0.0.1:0", "--metrics_port=0",
                                         absl::StrCat("--data_dir=", dir.File("data")),
                                         absl::StrCat("--experiments=", config)};
  {
    ServerProcess server(dir, args, /*update_ms=*/200);
    ASSERT_TRUE(server.WaitListening()) << server.log();
    auto stub = v1::Learner::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    v1::SubmitRolloutsRequest req;
    req.set_experiment("g");
    for (int i = 0; i < 4; ++i) *req.add_rollouts() = MakeRolloutProto(absl::StrCat("r", i), 5);
    v1::SubmitRolloutsResponse resp;
    ASSERT_TRUE(stub->SubmitRollouts(Ctx().get(), req, &resp).ok());
    // SIGTERM while the 200 ms update runs: it finishes and is stored. Wait until the learner
    // thread has started it (a SIGTERM before that tests another path: nothing to finish), or,
    // if polling missed the 200 ms, has already published it.
    for (int poll = 0; poll < 6000; ++poll) {
      const v1::ExperimentStatus s = Status(stub.get(), "g");
      if (absl::StartsWith(s.state(), "updating") || s.iteration() >= 1) break;
      absl::SleepFor(absl::Milliseconds(5));
    }
    server.Signal(SIGTERM);  // with the client's connection still open
    EXPECT_EQ(server.Wait(absl::Seconds(60)), 0);
    const std::string log = server.log();
    EXPECT_THAT(log, HasSubstr("received SIGTERM; shutting down gracefully"));
    EXPECT_THAT(log, HasSubstr("] stopped"));
    EXPECT_THAT(log, ::testing::Not(HasSubstr("abandoned")));
  }
  ServerProcess server(dir, args);
  ASSERT_TRUE(server.WaitListening()) << server.log();
  auto stub = v1::Learner::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  const v1::ExperimentStatus s = Status(stub.get(), "g");
  EXPECT_EQ(s.rollouts_total(), 4);
  EXPECT_EQ(s.iteration(), 1);
  EXPECT_EQ(s.policy_version(), 2);
  server.Signal(SIGINT);
  EXPECT_EQ(server.Wait(absl::Seconds(60)), 0);
}

TEST(ServerProcessTest, HelpDocumentsEveryFlag) {
  TempDir dir;
  const std::string out = dir.File("help.txt");
  const std::string cmd = absl::StrCat(REPS_FAKE_SERVER_PATH, " --help > '", out, "' 2>&1");
  const int rc = std::system(cmd.c_str());
  (void)rc;  // absl exits with 1 after --help
  const std::string help = testing_util::ReadFileOrEmpty(out);
  EXPECT_THAT(help, HasSubstr(": the NP-REPS learning service"));
  EXPECT_THAT(help, HasSubstr("Exit status: 0 after SIGTERM or SIGINT"));
  for (const char* flag : {"--listen", "--data_dir", "--experiments", "--tls_cert", "--tls_key",
                           "--tokens_file", "--max_message_bytes", "--metrics_port",
                           "--metrics_host", "--port_file", "--malloc_retain_mib",
                           "--shutdown_grace"}) {
    EXPECT_THAT(help, HasSubstr(absl::StrCat(flag, " ("))) << help;  // the flag's own entry
  }
  const std::string version_out = dir.File("version.txt");
  EXPECT_EQ(std::system(absl::StrCat(REPS_FAKE_SERVER_PATH, " --version > '", version_out, "'")
                            .c_str()),
            0);
  EXPECT_EQ(testing_util::ReadFileOrEmpty(version_out), absl::StrCat("reps-server ", REPS_VERSION,
                                                                     "\n"));
}

// A bad flag value exits 2, as --help says, before the data directory is created (before, they
// exited 1 "cannot start"; a bad --metrics_host only after the store and the port were opened;
// a negative --shutdown_grace named "rpc_drain", which is no flag).
TEST(ServerProcessTest, RefusesToStartWithAClearMessage) {
  const struct {
    const char* flag;
    const char* message;
  } cases[] = {
      {"--tls_cert=/nonexistent/cert.pem", "tls_cert and tls_key: give both"},
      {"--malloc_retain_mib=-5", "malloc_retain_mib must be in [0, 2047] (MiB), got -5"},
      {"--metrics_host=foo", "metrics_host 'foo' is not an IPv4 address or 'localhost'"},
      {"--shutdown_grace=-1s", "shutdown_grace is -1s; it must be >= 0"},
      {"--max_message_bytes=0", "max_message_bytes is 0; expected 1 MiB..1 GiB"},
      {"--metrics_port=70000", "metrics_port is 70000"},
  };
  for (const auto& c : cases) {
    TempDir dir;
    ServerProcess server(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d")),
                               c.flag});
    const int status = server.Wait(absl::Seconds(60));
    EXPECT_TRUE(status >= 0 && WIFEXITED(status) && WEXITSTATUS(status) == 2)
        << c.flag << ": wait status " << status;
    EXPECT_THAT(server.log(), HasSubstr(c.message)) << c.flag;
    EXPECT_FALSE(std::filesystem::exists(dir.File("d"))) << c.flag;
  }
}

// A TLS key that is not the certificate's is refused by name before anything is created (before,
// gRPC logged "Invalid private key." and the server said "cannot listen ... (address in use or
// not local?)", after creating its store).
TEST(ServerProcessTest, ATlsKeyThatIsNotTheCertificatesIsRefusedByName) {
  TempDir dir;
  for (const char* name : {"a", "b"}) {
    const std::string cmd = absl::StrCat(
        "openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 1 "
        "-subj /CN=localhost -keyout '", dir.File(absl::StrCat(name, ".key")), "' -out '",
        dir.File(absl::StrCat(name, ".pem")), "' 2>/dev/null");
    ASSERT_EQ(std::system(cmd.c_str()), 0) << "openssl could not make a test certificate";
  }
  ServerProcess server(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d")),
                             absl::StrCat("--tls_cert=", dir.File("a.pem")),
                             absl::StrCat("--tls_key=", dir.File("b.key"))});
  const int status = server.Wait(absl::Seconds(60));
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
  EXPECT_THAT(server.log(),
              HasSubstr(absl::StrCat("--tls_key '", dir.File("b.key"),
                                     "' is not the key of the certificate in --tls_cert '",
                                     dir.File("a.pem"), "'")));
  EXPECT_THAT(server.log(), Not(HasSubstr("address in use")));
  EXPECT_FALSE(std::ifstream(dir.File("d/learner.db")).good());  // nothing was created
}

// --experiments: every file is read and checked before any is created (before, a bad second
// file stopped the server after the first had been created), and "a, b" with a space works.
TEST(ServerProcessTest, ExperimentFilesAreAllCheckedBeforeAnyIsCreated) {
  TempDir dir;
  const std::string a = WriteConfig(dir, SmallConfig("a", 6, 3, 6));
  const std::string b = WriteConfig(dir, SmallConfig("b", 6, 3, 6));
  v1::ExperimentConfig bad_config = SmallConfig("bad", 6, 3, 6);
  bad_config.set_epsilon(-1);
  const std::string bad = WriteConfig(dir, bad_config);
  {
    ServerProcess server(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d")),
                               absl::StrCat("--experiments=", a, ",", bad)});
    EXPECT_NE(server.Wait(absl::Seconds(60)), 0);
    EXPECT_THAT(server.log(), HasSubstr(absl::StrCat(bad, ": epsilon")));
    EXPECT_FALSE(std::ifstream(dir.File("d/learner.db")).good());  // nothing was created
  }
  ServerProcess server(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d")),
                             absl::StrCat("--experiments=", a, ", ", b)});
  ASSERT_TRUE(server.WaitListening()) << server.log();
  auto stub = v1::Learner::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  EXPECT_EQ(Status(stub.get(), "a").experiment(), "a");
  EXPECT_EQ(Status(stub.get(), "b").experiment(), "b");
  server.Signal(SIGTERM);
  EXPECT_EQ(server.Wait(absl::Seconds(60)), 0) << server.log();
}

// A second server on a busy port or on a data directory in use is refused, with a message
// saying which (before: gRPC's SO_REUSEPORT let it bind beside the first, and clients were
// split between the two; on one directory it served a stale copy of the store).
TEST(ServerProcessTest, RefusesABusyPortAndADataDirectoryInUse) {
  TempDir dir;
  const std::string config = WriteConfig(dir, SmallConfig("busy", 6, 3, 6));
  ServerProcess first(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d1")),
                            absl::StrCat("--experiments=", config)});
  ASSERT_TRUE(first.WaitListening()) << first.log();
  ServerProcess same_port(dir, {absl::StrCat("--listen=", first.address()),
                                absl::StrCat("--data_dir=", dir.File("d2"))});
  EXPECT_NE(same_port.Wait(absl::Seconds(60)), 0);
  EXPECT_THAT(same_port.log(),
              HasSubstr(absl::StrCat("cannot listen on ", first.address(), " (address in use")));
  // Refused before its store was opened: no learner.db was created for it.
  EXPECT_FALSE(std::ifstream(dir.File("d2/learner.db")).good());
  // "localhost" names ::1 as well where IPv6 is on; gRPC would bind that one alone and run
  // beside the first: every address is checked.
  const std::string port = first.address().substr(first.address().rfind(':') + 1);
  ServerProcess via_name(dir, {absl::StrCat("--listen=localhost:", port),
                               absl::StrCat("--data_dir=", dir.File("d3"))});
  EXPECT_NE(via_name.Wait(absl::Seconds(60)), 0) << via_name.log();
  EXPECT_THAT(via_name.log(), HasSubstr(absl::StrCat("cannot listen on localhost:", port)));
  ServerProcess same_dir(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d1")),
                               absl::StrCat("--experiments=", config)});
  EXPECT_NE(same_dir.Wait(absl::Seconds(60)), 0);
  EXPECT_THAT(same_dir.log(), HasSubstr(absl::StrCat("data_dir '", dir.File("d1"),
                                                     "' is in use by another reps-server")));
  EXPECT_TRUE(first.running());
  first.Signal(SIGTERM);
  EXPECT_EQ(first.Wait(absl::Seconds(60)), 0) << first.log();
  // Free again once the first is gone.
  ServerProcess after(dir, {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("d1"))});
  EXPECT_TRUE(after.WaitListening()) << after.log();
  after.Signal(SIGTERM);
  EXPECT_EQ(after.Wait(absl::Seconds(60)), 0);
}

}  // namespace
}  // namespace reps
