// reps-robot-bridge across processes, against reps-server (the real learner) on free loopback
// ports started and stopped here: --robot=sim --camera=sim --lockstep driving a small vision
// experiment through learner updates; roll-outs buffered on disk while the server is down and
// sent once it is back, none lost and none stored twice (roll-out ids compared with the store);
// --help; bad flags and experiments that do not fit the bridge. Every wait is bounded (a guard
// against hangs, not a timing assertion).
#include <dirent.h>
#include <signal.h>

#include <algorithm>
#include <cstdint>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "google/protobuf/text_format.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "reps/v1/learner_service.grpc.pb.h"
#include "server/service/rollout_store.h"
#include "tests/service/process_util.h"
#include "tests/service/test_util.h"

#if !defined(REPS_SERVER_PATH) || !defined(REPS_BRIDGE_PATH)
#error "the binaries' paths must be defined by CMake"
#endif

namespace reps {
namespace {

using ::testing::ContainsRegex;
using ::testing::HasSubstr;
using ::testing::Not;
using testing_util::ChildProcess;
using testing_util::CommandResult;
using testing_util::RunCommand;
using testing_util::ServerChild;
using testing_util::TempDir;

// The robot-vision layout with a small learner (fast updates): 601 dims in groups 300/300/1,
// increments in [-1, 1] N m, 50-step roll-outs.
v1::ExperimentConfig SmallRobotConfig(const std::string& name, int initial, int per_update,
                                      int window) {
  v1::ExperimentConfig c;
  c.set_name(name);
  c.mutable_observation()->set_dim(601);
  c.mutable_observation()->add_group_sizes(300);
  c.mutable_observation()->add_group_sizes(300);
  c.mutable_observation()->add_group_sizes(1);
  c.mutable_action_bounds()->add_low(-1);
  c.mutable_action_bounds()->add_high(1);
  c.set_gamma(0.98);
  c.set_epsilon(0.8);
  c.mutable_features()->set_value(100);
  c.mutable_features()->set_embedding(100);
  c.mutable_features()->set_policy(100);
  c.mutable_hyper()->add_value_bandwidths(0.5);
  c.mutable_hyper()->add_value_bandwidths(1.4);
  c.mutable_hyper()->add_value_bandwidths(4.0);
  c.mutable_hyper()->set_optimize_value_bandwidths(false);
  c.set_seed(1);
  c.set_initial_rollouts(initial);
  c.set_rollouts_per_update(per_update);
  c.set_window_rollouts(window);
  c.set_exploration_std(1.0);
  c.set_max_rollout_steps(50);
  c.set_fixed_rollout_steps(50);
  return c;
}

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

v1::ExperimentStatus StatusOf(v1::Learner::Stub* stub, const std::string& experiment) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::GetStatusRequest req;
  req.set_experiment(experiment);
  v1::GetStatusResponse resp;
  if (!stub->GetStatus(&ctx, req, &resp).ok() || resp.experiments_size() != 1) return {};
  return resp.experiments(0);
}

template <typename F>
bool WaitUntil(F done, absl::Duration timeout = absl::Seconds(60)) {
  const absl::Time end = absl::Now() + timeout;
  while (!done()) {
    if (absl::Now() > end) return false;
    absl::SleepFor(absl::Milliseconds(20));
  }
  return true;
}

std::vector<std::string> Bridge(const std::string& address, std::vector<std::string> args) {
  std::vector<std::string> a = {REPS_BRIDGE_PATH, absl::StrCat("--server=", address)};
  a.insert(a.end(), args.begin(), args.end());
  return a;
}

// Finished roll-out files in a buffer directory (not temporaries, not corrupt/).
int BufferedFiles(const std::string& dir) {
  int n = 0;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d)) {
      if (absl::EndsWith(e->d_name, ".rollout") && e->d_name[0] != '.') ++n;
    }
    closedir(d);
  }
  return n;
}

// The ids of the bridge's per-roll-out lines ("roll-out <id>: ...").
std::vector<std::string> RolloutIds(const std::string& out) {
  std::vector<std::string> ids;
  for (absl::string_view line : absl::StrSplit(out, '\n')) {
    const size_t at = line.find("] roll-out ");
    if (at == absl::string_view::npos) continue;
    absl::string_view rest = line.substr(at + 11);
    ids.emplace_back(rest.substr(0, rest.find(':')));
  }
  return ids;
}

