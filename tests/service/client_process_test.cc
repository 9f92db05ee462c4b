// The client binaries across processes, against servers on free loopback ports started and
// stopped here: reps-sim driving the real learner (reps-server) through several iterations of a
// small pendulum experiment; reps-sim surviving a SIGKILL and restart of the server with no
// roll-out lost or stored twice; 32 workers for a bounded time without errors; reps-cli's
// commands (JSON that parses, clear errors for bad input and an unreachable server, tokens and
// TLS). Most tests use the fake-learner server so they do not depend on the learner's speed.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/json_util.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "tests/service/process_util.h"
#include "tests/service/test_util.h"

#if !defined(REPS_SERVER_PATH) || !defined(REPS_FAKE_SERVER_PATH) || !defined(REPS_SIM_PATH) || \
    !defined(REPS_CLI_PATH)
#error "the binaries' paths must be defined by CMake"
#endif

namespace reps {
namespace {

using ::testing::AnyOf;
using ::testing::HasSubstr;
using ::testing::Not;
using testing_util::ChildProcess;
using testing_util::CommandResult;
using testing_util::ReadFileOrEmpty;
using testing_util::RunCommand;
using testing_util::ServerChild;
using testing_util::SmallConfig;
using testing_util::TempDir;

std::string WriteConfig(const TempDir& dir, const v1::ExperimentConfig& c) {
  std::string text;
  google::protobuf::TextFormat::PrintToString(c, &text);
  const std::string path = dir.File(absl::StrCat(c.name(), ".textproto"));
  std::ofstream(path) << text;
  return path;
}

std::unique_ptr<v1::Learner::Stub> Stub(const std::string& address) {
  return v1::Learner::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
}

// GetStatus of one experiment (empty status if the call fails).
v1::ExperimentStatus StatusOf(v1::Learner::Stub* stub, const std::string& experiment,
                              bool curve = false) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::GetStatusRequest req;
  req.set_experiment(experiment);
  req.set_include_curve(curve);
  v1::GetStatusResponse resp;
  if (!stub->GetStatus(&ctx, req, &resp).ok() || resp.experiments_size() != 1) return {};
  return resp.experiments(0);
}

template <typename F>
bool WaitUntil(F done, absl::Duration timeout = absl::Seconds(60)) {
  const absl::Time end = absl::Now() + timeout;
  while (!done()) {
    if (absl::Now() > end) return false;
    absl::SleepFor(absl::Milliseconds(10));
  }
  return true;
}

// The number after `label` in `text` (e.g. "roll-outs (" ... ) or -1.
int64_t NumberBefore(const std::string& text, const std::string& label) {
  const size_t at = text.rfind(label);
  if (at == std::string::npos) return -1;
  size_t start = at;
  while (start > 0 && text[start - 1] == ' ') --start;
  size_t begin = start;
  while (begin > 0 && isdigit(static_cast<unsigned char>(text[begin - 1]))) --begin;
  int64_t n = -1;
  if (!absl::SimpleAtoi(text.substr(begin, start - begin), &n)) return -1;
  return n;
}

// A server with the fake learner and one small experiment (2 observation dims, periodic dim 0,
// actions in [-2, 2]: the pendulum simulator fits it).
struct FakeServer {
  // `env`: the fake learner's settings (tests/service/fake_server_main.cc).
  FakeServer(const TempDir& dir, const std::string& experiment, std::vector<std::string> extra = {},
             const std::string& tag = "fake", std::vector<std::string> env = {})
      : config(WriteConfig(dir, SmallConfig(experiment, 6, 3, 6))) {
    std::vector<std::string> args = {"--listen=127.0.0.1:0",
                                     absl::StrCat("--data_dir=", dir.File(tag + "-data")),
                                     absl::StrCat("--experiments=", config)};
    args.insert(args.end(), extra.begin(), extra.end());
    server = std::make_unique<ServerChild>(REPS_FAKE_SERVER_PATH, dir.path(), args, tag,
                                           std::move(env));
  }
  std::string config;
  std::unique_ptr<ServerChild> server;
};

// A fake-learner server with one small experiment that can be killed and started again on the
// same port with the same data directory (a crash and restart).
class RestartableServer {
 public:
  RestartableServer(const TempDir& dir, const std::string& experiment)
      : dir_(dir),
        base_({absl::StrCat("--data_dir=", dir.File("data")),
               absl::StrCat("--experiments=",
                            WriteConfig(dir, SmallConfig(experiment, 6, 3, 6)))}) {}
  // Starts it (on a free port the first time, on the same port after that); false if it did
  // not listen.
  bool Start(const std::string& tag) {
    std::vector<std::string> args = base_;
    args.push_back(absl::StrCat("--listen=127.0.0.1:", server_ ? server_->port() : "0"));
    server_ = std::make_unique<ServerChild>(REPS_FAKE_SERVER_PATH, dir_.path(), args, tag);
    return server_->WaitListening();
  }
  ServerChild& server() { return *server_; }