// Each roll-out line's id and its step count ("] roll-out ID: N steps, ...").
std::map<std::string, int> ReportedSteps(const std::string& out) {
  std::map<std::string, int> steps;
  for (absl::string_view line : absl::StrSplit(out, '\n')) {
    const size_t at = line.find("] roll-out ");
    if (at == absl::string_view::npos) continue;
    absl::string_view rest = line.substr(at + 11);
    const size_t colon = rest.find(": ");
    const size_t space = rest.find(" steps", colon);
    int n = -1;
    if (colon == absl::string_view::npos || space == absl::string_view::npos ||
        !absl::SimpleAtoi(rest.substr(colon + 2, space - colon - 2), &n)) {
      ADD_FAILURE() << "no step count in: " << line;
      continue;
    }
    steps[std::string(rest.substr(0, colon))] = n;
  }
  return steps;
}

// The roll-outs the store holds for `experiment` (read after the server stopped): id -> steps.
std::map<std::string, int> StoredSteps(const std::string& db, const std::string& experiment) {
  std::map<std::string, int> ids;
  RolloutStoreOptions o;
  o.path = db;
  absl::StatusOr<std::unique_ptr<RolloutStore>> store = RolloutStore::Open(o);
  if (!store.ok()) return ids;
  absl::StatusOr<std::vector<StoredExperiment>> exps = (*store)->ListExperiments();
  if (!exps.ok()) return ids;
  for (const StoredExperiment& e : *exps) {
    if (e.name != experiment) continue;
    absl::StatusOr<std::vector<std::pair<int64_t, v1::Rollout>>> rs =
        (*store)->NewestRollouts(e.experiment_id, std::numeric_limits<int64_t>::max(), 100000);
    if (!rs.ok()) return ids;
    for (const auto& [seq, r] : *rs) ids[r.id()] = r.rewards_size();
  }
  return ids;
}

// The ids the store holds for `experiment`.
std::set<std::string> StoredIds(const std::string& db, const std::string& experiment) {
  std::set<std::string> ids;
  for (const auto& [id, steps] : StoredSteps(db, experiment)) ids.insert(id);
  return ids;
}

TEST(BridgeProcessTest, LockstepBridgeDrivesTheRealLearnerThroughUpdates) {
  TempDir dir;
  const std::string config = WriteConfig(dir, SmallRobotConfig("robot-small", 6, 3, 6));
  ServerChild server(REPS_SERVER_PATH, dir.path(),
                     {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("data")),
                      absl::StrCat("--experiments=", config)},
                     "learner");
  ASSERT_TRUE(server.WaitListening()) << server.log();
  CommandResult r = RunCommand(
      Bridge(server.address(),
             {"--experiment=robot-small", "--robot=sim", "--camera=sim", "--lockstep",
              "--safety=sim-tuned", "--until_iteration=3", "--max_seconds=120",
              absl::StrCat("--buffer_dir=", dir.File("buffer")),
              absl::StrCat("--show=", dir.File("show")), "--show_every=20"}),
      dir.path(), absl::Seconds(180));
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("stopped (--until_iteration=3 reached)")) << r.out;
  EXPECT_THAT(r.out, HasSubstr("0 refused, 0 unreadable, 0 left in"));
  // Roll-outs of the learned policies were run, not only of the exploratory one. Update 2 may
  // use only roll-outs of v1 (recorded while update 1 ran), but the bridge paced to the learner
  // records update 3's after it has fetched v2, so a learned policy's line must be there.
  EXPECT_THAT(r.out, ContainsRegex("\\| policy v[2-9] \\|"));
  auto stub = Stub(server.address());
  const v1::ExperimentStatus st = StatusOf(stub.get(), "robot-small");
  EXPECT_GE(st.iteration(), 3);
  EXPECT_GE(st.policy_version(), 4);  // v1 exploratory, one more per update
  EXPECT_GE(st.rollouts_total(), 6 + 3 + 3);
  EXPECT_EQ(static_cast<int64_t>(RolloutIds(r.out).size()), st.rollouts_total()) << r.out;
  // The live view and the phase plot were written.
  for (const char* f : {"live.png", "phase.png"}) {
    EXPECT_EQ(testing_util::ReadFileOrEmpty(dir.File(absl::StrCat("show/", f))).substr(0, 4),
              "\x89PNG")
        << f;
  }
  const std::string csv = testing_util::ReadFileOrEmpty(dir.File("show/trajectories.csv"));
  EXPECT_THAT(csv, HasSubstr("rollout,step,policy_version,theta,theta_dot,u,torque,reward\n"));
  EXPECT_GE(std::count(csv.begin(), csv.end(), '\n'), 1 + 50 * 9);
  // The stored roll-outs carry the measured joint state and torque of every step (ListRollouts),
  // the same numbers the bridge wrote to trajectories.csv.
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    v1::ListRolloutsRequest req;
    req.set_experiment("robot-small");
    req.set_newest(3);
    req.set_omit_observations(true);
    v1::ListRolloutsResponse resp;
    ASSERT_TRUE(stub->ListRollouts(&ctx, req, &resp).ok());
    ASSERT_EQ(resp.rollouts_size(), 3);
    // A completed one (a roll-out cut at shutdown drops its last, unanswered step).
    int pick = 2;
    while (pick > 0 && !resp.rollouts(pick).ended_by_reset()) --pick;
    const v1::Rollout& ro = resp.rollouts(pick);
    ASSERT_TRUE(ro.ended_by_reset());
    ASSERT_EQ(ro.measurement_names_size(), 3);
    EXPECT_EQ(ro.measurement_names(0), "theta");
    EXPECT_EQ(ro.measurement_names(1), "theta_dot");
    EXPECT_EQ(ro.measurement_names(2), "torque");
    ASSERT_EQ(ro.measurements_size(), 3 * ro.rewards_size());
    const int64_t index = std::stoll(ro.id().substr(ro.id().rfind('-') + 1));
    std::vector<double> csv_theta;  // this roll-out's theta column, in step order
    for (absl::string_view line : absl::StrSplit(csv, '\n', absl::SkipEmpty())) {
      const std::vector<std::string> f = absl::StrSplit(line, ',');
      int64_t rollout = -1;
      double theta = 0;
      if (f.size() == 8 && absl::SimpleAtoi(f[0], &rollout) && rollout == index &&
          absl::SimpleAtod(f[3], &theta)) {
        csv_theta.push_back(theta);
      }
    }
    ASSERT_EQ(static_cast<int>(csv_theta.size()), ro.rewards_size()) << ro.id();
    for (int t = 0; t < ro.rewards_size(); ++t) {
      EXPECT_NEAR(ro.measurements(3 * t), csv_theta[t], 2e-6) << "step " << t;
    }
  }
  // --evaluate runs the mean policy and uploads nothing.
  CommandResult eval = RunCommand(
      Bridge(server.address(),
             {"--experiment=robot-small", "--robot=sim", "--camera=sim", "--lockstep",
              "--safety=sim-tuned", "--evaluate=2", "--max_seconds=60",
              absl::StrCat("--buffer_dir=", dir.File("buffer"))}),
      dir.path(), absl::Seconds(120));
  EXPECT_EQ(eval.exit_code, 0) << eval.out << eval.err;
  EXPECT_THAT(eval.out, HasSubstr("evaluation 2/2: "));
  EXPECT_THAT(eval.out, HasSubstr(absl::StrCat("evaluation of 'robot-small' policy v",
                                               st.policy_version(), " (mean action")));
  EXPECT_THAT(eval.out, HasSubstr("roll-outs end within 0.30 rad of upright for the last 10 steps"));
  // --eval_action=sample: the same roll-outs (same seed) with the policy's noise, so other
  // trajectories; nothing uploaded either.
  CommandResult sampled = RunCommand(
      Bridge(server.address(),
             {"--experiment=robot-small", "--robot=sim", "--camera=sim", "--lockstep",
              "--safety=sim-tuned", "--evaluate=2", "--eval_action=sample", "--max_seconds=60",
              absl::StrCat("--buffer_dir=", dir.File("buffer"))}),
      dir.path(), absl::Seconds(120));
  EXPECT_EQ(sampled.exit_code, 0) << sampled.out << sampled.err;
  EXPECT_THAT(sampled.out, HasSubstr(absl::StrCat("evaluation of 'robot-small' policy v",
                                                  st.policy_version(), " (sampled actions")));
  auto evaluation_lines = [](const std::string& out) {
    std::string lines;
    for (absl::string_view l : absl::StrSplit(out, '\n')) {
      const size_t at = l.find("evaluation 1/2: ");
      if (at != absl::string_view::npos) absl::StrAppend(&lines, l.substr(at), "\n");
    }
    return lines;
  };
  EXPECT_FALSE(evaluation_lines(eval.out).empty()) << eval.out;
  EXPECT_NE(evaluation_lines(eval.out), evaluation_lines(sampled.out));
  EXPECT_EQ(StatusOf(stub.get(), "robot-small").rollouts_total(), st.rollouts_total());
  server.process().Signal(SIGTERM);
  EXPECT_EQ(server.process().ExitCode(absl::Seconds(60)), 0);
}