 private:
  const TempDir& dir_;
  const std::vector<std::string> base_;
  std::unique_ptr<ServerChild> server_;
};

std::vector<std::string> Sim(const std::string& address, std::vector<std::string> args) {
  std::vector<std::string> a = {REPS_SIM_PATH, absl::StrCat("--server=", address)};
  a.insert(a.end(), args.begin(), args.end());
  return a;
}

std::vector<std::string> Cli(const std::string& address, std::vector<std::string> args) {
  std::vector<std::string> a = {REPS_CLI_PATH, absl::StrCat("--server=", address)};
  a.insert(a.end(), args.begin(), args.end());
  return a;
}

TEST(SimProcessTest, WorkersDriveTheRealLearnerThroughSeveralIterations) {
  TempDir dir;
  v1::ExperimentConfig c = SmallConfig("pendulum-small", 10, 5, 10);
  c.mutable_action_bounds()->set_low(0, -30);
  c.mutable_action_bounds()->set_high(0, 30);
  c.set_gamma(0.98);
  c.set_exploration_std(30);
  c.set_max_rollout_steps(2000);
  c.set_seed(3);
  const std::string config = WriteConfig(dir, c);
  ServerChild server(REPS_SERVER_PATH, dir.path(),
                     {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("data")),
                      absl::StrCat("--experiments=", config)},
                     "learner");
  ASSERT_TRUE(server.WaitListening()) << server.log();
  CommandResult r = RunCommand(Sim(server.address(), {"--experiment=pendulum-small",
                                                      "--env=pendulum", "--workers=2",
                                                      "--until_iteration=3", "--max_seconds=240",
                                                      "--progress_seconds=1"}),
                               dir.path(), absl::Seconds(300));
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("stopped (--until_iteration=3 reached)")) << r.out;
  EXPECT_THAT(r.out, HasSubstr("0 refused, 0 unsent"));
  // The last progress line comes just before the stop line, with the server's iteration (the
  // workers' own stop on the iteration-3 policy once skipped it).
  EXPECT_THAT(r.out, ::testing::ContainsRegex("[|] iteration [3-9][^\n]*\nreps-sim: stopped"))
      << r.out;
  auto stub = Stub(server.address());
  const v1::ExperimentStatus st = StatusOf(stub.get(), "pendulum-small", /*curve=*/true);
  // Paced workers run exactly what the learner asks for and stop on the policy of iteration 3:
  // 10 initial roll-outs and 5 for each of the two updates after the first (before 2026-12-25,
  // a new version let both workers start whatever the demand, and the stop came a status poll
  // later, so the learner usually ran past 3 on more roll-outs). An update that publishes no
  // policy is seen only by reps-sim's status poll, so the count is exact when all published.
  bool all_published = true;
  for (const v1::IterationMetrics& m : st.curve()) all_published &= m.feasible();
  if (all_published) {
    EXPECT_EQ(st.iteration(), 3);
    EXPECT_EQ(st.curve_size(), 3);
    EXPECT_EQ(st.rollouts_total(), 10 + 5 + 5);
  } else {
    EXPECT_GE(st.iteration(), 3);
    EXPECT_GE(st.rollouts_total(), 10 + 5 + 5);
  }
  EXPECT_GE(st.policy_version(), 2);  // at least one learned policy was published and used
  int64_t newest_fetched = 0;
  for (const v1::WorkerStatus& w : st.workers()) {
    newest_fetched = std::max(newest_fetched, w.last_fetched_version());
  }
  EXPECT_GE(newest_fetched, 2);
  // The CLI's curve of the same run, with its plot.
  const std::string png = dir.File("curve.png");
  CommandResult curve = RunCommand(
      Cli(server.address(), {"curve", "--experiment=pendulum-small", absl::StrCat("--plot=", png)}),
      dir.path());
  EXPECT_EQ(curve.exit_code, 0) << curve.err;
  EXPECT_THAT(curve.out, HasSubstr("learning curve of 'pendulum-small'"));
  EXPECT_THAT(testing_util::ReadFileOrEmpty(png).substr(0, 4), "\x89PNG");
  // The evaluation mode reads the same policy.
  CommandResult eval = RunCommand(
      Sim(server.address(), {"--experiment=pendulum-small", "--env=pendulum", "--evaluate",
                             "--eval_episodes=2", "--eval_steps=20"}),
      dir.path());
  EXPECT_EQ(eval.exit_code, 0) << eval.err;
  EXPECT_THAT(eval.out, HasSubstr("swing-up: "));
  EXPECT_THAT(eval.out, HasSubstr("noisy episodes from hanging ending within 0.30 rad"));
  // The noisy episodes start from --init, and the line says so (before: "from hanging" always).
  CommandResult uniform = RunCommand(
      Sim(server.address(), {"--experiment=pendulum-small", "--env=pendulum", "--evaluate",
                             "--eval_episodes=2", "--eval_steps=20", "--init=uniform"}),
      dir.path());
  EXPECT_EQ(uniform.exit_code, 0) << uniform.err;
  EXPECT_THAT(uniform.out, HasSubstr("noisy episodes from --init=uniform ending within 0.30 rad"));
  // Readers (the evaluation, the CLI's policy get) are not listed as workers.
  ASSERT_EQ(RunCommand(Cli(server.address(), {"policy", "get", "--experiment=pendulum-small"}),
                       dir.path())
                .exit_code,
            0);
  const v1::ExperimentStatus after = StatusOf(stub.get(), "pendulum-small");
  for (const v1::WorkerStatus& w : after.workers()) {
    EXPECT_THAT(w.worker_id(), Not(AnyOf(HasSubstr("evaluate"), HasSubstr("reps-cli"))));
  }
  server.process().Signal(SIGTERM);
  EXPECT_EQ(server.process().ExitCode(absl::Seconds(60)), 0);
}

TEST(SimProcessTest, WorkersSurviveAServerRestartWithoutLosingOrDuplicatingRollouts) {
  TempDir dir;
  RestartableServer restartable(dir, "restart");
  ASSERT_TRUE(restartable.Start("first")) << restartable.server().log();
  const std::string address = restartable.server().address();
  // 4 workers at 400 steps/s each (pendulum roll-outs average 50 steps): the 150 roll-outs take
  // several seconds, so the restart below lands in the middle of the run.
  testing_util::ChildProcess sim(
      Sim(address, {"--experiment=restart", "--env=pendulum", "--workers=4", "--rate_hz=400",
                    "--max_rollouts=150", "--progress_seconds=0.2", "--max_seconds=200"}),
      dir.File("sim.out"), dir.File("sim.err"));
  auto stub = Stub(address);
  ASSERT_TRUE(WaitUntil([&] { return StatusOf(stub.get(), "restart").rollouts_total() >= 20; }))
      << sim.out() << sim.err();
  restartable.server().process().Signal(SIGKILL);
  ASSERT_NE(restartable.server().process().Wait(absl::Seconds(30)), -1);
  // reps-sim notices (and says so) and keeps going.
  EXPECT_TRUE(WaitUntil([&] { return absl::StrContains(sim.out(), " is unreachable ("); },
                        absl::Seconds(30)))
      << sim.out();
  EXPECT_TRUE(sim.running());
  ASSERT_TRUE(restartable.Start("second")) << restartable.server().log();
  EXPECT_EQ(sim.ExitCode(absl::Seconds(180)), 0) << sim.out() << sim.err();
  const std::string out = sim.out();
  EXPECT_THAT(out, HasSubstr("stopped (--max_rollouts=150 reached)"));
  EXPECT_THAT(out, HasSubstr("answers again"));
  // The progress lines after it do not repeat what the workers noted during the outage (the
  // first one used to end in "waiting for the learner: ... cannot reach ...").
  const size_t back = out.find("answers again");
  ASSERT_NE(back, std::string::npos);
  EXPECT_THAT(out.substr(back), Not(HasSubstr("cannot reach"))) << out.substr(back);
  EXPECT_THAT(out, HasSubstr("150 roll-outs"));
  EXPECT_THAT(out, HasSubstr("150 acknowledged"));
  EXPECT_THAT(out, HasSubstr("0 refused, 0 unsent"));
  // Every roll-out is stored exactly once: none lost in the crash, none stored twice by the
  // resubmits of batches whose answer the crash swallowed.
  auto stub2 = Stub(restartable.server().address());
  EXPECT_EQ(StatusOf(stub2.get(), "restart").rollouts_total(), 150);
  restartable.server().process().Signal(SIGTERM);
  EXPECT_EQ(restartable.server().process().ExitCode(absl::Seconds(60)), 0);
}