TEST(BridgeProcessTest, BuffersRolloutsOnDiskWhileTheLearnerIsDownAndSendsThemWhenItIsBack) {
  TempDir dir;
  // The learner never updates (initial_rollouts is out of reach): the test is about transport.
  const std::string config = WriteConfig(dir, SmallRobotConfig("robot-buffer", 10000, 10, 30));
  const std::vector<std::string> base = {absl::StrCat("--data_dir=", dir.File("data")),
                                         absl::StrCat("--experiments=", config)};
  std::vector<std::string> args = base;
  args.push_back("--listen=127.0.0.1:0");
  auto server = std::make_unique<ServerChild>(REPS_SERVER_PATH, dir.path(), args, "first");
  ASSERT_TRUE(server->WaitListening()) << server->log();
  const std::string address = server->address();
  const std::string port = server->port();
  const std::string buffer_dir = dir.File("buffer");
  const std::string buffer = buffer_dir + "/robot-buffer";  // the experiment's own
  ChildProcess bridge(
      Bridge(address, {"--experiment=robot-buffer", "--robot=sim", "--camera=sim", "--lockstep",
                       "--safety=sim-tuned", "--hold_after_unreachable=1h", "--max_seconds=120",
                       "--progress_seconds=0.5", absl::StrCat("--buffer_dir=", buffer_dir)}),
      dir.File("bridge.out"), dir.File("bridge.err"));
  auto stub = Stub(address);
  ASSERT_TRUE(WaitUntil([&] { return StatusOf(stub.get(), "robot-buffer").rollouts_total() >= 2; }))
      << bridge.out() << bridge.err();
  server->process().Signal(SIGKILL);
  ASSERT_NE(server->process().Wait(absl::Seconds(30)), -1);
  // The bridge keeps running and keeps its roll-outs on disk.
  ASSERT_TRUE(WaitUntil([&] { return BufferedFiles(buffer) >= 4; }))
      << bridge.out() << bridge.err();
  EXPECT_TRUE(bridge.running());
  EXPECT_THAT(bridge.out(), HasSubstr("the learner is unreachable"));
  // The learner comes back on the same port with the same store.
  args = base;
  args.push_back(absl::StrCat("--listen=127.0.0.1:", port));
  server = std::make_unique<ServerChild>(REPS_SERVER_PATH, dir.path(), args, "second");
  ASSERT_TRUE(server->WaitListening()) << server->log();
  stub = Stub(address);
  ASSERT_TRUE(WaitUntil([&] { return absl::StrContains(bridge.out(), "the learner answers again"); }))
      << bridge.out();
  const int64_t buffered_then = BufferedFiles(buffer);
  ASSERT_TRUE(WaitUntil([&] {
    return StatusOf(stub.get(), "robot-buffer").rollouts_total() >= 2 + buffered_then;
  })) << bridge.out();
  bridge.Signal(SIGTERM);
  ASSERT_EQ(bridge.ExitCode(absl::Seconds(60)), 0) << bridge.out() << bridge.err();
  const std::string out = bridge.out();
  EXPECT_THAT(out, HasSubstr("0 refused, 0 unreadable, 0 left in"));
  EXPECT_EQ(BufferedFiles(buffer), 0);
  server->process().Signal(SIGTERM);
  ASSERT_EQ(server->process().ExitCode(absl::Seconds(60)), 0) << server->log();
  // Every roll-out the bridge recorded is stored exactly once under its id, and nothing else.
  const std::vector<std::string> reported = RolloutIds(out);
  const std::set<std::string> reported_set(reported.begin(), reported.end());
  EXPECT_EQ(reported_set.size(), reported.size()) << out;
  EXPECT_GE(reported.size(), 6u);
  EXPECT_EQ(StoredIds(dir.File("data/learner.db"), "robot-buffer"), reported_set) << out;
  // With as many steps as the bridge said, also the roll-out the stop cut, when the stop came
  // mid-roll-out (nearly always): it used to print one step more, the last action, whose next
  // frame never came and which is not a transition.
  EXPECT_EQ(StoredSteps(dir.File("data/learner.db"), "robot-buffer"), ReportedSteps(out)) << out;
}

// A buffered roll-out goes to the experiment it was recorded for and no other (before, the
// next bridge on the same --buffer_dir sent it to whatever --experiment it named, or had it
// refused there and deleted).
TEST(BridgeProcessTest, BufferedRolloutsGoOnlyToTheirOwnExperiment) {
  TempDir dir;
  const std::string a = WriteConfig(dir, SmallRobotConfig("robot-a", 10000, 10, 30));
  const std::string b = WriteConfig(dir, SmallRobotConfig("robot-b", 10000, 10, 30));
  std::vector<std::string> args = {absl::StrCat("--data_dir=", dir.File("data")),
                                   absl::StrCat("--experiments=", a, ",", b),
                                   "--listen=127.0.0.1:0"};
  auto server = std::make_unique<ServerChild>(REPS_SERVER_PATH, dir.path(), args, "first");
  ASSERT_TRUE(server->WaitListening()) << server->log();
  const std::string address = server->address();
  const std::string buffer = absl::StrCat("--buffer_dir=", dir.File("buffer"));
  const std::vector<std::string> common = {"--lockstep", "--safety=servo", "--pace=free",
                                           "--hold_after_unreachable=1h", buffer};
  const auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> v = common;
    v.insert(v.end(), extra.begin(), extra.end());
    return Bridge(address, v);
  };
  // robot-a records while the learner is away and stops with its roll-outs on disk (exit 3).
  ChildProcess first(with({"--experiment=robot-a", "--drain_timeout=1s"}), dir.File("a.out"),
                     dir.File("a.err"));
  auto stub = Stub(address);
  ASSERT_TRUE(WaitUntil([&] { return StatusOf(stub.get(), "robot-a").rollouts_total() >= 1; }))
      << first.out() << first.err();
  server->process().Signal(SIGKILL);
  ASSERT_NE(server->process().Wait(absl::Seconds(30)), -1);
  ASSERT_TRUE(WaitUntil([&] { return BufferedFiles(dir.File("buffer/robot-a")) >= 2; }))
      << first.out() << first.err();
  first.Signal(SIGTERM);
  ASSERT_EQ(first.ExitCode(absl::Seconds(60)), 3) << first.out() << first.err();
  const int left = BufferedFiles(dir.File("buffer/robot-a"));
  ASSERT_GE(left, 2);
  EXPECT_THAT(first.err(), HasSubstr("a bridge started with the same --buffer_dir and "
                                     "--experiment sends them"));
  // Back on the same port; robot-b's bridge sends its own roll-out only.
  args.back() = absl::StrCat("--listen=", address);
  server = std::make_unique<ServerChild>(REPS_SERVER_PATH, dir.path(), args, "second");
  ASSERT_TRUE(server->WaitListening()) << server->log();
  stub = Stub(address);
  const int64_t a_stored = StatusOf(stub.get(), "robot-a").rollouts_total();
  CommandResult other =
      RunCommand(with({"--experiment=robot-b", "--max_rollouts=1"}), dir.path(), absl::Seconds(90));
  EXPECT_EQ(other.exit_code, 0) << other.out << other.err;
  EXPECT_EQ(StatusOf(stub.get(), "robot-b").rollouts_total(), 1);
  EXPECT_EQ(StatusOf(stub.get(), "robot-a").rollouts_total(), a_stored);
  EXPECT_EQ(BufferedFiles(dir.File("buffer/robot-a")), left);
  // robot-a's next bridge sends them.
  CommandResult again =
      RunCommand(with({"--experiment=robot-a", "--max_rollouts=1"}), dir.path(), absl::Seconds(90));
  EXPECT_EQ(again.exit_code, 0) << again.out << again.err;
  EXPECT_THAT(again.out, HasSubstr(absl::StrCat("(", left, " left from before)")));
  EXPECT_THAT(again.out, HasSubstr(" 0 refused, 0 unreadable, 0 left in "));
  EXPECT_EQ(BufferedFiles(dir.File("buffer/robot-a")), 0);
  const int64_t a_now = StatusOf(stub.get(), "robot-a").rollouts_total();
  EXPECT_GT(a_now, a_stored);
  server->process().Signal(SIGTERM);
  EXPECT_EQ(server->process().ExitCode(absl::Seconds(60)), 0);
  // robot-a holds exactly what its two bridges recorded. (Counting instead, a_stored + left
  // plus at most one, assumed at most one buffered roll-out had been stored before the kill
  // without its answer; a slow upload can have a batch of several in that state.)
  std::set<std::string> recorded;
  for (const std::string& id : RolloutIds(first.out())) recorded.insert(id);
  for (const std::string& id : RolloutIds(again.out)) recorded.insert(id);
  EXPECT_EQ(StoredIds(dir.File("data/learner.db"), "robot-a"), recorded)
      << first.out() << again.out;
  EXPECT_EQ(a_now, static_cast<int64_t>(recorded.size()));
}