TEST(SimProcessTest, ThirtyTwoConcurrentWorkersRunWithoutErrors) {
  TempDir dir;
  FakeServer fake(dir, "many");
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  CommandResult r = RunCommand(
      Sim(fake.server->address(), {"--experiment=many", "--env=pendulum", "--workers=32",
                                   "--rate_hz=200", "--pace=free", "--max_seconds=4",
                                   "--progress_seconds=1", "--worker_prefix=load"}),
      dir.path(), absl::Seconds(120));
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_EQ(r.err, "");
  EXPECT_THAT(r.out, HasSubstr("stopped (--max_seconds=4 reached)"));
  EXPECT_THAT(r.out, HasSubstr("0 refused, 0 unsent"));
  EXPECT_THAT(r.out, Not(HasSubstr("retrying")));
  const int64_t acknowledged = NumberBefore(r.out, "acknowledged");
  EXPECT_GT(acknowledged, 32);
  auto stub = Stub(fake.server->address());
  const v1::ExperimentStatus st = StatusOf(stub.get(), "many");
  EXPECT_EQ(st.rollouts_total(), acknowledged);
  int load_workers = 0;
  for (const v1::WorkerStatus& w : st.workers()) {
    load_workers += absl::StartsWith(w.worker_id(), "load/w") && w.rollouts() > 0 ? 1 : 0;
  }
  EXPECT_EQ(load_workers, 32);
  EXPECT_THAT(fake.server->log(), Not(HasSubstr(" E ")));
  // The status table lists the 16 last seen and counts the rest.
  CommandResult status =
      RunCommand(Cli(fake.server->address(), {"status", "--experiment=many"}), dir.path());
  EXPECT_EQ(status.exit_code, 0) << status.err;
  EXPECT_THAT(status.out, HasSubstr("workers: 32 seen, 32 active\n"));
  EXPECT_THAT(status.out, HasSubstr("... and 16 more, last seen "));
  int listed = 0;
  for (absl::string_view line : absl::StrSplit(status.out, '\n')) {
    listed += absl::StrContains(line, "load/w") ? 1 : 0;
  }
  EXPECT_EQ(listed, 16);
}

TEST(SimProcessTest, SigtermStopsCleanlyAfterUploadingWhatIsQueued) {
  TempDir dir;
  FakeServer fake(dir, "stop");
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  testing_util::ChildProcess sim(
      Sim(fake.server->address(), {"--experiment=stop", "--env=pendulum", "--workers=3",
                                   "--rate_hz=500", "--progress_seconds=0.5"}),
      dir.File("sim.out"), dir.File("sim.err"));
  auto stub = Stub(fake.server->address());
  ASSERT_TRUE(WaitUntil([&] { return StatusOf(stub.get(), "stop").rollouts_total() >= 10; }))
      << sim.out() << sim.err();
  sim.Signal(SIGTERM);
  EXPECT_EQ(sim.ExitCode(absl::Seconds(60)), 0) << sim.out() << sim.err();
  const std::string out = sim.out();
  EXPECT_THAT(out, HasSubstr("stopped (SIGTERM)"));
  EXPECT_THAT(out, HasSubstr("0 refused, 0 unsent"));
  // What it reports as acknowledged is what the server holds (the roll-outs cut short by the
  // stop included).
  EXPECT_EQ(StatusOf(stub.get(), "stop").rollouts_total(), NumberBefore(out, "acknowledged"));
}

// Without --seed each run draws its own seed and prints it (before, every run and every
// replica of a deployment used seed 1 and replayed the same noise); --seed repeats one.
TEST(SimProcessTest, EachRunGetsItsOwnSeedUnlessOneIsGiven) {
  TempDir dir;
  FakeServer fake(dir, "seeds");
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  const auto seed_of = [&](std::vector<std::string> extra) -> std::string {
    std::vector<std::string> args = {"--experiment=seeds", "--env=pendulum", "--max_rollouts=1",
                                     "--rate_hz=0", "--pace=free"};
    args.insert(args.end(), extra.begin(), extra.end());
    CommandResult r = RunCommand(Sim(fake.server->address(), args), dir.path());
    EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
    const size_t at = r.out.find(", seed ");
    if (at == std::string::npos) return "";
    const size_t begin = at + 7;
    return r.out.substr(begin, r.out.find(',', begin) - begin);
  };
  const std::string first = seed_of({});
  const std::string second = seed_of({});
  EXPECT_FALSE(first.empty());
  EXPECT_NE(first, "0");
  EXPECT_NE(first, second);
  EXPECT_EQ(seed_of({"--seed=" + first}), first);
}

// Times it cannot keep are usage errors before anything starts (nothing listens on port 1; the
// checks come before the connection). Before, --max_seconds=inf stopped at once (an overflow of
// the steady clock), --progress_seconds=inf printed a line every 50 ms, nan meant "no limit",
// and negative timeouts were taken.
TEST(SimProcessTest, RefusesTimesItCannotKeep) {
  TempDir dir;
  for (const auto& [flag, message] : std::vector<std::pair<std::string, std::string>>{
           {"--max_seconds=inf", "--max_seconds is inf; must be 0..1e+09 (0: none)"},
           {"--max_seconds=1e300", "--max_seconds is 1e+300; must be 0..1e+09"},
           {"--max_seconds=nan", "--max_seconds is nan; must be 0..1e+09"},
           {"--max_seconds=-1", "--max_seconds is -1; must be 0..1e+09"},
           {"--progress_seconds=inf", "--progress_seconds is inf; must be 0..1e+09"},
           {"--until_iteration=-1", "--until_iteration is -1; must be >= 0"},
           {"--drain_timeout=-5s", "--drain_timeout is -5s; must be >= 0"},
           {"--connect_timeout=-1s", "--connect_timeout is -1s; must be >= 0"}}) {
    SCOPED_TRACE(flag);
    CommandResult r = RunCommand(
        Sim("127.0.0.1:1", {"--experiment=pendulum", "--env=pendulum", flag}), dir.path(),
        absl::Seconds(30));
    EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
    EXPECT_THAT(r.err, HasSubstr(message));
  }
}