// Started before its learner, the bridge checks the experiment against its flags once the
// learner answers, before it fetches a policy: a misfit stops it (exit 2) with no roll-out
// recorded (before: 40-step roll-outs went into a 50-step experiment), and a fit applies the
// experiment's held exploration, which the start could not read.
TEST(BridgeProcessTest, ChecksTheExperimentWhenALateLearnerAnswers) {
  TempDir dir;
  v1::ExperimentConfig held = SmallRobotConfig("robot-late", 10000, 10, 30);
  held.set_exploration_hold_steps(5);
  const std::vector<std::string> base = {absl::StrCat("--data_dir=", dir.File("data")),
                                         absl::StrCat("--experiments=", WriteConfig(dir, held))};
  std::string port;
  {  // a free port for the learner to come up on later
    std::vector<std::string> args = base;
    args.push_back("--listen=127.0.0.1:0");
    ServerChild probe(REPS_SERVER_PATH, dir.path(), args, "probe");
    ASSERT_TRUE(probe.WaitListening()) << probe.log();
    port = probe.port();
    probe.process().Signal(SIGTERM);
    ASSERT_EQ(probe.process().ExitCode(absl::Seconds(60)), 0);
  }
  const std::string address = absl::StrCat("127.0.0.1:", port);
  const std::vector<std::string> common = {"--experiment=robot-late", "--lockstep",
                                           "--safety=servo", "--pace=free",
                                           absl::StrCat("--buffer_dir=", dir.File("buffer"))};
  std::vector<std::string> misfit = common;
  misfit.push_back("--steps_per_rollout=40");
  ChildProcess wrong(Bridge(address, misfit), dir.File("wrong.out"), dir.File("wrong.err"));
  std::vector<std::string> fit = common;
  fit.push_back("--max_rollouts=1");
  ChildProcess right(Bridge(address, fit), dir.File("right.out"), dir.File("right.err"));
  ASSERT_TRUE(WaitUntil([&] {
    return absl::StrContains(wrong.out(), "the learner does not answer yet") &&
           absl::StrContains(right.out(), "the learner does not answer yet");
  })) << wrong.out() << right.out();
  std::vector<std::string> args = base;
  args.push_back(absl::StrCat("--listen=", address));
  ServerChild server(REPS_SERVER_PATH, dir.path(), args, "late");
  ASSERT_TRUE(server.WaitListening()) << server.log();
  EXPECT_EQ(wrong.ExitCode(absl::Seconds(60)), 2) << wrong.out() << wrong.err();
  EXPECT_THAT(wrong.err(), HasSubstr("has fixed_rollout_steps 50 but --steps_per_rollout=40"));
  EXPECT_THAT(wrong.out(), HasSubstr("0 roll-outs recorded"));
  EXPECT_EQ(right.ExitCode(absl::Seconds(90)), 0) << right.out() << right.err();
  EXPECT_THAT(right.out(), HasSubstr("the learner answers: experiment 'robot-late' fits the bridge "
                                     "(exploratory draws held 5 steps)"));
  EXPECT_THAT(right.out(), HasSubstr("[robot-bridge] exploratory policy v1: each draw held 5 "
                                     "control steps"));
  auto stub = Stub(address);
  EXPECT_EQ(StatusOf(stub.get(), "robot-late").rollouts_total(), 1);
  server.process().Signal(SIGTERM);
  EXPECT_EQ(server.process().ExitCode(absl::Seconds(60)), 0);
}

TEST(BridgeProcessTest, HoldsAndSaysWhyWhileThereIsNoPolicy) {
  TempDir dir;
  // Nothing listens on port 1: no policy ever arrives.
  CommandResult r = RunCommand(
      Bridge("127.0.0.1:1", {"--robot=sim", "--camera=sim", "--lockstep", "--max_seconds=4",
                             "--progress_seconds=0.5", "--safety=sim-envelope",
                             "--max_abs_torque=2", "--intensity_scale=0.2",
                             "--sim_disturbance_std=0.05",
                             absl::StrCat("--buffer_dir=", dir.File("buffer"))}),
      dir.path(), absl::Seconds(60));
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("vision state (intensity scale 0.2 per level)"));
  EXPECT_THAT(r.out, HasSubstr("robot sim (disturbance sd 0.05 N m), camera sim"));
  // --max_abs_torque also rebuilds the envelope: it brakes with 80 % of the new limit.
  EXPECT_THAT(r.out, HasSubstr("safety sim-envelope (motor limit 2 N m, set-points -3.7 / 3.85 "
                               "rad/s, braking envelope (1.6 N m, cap 3.9 rad/s))"));
  EXPECT_THAT(r.out, HasSubstr("the learner does not answer yet"));
  EXPECT_THAT(r.out, HasSubstr("safe hold (no policy): no policy from the learner yet"));
  EXPECT_THAT(r.out, HasSubstr("holding (no policy)"));
  EXPECT_THAT(r.out, HasSubstr("stopped (--max_seconds=4 reached)"));
  EXPECT_THAT(r.out, HasSubstr("0 roll-outs recorded"));
  // An evaluation that could not run all its roll-outs gives no verdict (before: "0 of 0
  // roll-outs ... -> swing-up NO").
  r = RunCommand(Bridge("127.0.0.1:1", {"--lockstep", "--evaluate=5", "--max_seconds=2",
                                        absl::StrCat("--buffer_dir=", dir.File("buffer"))}),
                 dir.path(), absl::Seconds(60));
  EXPECT_EQ(r.exit_code, 1) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("incomplete: 0 of 5 roll-outs scored, 0 of them upright (stopped: "
                               "--max_seconds=2 reached) -> no verdict"));
  EXPECT_THAT(r.out, Not(HasSubstr("swing-up")));
  EXPECT_THAT(r.err, HasSubstr("--evaluate=5 stopped after 0 scored roll-outs"));
}

TEST(BridgeProcessTest, HelpDescribesTheFlagsAndHowARealRobotPlugsIn) {
  TempDir dir;
  CommandResult r = RunCommand({REPS_BRIDGE_PATH, "--help"}, dir.path());
  const std::string help = r.out + r.err;
  for (const char* s :
       {"--server (", "--experiment (", "--robot (", "--camera (", "--tls_ca (", "--token_file (",
        "--frames_per_step (", "--safety (", "--lockstep (", "--seed (", "--max_rollouts (",
        "--until_iteration (", "--max_seconds (", "--buffer_dir (", "--hold_after_unreachable (",
        "--show (", "--show_every (", "--progress_seconds (", "RobotInterface",
        "RegisterRobotDriver", "paper", "sim-tuned", "sim-envelope", "Exit status"}) {
    EXPECT_THAT(help, HasSubstr(s)) << help;
  }
}

struct BadFlagCase {
  std::vector<std::string> args;
  std::string message;
};

TEST(BridgeProcessTest, RejectsBadFlagsWithAMessageNamingTheFlag) {
  TempDir dir;
  const std::vector<BadFlagCase> cases = {
      {{"--robot=kuka"}, "--robot=kuka"},
      {{"--robot=kuka", "--camera=sim"}, "--camera=sim renders the simulated robot"},
      {{"--camera=0", "--lockstep"}, "--lockstep needs --robot=sim --camera=sim"},
      {{"--camera=/nonexistent/video.avi"}, "--camera=/nonexistent/video.avi"},
      {{"--safety=gentle"}, "--safety='gentle' is not valid"},
      {{"--observation=pixels"}, "--observation='pixels' is not valid"},
      {{"--frames_per_step=0"}, "--frames_per_step=0"},
      {{"--experiment=../up"}, "--experiment='../up' is not an experiment name"},
      {{"--frames_per_step=1000000"}, "--frames_per_step=1000000 is not valid; need 1..100"},
      {{"--camera_fps=1000"}, "--camera_fps=1000 is not valid with --camera=sim; need < 166.7"},
      {{"--pace=learner"}, "--pace=learner needs --lockstep"},
      {{"--show_every=0"}, "--show_every=0"},
      // inf used to overflow the drain's end on the steady clock: no drain at all.
      {{"--drain_timeout=inf"}, "--drain_timeout=inf is not valid; need 0 to 24h"},
      {{"--hold_after_unreachable=0s"}, "--hold_after_unreachable=0"},
      {{"--max_increment=-1"}, "--max_increment=-1"},
      {{"--eval_action=noisy"}, "--eval_action='noisy' is not valid; valid: mean, sample"},
      {{"--intensity_scale=0"}, "--intensity_scale=0 is not valid; need finite > 0"},
      {{"--intensity_scale=-0.5"}, "--intensity_scale=-0.5 is not valid; need finite > 0"},
      {{"--sim_disturbance_std=-0.1"}, "--sim_disturbance_std=-0.1 is not valid; need finite >= 0"},
      {{"--robot=kuka", "--camera=0", "--sim_disturbance_std=0.1"},
       "--sim_disturbance_std=0.1 is for the simulated robot; got --robot=kuka"},
  };
  for (const BadFlagCase& c : cases) {
    std::vector<std::string> argv = {REPS_BRIDGE_PATH, "--server=127.0.0.1:1",
                                     absl::StrCat("--buffer_dir=", dir.File("buffer"))};
    argv.insert(argv.end(), c.args.begin(), c.args.end());
    CommandResult r = RunCommand(argv, dir.path(), absl::Seconds(30));
    EXPECT_EQ(r.exit_code, 2) << absl::StrJoin(c.args, " ") << "\n" << r.out << r.err;
    EXPECT_THAT(r.err, HasSubstr(c.message)) << absl::StrJoin(c.args, " ");
  }
}