TEST(SimProcessTest, RefusesAnEnvironmentThatDoesNotFitTheExperiment) {
  TempDir dir;
  FakeServer fake(dir, "mismatch");
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  CommandResult r = RunCommand(
      Sim(fake.server->address(), {"--experiment=mismatch", "--env=reaching", "--max_rollouts=1"}),
      dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("environment 'reaching' vs experiment 'mismatch': observation.dim "
                               "is 2 but the environment observes 4"));
  // --evaluate's options are named as flags, and refused as usage errors.
  r = RunCommand(Sim(fake.server->address(), {"--experiment=mismatch", "--env=pendulum",
                                              "--evaluate", "--eval_episodes=0"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--eval_episodes = 0: must be >= 1"));
}

TEST(CliProcessTest, CommandsAgainstAServer) {
  TempDir dir;
  FakeServer fake(dir, "first");
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  const std::string a = fake.server->address();
  const std::string config = WriteConfig(dir, SmallConfig("cli", 4, 2, 4));

  CommandResult r = RunCommand(Cli(a, {"experiments", "create", absl::StrCat("--config=", config)}),
                               dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("created experiment 'cli'"));
  EXPECT_THAT(r.out, Not(HasSubstr("Halton")));  // iid maps: nothing to say
  r = RunCommand(Cli(a, {"experiments", "create", absl::StrCat("--config=", config)}), dir.path());
  EXPECT_THAT(r.out, HasSubstr("unchanged"));
  v1::ExperimentConfig halton = SmallConfig("cli-halton", 4, 2, 4);
  halton.mutable_features()->set_value_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
  // A description's control characters are shown escaped, so the row stays one line (before, a
  // newline split it and a NUL cut it); UTF-8 stays as it is.
  halton.set_description(std::string("two\nlines\tand a \0 nul, \u03b5 = 0.5", 31));
  r = RunCommand(Cli(a, {"experiments", "create",
                         absl::StrCat("--config=", WriteConfig(dir, halton))}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("created experiment 'cli-halton'"));
  EXPECT_THAT(r.out, HasSubstr("features 20/20/20, V's frequencies Halton-paired;"));

  r = RunCommand(Cli(a, {"experiments", "list"}), dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("first"));
  EXPECT_THAT(r.out, HasSubstr("cli"));
  EXPECT_THAT(r.out, HasSubstr("two\\nlines\\tand a \\x00 nul, \u03b5 = 0.5\n"));

  // policy get: JSON that parses back into the message.
  r = RunCommand(Cli(a, {"policy", "get", "--experiment=cli", "--format=json"}), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::Policy policy;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &policy).ok()) << r.out;
  EXPECT_EQ(policy.experiment(), "cli");
  EXPECT_EQ(policy.version(), 1);
  EXPECT_TRUE(policy.exploratory());
  r = RunCommand(Cli(a, {"policy", "get", "--experiment=cli"}), dir.path());
  EXPECT_THAT(r.out, HasSubstr("policy of 'cli': version 1, iteration 0, exploratory"));

  // policy act: the exploratory policy has mean 0 and std 1 (SmallConfig).
  r = RunCommand(Cli(a, {"policy", "act", "--experiment=cli", "--observation=0.5,-0.1"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("mean action [0]"));
  EXPECT_THAT(r.out, HasSubstr("std 1 per action dim"));
  r = RunCommand(
      Cli(a, {"policy", "act", "--experiment=cli", "--observation=0.5,-0.1", "--format=json"}),
      dir.path());
  google::protobuf::Struct act;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &act).ok()) << r.out;
  EXPECT_EQ(act.fields().at("std").number_value(), 1.0);
  EXPECT_EQ(act.fields().at("mean").list_value().values_size(), 1);
  // A wrong observation size is a clear error.
  r = RunCommand(Cli(a, {"policy", "act", "--experiment=cli", "--observation=1,2,3"}), dir.path());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.err, HasSubstr("--observation has 3 values, but experiment 'cli' observes 2"));
  r = RunCommand(Cli(a, {"policy", "act", "--experiment=cli", "--observation=1,x"}), dir.path());
  EXPECT_THAT(r.err, HasSubstr("--observation: 'x' is not a finite number"));

  // Roll-outs make the fake learner update (4 initial, then every 2); the curve lists them.
  {
    auto stub = Stub(a);
    int next = 0;
    for (int round = 1; round <= 2; ++round) {
      grpc::ClientContext ctx;
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
      v1::SubmitRolloutsRequest req;
      req.set_experiment("cli");
      for (int i = 0; i < (round == 1 ? 4 : 2); ++i) {
        *req.add_rollouts() = testing_util::MakeRolloutProto(absl::StrCat("r", next++), 5);
        if (round == 2) {  // as the robot bridge sends them
          v1::Rollout* m = req.mutable_rollouts(i);
          for (const char* n : {"theta", "theta_dot", "torque"}) m->add_measurement_names(n);
          for (int k = 0; k < 15; ++k) m->add_measurements(-3.0f + 0.1f * static_cast<float>(k));
          m->set_finished_unix_ms(1797000000123 + i);  // 2026-12-11 14:40:00.123 UTC (+ i ms)
        }
      }
      v1::SubmitRolloutsResponse resp;
      ASSERT_TRUE(stub->SubmitRollouts(&ctx, req, &resp).ok());
      ASSERT_TRUE(WaitUntil([&] { return StatusOf(stub.get(), "cli").iteration() >= round; }));
    }
  }
  const std::string png = dir.File("cli.png");
  r = RunCommand(Cli(a, {"curve", "--experiment=cli", absl::StrCat("--plot=", png)}), dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("iter  policy"));
  EXPECT_THAT(r.out, HasSubstr("policy KL"));
  EXPECT_THAT(r.out, HasSubstr("dual dim"));
  EXPECT_THAT(r.out, HasSubstr(absl::StrCat("wrote ", png)));
  EXPECT_EQ(testing_util::ReadFileOrEmpty(png).substr(0, 4), "\x89PNG");
  r = RunCommand(Cli(a, {"curve", "--experiment=cli", "--format=csv"}), dir.path());
  std::vector<std::string> lines = absl::StrSplit(r.out, '\n', absl::SkipEmpty());
  ASSERT_GE(lines.size(), 3u);
  EXPECT_TRUE(absl::StartsWith(lines[0], "iteration,policy_version,feasible"));
  EXPECT_TRUE(absl::EndsWith(lines[0], ",update_seconds,policy_kl,dual_dimension")) << lines[0];
  const std::vector<std::string> row = absl::StrSplit(lines[1], ',');
  ASSERT_EQ(row.size(), 12u) << lines[1];
  EXPECT_FALSE(row[10].empty()) << lines[1];  // a published version has its KL
  // The dual's dimension (V's basis after rank reduction or PCA): what a vision experiment
  // reads to see whether its fixed bandwidths suit the camera's units. The fake learner
  // reports 3 + its update count.
  EXPECT_EQ(row[0], "1") << lines[1];
  EXPECT_EQ(row[11], "4") << lines[1];
  // The stored roll-outs: a table and the Fig. 8a phase plot, from the measurements where the
  // roll-outs have them, else from the observation layout.
  r = RunCommand(Cli(a, {"rollouts", "list", "--experiment=cli", "--newest=3"}), dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("3 of the 6 roll-outs of 'cli'"));
  EXPECT_THAT(r.out, HasSubstr("r5"));
  EXPECT_THAT(r.out, HasSubstr("theta,theta_dot,torque"));
  // The worker's finish time where it sent one (r4, r5), "-" where not (r3).
  EXPECT_THAT(r.out, HasSubstr("finished (UTC)"));
  EXPECT_THAT(r.out, HasSubstr("2026-12-11 14:40:00.124"));
  EXPECT_THAT(r.out, HasSubstr("2026-12-11 14:40:00.123"));
  int r3_lines = 0;
  for (absl::string_view line : absl::StrSplit(r.out, '\n')) {
    if (absl::StrContains(line, " r3 ")) {
      ++r3_lines;
      EXPECT_THAT(line, HasSubstr(" -  ")) << line;
    }
  }
  EXPECT_EQ(r3_lines, 1) << r.out;
  EXPECT_THAT(r.out, Not(HasSubstr("r2 ")));
  const std::string phase = dir.File("phase.png");
  r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=cli", "--newest=2",
                         absl::StrCat("--plot=", phase)}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("2 roll-outs of 'cli' (seq 5-6), angle,velocity,torque from "
                               "theta,theta_dot,torque; a line breaks wherever theta jumps by "
                               "more than pi"));
  EXPECT_EQ(testing_util::ReadFileOrEmpty(phase).substr(0, 4), "\x89PNG");
  // The periodic observation dim breaks the line on whichever axis it is (before: only on x).
  r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=cli", "--newest=6",
                         "--phase=obs:1,obs:0,act:0", absl::StrCat("--plot=", phase)}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("from obs:1,obs:0,act:0; a line breaks wherever obs:0 jumps by "
                               "more than pi\n"));
  r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=cli", "--newest=6",
                         absl::StrCat("--plot=", phase)}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("from obs:0,obs:1,act:0 and theta,theta_dot,torque; a line breaks "
                               "wherever obs:0 or theta jumps by more than pi\n"));
  for (const auto& [args, message] : std::vector<std::pair<std::vector<std::string>, std::string>>{
           {{"--phase=theta,theta_dot,torque", "--newest=6"},
            "--phase: roll-out 'r0' has no measurement 'theta' (it has: none)"},
           {{"--phase=obs:5,obs:1,act:0"},
            "--phase source 'obs:5': the experiment has 2 observation dims"},
           {{"--phase=theta,torque"}, "--phase is 'theta,torque'; expected auto or three"},
           {{"--newest=0"}, "--newest is 0; expected 1 to 1000"}}) {
    std::vector<std::string> cmd = {"rollouts", "phase-plot", "--experiment=cli",
                                    absl::StrCat("--plot=", phase)};
    cmd.insert(cmd.end(), args.begin(), args.end());
    r = RunCommand(Cli(a, cmd), dir.path());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_THAT(r.err, HasSubstr(message));
  }
  r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=cli"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--plot=FILE.png is required for rollouts phase-plot"));
  // An observation that is not the pendulum's (angle, velocity) and no measurements: auto refuses
  // to plot obs:0 against obs:1 as a phase space (before, the puddle world's pixels were drawn
  // as one); named sources still work.
  {
    v1::ExperimentConfig three = SmallConfig("three", 100, 2, 100);
    three.mutable_observation()->set_dim(3);
    ASSERT_EQ(RunCommand(Cli(a, {"experiments", "create",
                                 absl::StrCat("--config=", WriteConfig(dir, three))}),
                         dir.path())
                  .exit_code,
              0);
    auto stub = Stub(a);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    v1::SubmitRolloutsRequest req;
    req.set_experiment("three");
    *req.add_rollouts() = testing_util::MakeRolloutProto("t0", 5, 3);
    v1::SubmitRolloutsResponse resp;
    ASSERT_TRUE(stub->SubmitRollouts(&ctx, req, &resp).ok());
    r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=three",
                           absl::StrCat("--plot=", phase)}),
                   dir.path());
    EXPECT_EQ(r.exit_code, 2) << r.out;
    EXPECT_THAT(r.err, HasSubstr("--phase=auto: roll-out t0 of 'three' has no theta, theta_dot "
                                 "and torque measurements, and the experiment's observation (3 "
                                 "dims) is not the pendulum's"));
    r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=three",
                           "--phase=obs:2,obs:1,act:0", absl::StrCat("--plot=", phase)}),
                   dir.path());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_THAT(r.out, HasSubstr("from obs:2,obs:1,act:0"));
    EXPECT_THAT(r.out, Not(HasSubstr("a line breaks")));  // neither dim is periodic
  }
  r = RunCommand(Cli(a, {"rollouts", "list", "--experiment=cli", "--format=json"}), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::ListRolloutsResponse listed;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &listed).ok()) << r.out;
  EXPECT_EQ(listed.rollouts_size(), 6);
  EXPECT_EQ(listed.rollouts(5).measurement_names(2), "torque");
  // JSON has the observations (before: "observations": [], as if the roll-outs were empty).
  EXPECT_GT(listed.rollouts(5).observations_size(), listed.rollouts(5).actions_size());
  // Every roll-out here is of policy version 1: asking for newer finds none.
  r = RunCommand(Cli(a, {"rollouts", "list", "--experiment=cli", "--min_policy_version=2"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("0 of the 6 roll-outs of 'cli'"));
  r = RunCommand(Cli(a, {"rollouts", "phase-plot", "--experiment=cli", "--min_policy_version=2",
                         absl::StrCat("--plot=", phase)}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("experiment 'cli' has no stored roll-outs of that policy version "
                               "or newer"));
  r = RunCommand(Cli(a, {"status", "--experiment=cli"}), dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  // The update's time: the service's total first, as curve's and watch's "update s" column.
  EXPECT_THAT(r.out, HasSubstr(" s in the service (the learner "));
  r = RunCommand(Cli(a, {"status", "--experiment=cli", "--format=json"}), dir.path());
  v1::GetStatusResponse status;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &status).ok()) << r.out;
  ASSERT_EQ(status.experiments_size(), 1);
  EXPECT_GE(status.experiments(0).iteration(), 2);
  // The curve's JSON carries the same status fields (before: iteration 0 and state "").
  CommandResult curve_json = RunCommand(Cli(a, {"curve", "--experiment=cli", "--format=json"}),
                                        dir.path());
  v1::ExperimentStatus curve_status;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(curve_json.out, &curve_status).ok())
      << curve_json.out;
  EXPECT_EQ(curve_status.iteration(), status.experiments(0).iteration());
  EXPECT_FALSE(curve_status.state().empty());
  EXPECT_EQ(curve_status.policy_version(), status.experiments(0).policy_version());
  EXPECT_GE(curve_status.curve_size(), 2);
  r = RunCommand(Cli(a, {"status"}), dir.path());
  EXPECT_THAT(r.out, HasSubstr("experiment 'cli': iteration"));
  EXPECT_THAT(r.out, HasSubstr(", policy KL "));
  // The last update's dual dimension: the fake learner's 3 + its update count.
  EXPECT_THAT(r.out, HasSubstr(absl::StrCat(", dual dimension ",
                                            3 + status.experiments(0).iteration(), ",")));
  EXPECT_THAT(r.out, HasSubstr("experiment 'first': iteration 0"));

  r = RunCommand(Cli(a, {"experiments", "delete", "cli"}), dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = RunCommand(Cli(a, {"policy", "get", "--experiment=cli"}), dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("cli"));

  // Usage errors.
  r = RunCommand(Cli(a, {"policy", "get"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--experiment is required for 'policy get'"));
  r = RunCommand(Cli(a, {"frobnicate"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("unknown command 'frobnicate'"));
  r = RunCommand(Cli(a, {"experiments", "create", "--config=/nonexistent.textproto"}), dir.path());
  EXPECT_THAT(r.err, HasSubstr("--config: cannot open '/nonexistent.textproto'"));
  // A watch's plot path is checked before the watch starts, not at its first redraw.
  r = RunCommand(Cli(a, {"watch", "--experiment=first", "--plot=/nonexistent-dir/w.png"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--plot: cannot write '/nonexistent-dir/w.png': No such file or "
                               "directory"));
  // A client refuses a port the server could not listen on (gRPC dialled it modulo 65536).
  r = RunCommand(Cli("127.0.0.1:117636", {"status"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--server: address '127.0.0.1:117636' is not host:port with a port "
                               "1..65535"));
}

// Submits `n` small roll-outs to experiment `e` (ids prefix0...).
void SubmitSmall(v1::Learner::Stub* stub, const std::string& e, const std::string& prefix, int n) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::SubmitRolloutsRequest req;
  req.set_experiment(e);
  for (int i = 0; i < n; ++i) {
    *req.add_rollouts() = testing_util::MakeRolloutProto(absl::StrCat(prefix, i), 4);
  }
  v1::SubmitRolloutsResponse resp;
  const grpc::Status s = stub->SubmitRollouts(&ctx, req, &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
}

// reps-cli watch prints each update as it is published (not all at the end), redraws the plot,
// ends at --until_iteration or on SIGINT (exit 0 both), keeps stdout a CSV with --format=csv,
// and refuses bad input.
TEST(CliProcessTest, WatchPrintsEachUpdateAsItIsPublished) {
  TempDir dir;
  FakeServer fake(dir, "w");  // the first update after 6 roll-outs, then every 3
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  const std::string a = fake.server->address();
  auto stub = Stub(a);
  const std::string png = dir.File("watch.png");
  {
    ChildProcess watch(
        Cli(a, {"watch", "--experiment=w", "--until_iteration=2", absl::StrCat("--plot=", png)}),
        dir.File("watch.out"), dir.File("watch.err"));
    ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "until iteration 2"); }))
        << watch.out() << watch.err();
    EXPECT_THAT(watch.out(), HasSubstr("watching 'w' on "));
    SubmitSmall(stub.get(), "w", "a", 6);  // iteration 1, policy v2
    ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "v2"); }))
        << watch.out() << watch.err();
    EXPECT_TRUE(watch.running());  // iteration 2 is still to come
    EXPECT_THAT(watch.out(), Not(HasSubstr("v3")));
    SubmitSmall(stub.get(), "w", "b", 3);  // iteration 2, policy v3: the watch ends
    EXPECT_EQ(watch.ExitCode(absl::Seconds(60)), 0) << watch.out() << watch.err();
    EXPECT_THAT(watch.out(), HasSubstr("v3"));
    EXPECT_THAT(watch.out(), HasSubstr("reward/step"));
    EXPECT_EQ(ReadFileOrEmpty(png).substr(0, 4), "\x89PNG");
  }
  {
    // Started after iteration 2: it shows that one, then follows; SIGINT stops it.
    ChildProcess watch(Cli(a, {"watch", "--experiment=w", "--format=csv"}),
                       dir.File("watch2.out"), dir.File("watch2.err"));
    ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "\n2,3,1,"); }))
        << watch.out() << watch.err();
    SubmitSmall(stub.get(), "w", "c", 3);  // iteration 3, policy v4
    ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "\n3,4,1,"); }))
        << watch.out() << watch.err();
    watch.Signal(SIGUSR1);  // someone else's signal: ignored, the watch goes on
    absl::SleepFor(absl::Milliseconds(200));
    EXPECT_TRUE(watch.running());
    watch.Signal(SIGINT);
    EXPECT_EQ(watch.ExitCode(absl::Seconds(30)), 0) << watch.err();
    const std::string out = watch.out();
    EXPECT_TRUE(absl::StartsWith(out, "iteration,policy_version,feasible,")) << out;
    EXPECT_THAT(out, Not(HasSubstr("\n1,2,1,")));  // only the newest when it started
    EXPECT_THAT(watch.err(), HasSubstr("watching 'w'"));
    EXPECT_THAT(watch.err(), HasSubstr("stopped (interrupt) after iteration 3"));
  }
  CommandResult r =
      RunCommand(Cli(a, {"watch", "--experiment=w", "--until_iteration=-1"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--until_iteration is -1"));
  r = RunCommand(Cli(a, {"watch", "--experiment=w", "--format=json"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--format 'json' is not valid here; valid: text, csv"));
  r = RunCommand(Cli(a, {"watch"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--experiment is required for 'watch'"));
  r = RunCommand(Cli(a, {"watch", "--experiment=nope"}), dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("nope"));
}

// An update that publishes no version (an infeasible dual) still gets its line: the watch
// re-reads the curve every --recheck_seconds, and --until_iteration counts it.
TEST(CliProcessTest, WatchShowsAnInfeasibleUpdateByRereadingTheCurve) {
  TempDir dir;
  FakeServer fake(dir, "w", {}, "infeasible", {"REPS_FAKE_INFEASIBLE=1"});
  ServerChild& server = *fake.server;
  ASSERT_TRUE(server.WaitListening()) << server.log();
  ChildProcess watch(Cli(server.address(), {"watch", "--experiment=w", "--until_iteration=1",
                                            "--recheck_seconds=0.5"}),
                     dir.File("watch.out"), dir.File("watch.err"));
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "until iteration 1"); }))
      << watch.out() << watch.err();
  auto stub = Stub(server.address());
  SubmitSmall(stub.get(), "w", "a", 6);  // iteration 1: no policy, so no new version
  EXPECT_EQ(watch.ExitCode(absl::Seconds(30)), 0) << watch.out() << watch.err();
  EXPECT_THAT(watch.out(), HasSubstr("no policy: fake: no eta meets the KL bound"));
  const CommandResult r = RunCommand(
      Cli(server.address(), {"watch", "--experiment=w", "--recheck_seconds=-1"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--recheck_seconds is -1"));
}

// An update that failed with an error computed no eta, KL, ESS or dual: status and curve show
// them as "-" and say the update failed (before, zeros under "no policy (infeasible)").
TEST(CliProcessTest, AFailedUpdateShowsNoMetrics) {
  TempDir dir;
  FakeServer fake(dir, "f", {}, "failing", {"REPS_FAKE_ERROR=1"});
  ServerChild& server = *fake.server;
  ASSERT_TRUE(server.WaitListening()) << server.log();
  auto stub = Stub(server.address());
  SubmitSmall(stub.get(), "f", "a", 6);
  CommandResult curve;
  ASSERT_TRUE(WaitUntil([&] {
    curve = RunCommand(Cli(server.address(), {"curve", "--experiment=f"}), dir.path());
    return curve.exit_code == 0 && absl::StrContains(curve.out, "update failed");
  })) << curve.out << curve.err;
  EXPECT_THAT(curve.out, ::testing::ContainsRegex(" - +- +- +- +- +[0-9.]+  no policy: update failed"));
  const CommandResult status =
      RunCommand(Cli(server.address(), {"status", "--experiment=f"}), dir.path());
  EXPECT_EQ(status.exit_code, 0) << status.err;
  EXPECT_THAT(status.out, HasSubstr("-> no policy (the update failed)"));
  EXPECT_THAT(status.out, HasSubstr("eta -, KL -, ESS -, dual dimension -, mean reward/step -"));
}

// A watch rides out a server crash and restart with one note when the server goes and one
// when it is back (before the fix: a note per failed attempt, several a second), then goes on
// showing updates.
TEST(CliProcessTest, WatchNotesAnOutageOnceAndGoesOnAfterTheRestart) {
  TempDir dir;
  RestartableServer restartable(dir, "w");
  ASSERT_TRUE(restartable.Start("first")) << restartable.server().log();
  const std::string address = restartable.server().address();
  ChildProcess watch(Cli(address, {"watch", "--experiment=w", "--recheck_seconds=0.5"}),
                     dir.File("watch.out"), dir.File("watch.err"));
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "a line per update"); }))
      << watch.out() << watch.err();
  restartable.server().process().Signal(SIGKILL);
  ASSERT_NE(restartable.server().process().Wait(absl::Seconds(30)), -1);
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.err(), " is unreachable ("); }))
      << watch.err();
  // Three seconds of outage: about six rechecks and many failed attempts, and no more notes.
  absl::SleepFor(absl::Seconds(3));
  EXPECT_TRUE(watch.running());
  std::string err = watch.err();
  EXPECT_EQ(std::vector<std::string>(absl::StrSplit(err, '\n', absl::SkipEmpty())).size(), 1u)
      << err;
  ASSERT_TRUE(restartable.Start("second")) << restartable.server().log();
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.err(), "answers again (after "); }))
      << watch.err();
  auto stub = Stub(address);
  SubmitSmall(stub.get(), "w", "a", 6);  // iteration 1, policy v2
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(watch.out(), "v2"); }))
      << watch.out() << watch.err();
  watch.Signal(SIGINT);
  EXPECT_EQ(watch.ExitCode(absl::Seconds(30)), 0) << watch.err();
  err = watch.err();
  EXPECT_THAT(err, Not(HasSubstr("reconnecting in")));
  std::vector<std::string> lines = absl::StrSplit(err, '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 2u) << err;
  EXPECT_THAT(lines[0], HasSubstr("is unreachable ("));
  EXPECT_THAT(lines[1], HasSubstr("answers again"));
  EXPECT_THAT(watch.out(), HasSubstr("stopped (interrupt) after iteration 1"));
  restartable.server().process().Signal(SIGTERM);
  EXPECT_EQ(restartable.server().process().ExitCode(absl::Seconds(60)), 0);
}