TEST(BridgeProcessTest, RefusesAnExperimentThatDoesNotFitTheBridge) {
  TempDir dir;
  v1::ExperimentConfig wide = SmallRobotConfig("robot-wide", 6, 3, 6);
  wide.mutable_action_bounds()->set_low(0, -2);
  wide.mutable_action_bounds()->set_high(0, 2);
  v1::ExperimentConfig held = SmallRobotConfig("robot-held", 6, 3, 6);
  held.set_exploration_hold_steps(5);
  // Roll-outs of at most 40 steps, none fixed: the bridge's 50-step roll-outs would all be
  // refused (before, they were recorded, refused and dropped from the buffer).
  v1::ExperimentConfig short_rollouts = SmallRobotConfig("robot-short", 6, 3, 6);
  short_rollouts.set_fixed_rollout_steps(0);
  short_rollouts.set_max_rollout_steps(40);
  const std::string c1 = WriteConfig(dir, SmallRobotConfig("robot-fit", 6, 3, 6));
  const std::string c2 = WriteConfig(dir, wide);
  const std::string c3 = WriteConfig(dir, held);
  const std::string c4 = WriteConfig(dir, short_rollouts);
  ServerChild server(REPS_SERVER_PATH, dir.path(),
                     {"--listen=127.0.0.1:0", absl::StrCat("--data_dir=", dir.File("data")),
                      absl::StrCat("--experiments=", c1, ",", c2, ",", c3, ",", c4)},
                     "learner");
  ASSERT_TRUE(server.WaitListening()) << server.log();
  const std::string buffer = absl::StrCat("--buffer_dir=", dir.File("buffer"));
  CommandResult joints = RunCommand(
      Bridge(server.address(), {"--experiment=robot-fit", "--observation=joints", "--lockstep",
                                buffer}),
      dir.path(), absl::Seconds(30));
  EXPECT_EQ(joints.exit_code, 2) << joints.out << joints.err;
  EXPECT_THAT(joints.err, HasSubstr("has 601-dim observations but --observation=joints gives 3"));
  CommandResult bounds = RunCommand(
      Bridge(server.address(), {"--experiment=robot-wide", "--lockstep", buffer}), dir.path(),
      absl::Seconds(30));
  EXPECT_EQ(bounds.exit_code, 2) << bounds.out << bounds.err;
  EXPECT_THAT(bounds.err, HasSubstr("outside --max_increment=1"));
  CommandResult too_long = RunCommand(
      Bridge(server.address(), {"--experiment=robot-short", "--lockstep", "--max_rollouts=2",
                                "--pace=free", "--safety=servo", buffer}),
      dir.path(), absl::Seconds(30));
  EXPECT_EQ(too_long.exit_code, 2) << too_long.out << too_long.err;
  EXPECT_THAT(too_long.err, HasSubstr("has max_rollout_steps 40 but --steps_per_rollout=50"));
  EXPECT_THAT(too_long.out, Not(HasSubstr("refused")));
  // exploration_hold_steps fits since 2026-12-24: the bridge holds the exploratory draws.
  CommandResult hold = RunCommand(
      Bridge(server.address(), {"--experiment=robot-held", "--lockstep", "--max_rollouts=2",
                                "--pace=free", "--safety=servo", buffer}),
      dir.path(), absl::Seconds(60));
  EXPECT_EQ(hold.exit_code, 0) << hold.out << hold.err;
  EXPECT_THAT(hold.out, HasSubstr("(exploratory draws held 5 steps)"));
  // ... and the loop itself got it (it logs the first held roll-out).
  EXPECT_THAT(hold.out, HasSubstr("[robot-bridge] exploratory policy v1: each draw held 5 control "
                                  "steps"));
  CommandResult missing = RunCommand(
      Bridge(server.address(), {"--experiment=nope", "--lockstep", buffer}), dir.path(),
      absl::Seconds(30));
  EXPECT_EQ(missing.exit_code, 2) << missing.out << missing.err;
  EXPECT_THAT(missing.err, HasSubstr("--experiment=nope"));
  server.process().Signal(SIGTERM);
  EXPECT_EQ(server.process().ExitCode(absl::Seconds(60)), 0);
}

}  // namespace
}  // namespace reps