// A watch interrupted while its first call waits on a server that never answers (a socket that
// listens and never speaks) ends with exit 0 and says it was stopped, not that the call failed
// (before the fix: the signal waited for the call, which then failed, exit 1).
TEST(CliProcessTest, WatchStopsOnInterruptWhileACallIsWaiting) {
  TempDir dir;
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  ASSERT_EQ(listen(fd, 16), 0);
  socklen_t len = sizeof(addr);
  ASSERT_EQ(getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  const std::string address = absl::StrCat("127.0.0.1:", ntohs(addr.sin_port));
  ChildProcess watch(Cli(address, {"watch", "--experiment=w", "--rpc_timeout=60s"}),
                     dir.File("mute.out"), dir.File("mute.err"));
  // A connection in the listen queue means the watch has its channel, and so its signal mask
  // (blocked before the channel starts): a SIGINT now tests the waiting call, not a process that
  // has not yet loaded (a fixed 1 s sleep before this assumed it had).
  pollfd pending{fd, POLLIN, 0};
  if (poll(&pending, 1, /*timeout_ms=*/60000) != 1) {
    close(fd);
    FAIL() << "the watch never connected";
  }
  EXPECT_TRUE(watch.running());  // waiting for the first GetStatus
  watch.Signal(SIGINT);
  EXPECT_EQ(watch.ExitCode(absl::Seconds(20)), 0) << watch.out() << watch.err();
  EXPECT_THAT(watch.out(), HasSubstr("stopped (interrupt)"));
  close(fd);
}

// reps-sim says at once that the learner does not answer and how long it will keep trying
// (before: silence for --connect_timeout, a minute by default, then the error).
TEST(SimProcessTest, AnUnreachableLearnerIsSaidAtOnce) {
  TempDir dir;
  CommandResult r = RunCommand(
      Sim("127.0.0.1:1", {"--experiment=pendulum", "--env=pendulum", "--connect_timeout=2s"}),
      dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.out, HasSubstr("reps-sim: waiting for the learner, up to --connect_timeout=2s: "
                               "GetExperiment: cannot reach the learner at 127.0.0.1:1 (is "
                               "reps-server running there?) after 1 attempt"));
  EXPECT_THAT(r.err, HasSubstr("cannot reach the learner at 127.0.0.1:1"));
}

TEST(CliProcessTest, AnUnreachableServerIsNamed) {
  TempDir dir;
  CommandResult r = RunCommand({REPS_CLI_PATH, "--server=127.0.0.1:1", "status"}, dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("cannot reach the learner at 127.0.0.1:1 (is reps-server running "
                               "there?)"));
}

TEST(CliProcessTest, HelpListsTheCommandsAndFlags) {
  TempDir dir;
  CommandResult r = RunCommand({REPS_CLI_PATH, "--help"}, dir.path());
  const std::string help = r.out + r.err;
  for (const char* s : {"experiments list", "experiments create --config=FILE",
                        "experiments delete NAME", "status", "policy get", "policy act", "curve",
                        "rollouts list", "rollouts phase-plot", "watch --experiment=NAME",
                        "--until_iteration (", "--newest (", "--phase (",
                        "--server (", "--tls_ca (", "--token_file (", "--observation (",
                        "--plot (", "--format ("}) {
    EXPECT_THAT(help, HasSubstr(s)) << help;
  }
  r = RunCommand({REPS_SIM_PATH, "--help"}, dir.path());
  const std::string sim_help = r.out + r.err;
  for (const char* s : {"--workers (", "--rate_hz (", "--until_iteration (", "--max_rollouts (",
                        "--max_seconds (", "--evaluate (", "--server (", "--tls_ca ("}) {
    EXPECT_THAT(sim_help, HasSubstr(s)) << sim_help;
  }
}

// A command-specific flag the command does not read is refused before anything is sent (before,
// "status --plot=s.png" ran and wrote nothing, "experiments list --format=xml" printed text), and
// a --plot that cannot be written fails before the curve is fetched or printed (before: the
// whole table, then the error, exit 1). No server is needed: nothing is sent.
TEST(CliProcessTest, FlagsTheCommandDoesNotReadAndBadPlotPathsAreRefusedFirst) {
  TempDir dir;
  const struct {
    std::vector<std::string> args;
    const char* message;
  } cases[] = {
      {{"status", "--plot=s.png"},
       "--plot is not an option of 'status' (it is of curve, watch, rollouts phase-plot)"},
      {{"policy", "get", "--experiment=a", "--newest=5"},
       "--newest is not an option of 'policy get' (it is of rollouts list, rollouts phase-plot)"},
      {{"experiments", "list", "--experiment=a"},
       "--experiment is not an option of 'experiments list'"},
      {{"experiments", "list", "--format=xml"},
       "--format 'xml' is not valid here; valid: text, json"},
      {{"curve", "--experiment=a", "--plot=curve_noext"},
       "--plot: png path 'curve_noext' must end in .png"},
      {{"curve", "--experiment=a", absl::StrCat("--plot=", dir.File("missing/c.png"))},
       "--plot: cannot write"},
      {{"rollouts", "phase-plot", "--experiment=a", "--plot=p.jpg"},
       "--plot: png path 'p.jpg' must end in .png"},
  };
  for (const auto& c : cases) {
    std::vector<std::string> argv = {REPS_CLI_PATH, "--server=127.0.0.1:1"};
    argv.insert(argv.end(), c.args.begin(), c.args.end());
    CommandResult r = RunCommand(argv, dir.path());
    EXPECT_EQ(r.exit_code, 2) << absl::StrJoin(c.args, " ") << ": " << r.err;
    EXPECT_THAT(r.err, HasSubstr(c.message)) << absl::StrJoin(c.args, " ");
    EXPECT_EQ(r.out, "") << absl::StrJoin(c.args, " ");
    EXPECT_THAT(r.err, Not(HasSubstr("cannot reach"))) << absl::StrJoin(c.args, " ");
  }
  // A flag given at its default value changes nothing and passes the check.
  CommandResult r = RunCommand({REPS_CLI_PATH, "--server=127.0.0.1:1", "--rpc_timeout=1s",
                                "status", "--newest=20"},
                               dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("cannot reach"));
}

// --version names the program and the project's version (before: Abseil's default, "Debug build
// (NDEBUG not #defined)" on a release build); reps-cli refuses a value for it (before,
// "policy get --version=999" printed that and exited 0 without running the command).
TEST(CliProcessTest, VersionNamesTheProgramAndTakesNoValue) {
  TempDir dir;
  CommandResult r = RunCommand({REPS_CLI_PATH, "--version"}, dir.path());
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_EQ(r.out, absl::StrCat("reps-cli ", REPS_VERSION, "\n")) << r.err;
  r = RunCommand({REPS_SIM_PATH, "--version"}, dir.path());
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_EQ(r.out, absl::StrCat("reps-sim ", REPS_VERSION, "\n")) << r.err;
  r = RunCommand({REPS_CLI_PATH, "--server=127.0.0.1:1", "policy", "get", "--experiment=a",
                  "--version=999"},
                 dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--version=999: --version prints reps-cli's own version and "
                               "takes no value"));
  EXPECT_EQ(r.out, "");
}

TEST(CliProcessTest, TokensAndTlsAreUsed) {
  TempDir dir;
  const std::string key = dir.File("key.pem");
  const std::string cert = dir.File("cert.pem");
  const std::string openssl = absl::StrCat(
      "openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 1 "
      "-subj /CN=localhost -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout '",
      key, "' -out '", cert, "' 2>/dev/null");
  ASSERT_EQ(std::system(openssl.c_str()), 0) << "openssl could not make a test certificate";
  const std::string tokens = dir.File("tokens");
  std::ofstream(tokens) << "worker worker-token-0123456789 w\nadmin admin-token-0123456789 a\n";
  std::ofstream(dir.File("admin.token")) << "admin-token-0123456789\n";
  std::ofstream(dir.File("worker.token")) << "worker-token-0123456789\n";
  FakeServer fake(dir, "secure",
                  {absl::StrCat("--tls_cert=", cert), absl::StrCat("--tls_key=", key),
                   absl::StrCat("--tokens_file=", tokens)});
  ASSERT_TRUE(fake.server->WaitListening()) << fake.server->log();
  const std::string a = fake.server->address();
  const std::string ca = absl::StrCat("--tls_ca=", cert);
  const std::string config = WriteConfig(dir, SmallConfig("other", 4, 2, 4));

  CommandResult r = RunCommand(Cli(a, {ca, "experiments", "list"}), dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("UNAUTHENTICATED"));
  r = RunCommand(Cli(a, {"--tls_ca=/nonexistent/ca.pem", "experiments", "list"}), dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--tls_ca: cannot open '/nonexistent/ca.pem'"));
  // Without --tls_ca the connection fails; the message says a server is there and what it needs
  // (before: "is reps-server running there?", as for no server at all).
  r = RunCommand(Cli(a, {"--rpc_timeout=2s", "experiments", "list"}), dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("a server listens there but the connection failed: a server "
                               "started with --tls_cert needs --tls_ca (its certificate)"));
  r = RunCommand(Cli(a, {ca, absl::StrCat("--token_file=", dir.File("worker.token")),
                         "experiments", "list"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("secure"));
  r = RunCommand(Cli(a, {ca, absl::StrCat("--token_file=", dir.File("worker.token")),
                         "experiments", "create", absl::StrCat("--config=", config)}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("PERMISSION_DENIED"));
  r = RunCommand(Cli(a, {ca, "experiments", "create", absl::StrCat("--config=", config)}),
                 dir.path(), absl::Seconds(60), {"REPS_TOKEN=admin-token-0123456789"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  // Plain text against the TLS server fails (and says where it tried).
  r = RunCommand(Cli(a, {"--rpc_timeout=2s", "--token=admin-token-0123456789", "status"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr(a));
  // reps-sim with the worker token over TLS.
  r = RunCommand(Sim(a, {ca, absl::StrCat("--token_file=", dir.File("worker.token")),
                         "--experiment=secure", "--env=pendulum", "--max_rollouts=10"}),
                 dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("10 acknowledged"));
}

}  // namespace
}  // namespace reps
