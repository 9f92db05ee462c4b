#include "robot_bridge/rollout_buffer.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/robot_bridge/test_dirs.h"

namespace reps {
namespace {

namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string FreshDir(const std::string& name) {
  return testing_util::FreshTestDir("rollout_buffer", name);
}

Rollout MakeRollout(const std::string& id, int steps = 4, int obs_dim = 3) {
  Rollout r;
  r.id = id;
  r.worker_id = "robot-1";
  r.policy_version = 7;
  r.feature_map_fingerprint = 0x0123456789abcdefULL;
  r.finished_unix_ms = 1797000000123;  // 2026-12-11 14:40:00.123 UTC
  r.ended_by_reset = steps % 2 == 0;
  r.observations.resize(steps + 1, obs_dim);
  for (int i = 0; i <= steps; ++i) {
    for (int j = 0; j < obs_dim; ++j) r.observations(i, j) = 0.1 * i - 0.01 * j + 1e-17 * i * j;
  }
  r.actions.resize(steps, 1);
  r.raw_actions.resize(steps, 1);
  r.rewards.resize(steps);
  r.clipped.resize(steps);
  for (int i = 0; i < steps; ++i) {
    r.actions(i, 0) = -0.3 * i;
    r.raw_actions(i, 0) = -0.3 * i - (i == 1 ? 0.25 : 0.0);  // step 1's draw was clipped
    r.rewards(i) = 0.5 / (i + 1);
    r.clipped[i] = i == 1;
  }
  r.measurement_names = {"theta", "theta_dot", "torque"};
  r.measurements.resize(steps, 3);
  for (int i = 0; i < steps; ++i) {
    r.measurements.row(i) << -3.0 + 0.01 * i, 0.2 * i + 1e-15, 0.7 - 0.1 * i;
  }
  return r;
}

// The FNV-1a 64 checksum of the file format, written out independently of the encoder.
uint64_t ReferenceFnv1a(const std::string& bytes) {
  uint64_t h = 14695981039346656037ULL;
  for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ULL;
  return h;
}

// An encoded file as an older (or unknown) format would have it: the checksum and the last
// `drop_tail` bytes before it removed, the format_version (bytes 8-11) set to `version`, the
// checksum recomputed.
std::string AsFormat(std::string bytes, size_t drop_tail, uint32_t version) {
  bytes.resize(bytes.size() - 8 - drop_tail);
  bytes.replace(8, 4, reinterpret_cast<const char*>(&version), 4);
  const uint64_t sum = ReferenceFnv1a(bytes);
  bytes.append(reinterpret_cast<const char*>(&sum), 8);
  return bytes;
}

void ExpectSame(const Rollout& a, const Rollout& b) {
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(a.worker_id, b.worker_id);
  EXPECT_EQ(a.policy_version, b.policy_version);
  EXPECT_EQ(a.feature_map_fingerprint, b.feature_map_fingerprint);
  EXPECT_EQ(a.finished_unix_ms, b.finished_unix_ms);
  EXPECT_EQ(a.ended_by_reset, b.ended_by_reset);
  EXPECT_EQ(a.observations, b.observations);  // bit-for-bit
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.raw_actions, b.raw_actions);
  EXPECT_EQ(a.rewards, b.rewards);
  EXPECT_EQ(a.clipped, b.clipped);
  EXPECT_EQ(a.measurement_names, b.measurement_names);
  EXPECT_EQ(a.measurements, b.measurements);
}

TEST(RolloutEncodingTest, RoundTripsBitForBit) {
  const Rollout r = MakeRollout("r-1", 50, 601);
  absl::StatusOr<Rollout> back = DecodeRollout(EncodeRollout(r));
  ASSERT_TRUE(back.ok()) << back.status();
  ExpectSame(r, *back);
}

// A file written by a bridge before measurements existed (format 1: the same layout without the
// measurement section) is still read, so an upgrade does not strand buffered roll-outs.
TEST(RolloutEncodingTest, ReadsFormatOneFilesWithoutMeasurements) {
  Rollout r = MakeRollout("old-1", 5, 3);
  r.measurement_names.clear();
  r.measurements.resize(0, 0);
  r.raw_actions.resize(0, 0);
  r.feature_map_fingerprint = 0;
  r.finished_unix_ms = 0;
  // Without the finish time (int64), the fingerprint (uint64), the empty raw-action section (2 x
  // uint64) and the empty measurement section (3 x uint64), as version 1.
  const std::string bytes = AsFormat(EncodeRollout(r), 8 + 8 + 16 + 24, 1);
  absl::StatusOr<Rollout> back = DecodeRollout(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  ExpectSame(r, *back);
  // A version this build does not know is refused by name.
  EXPECT_THAT(DecodeRollout(AsFormat(bytes, 0, 9)).status().message(),
              HasSubstr("format_version is 9; this build reads 1 to 5"));
}

// Format 2 (measurements, no raw actions) is read too: the roll-out comes back without draws
// and the learner fits its policy to the applied actions.
TEST(RolloutEncodingTest, ReadsFormatTwoFilesWithoutRawActions) {
  Rollout r = MakeRollout("old-2", 5, 3);
  r.raw_actions.resize(0, 0);
  r.feature_map_fingerprint = 0;
  r.finished_unix_ms = 0;
  // Without the finish time, the fingerprint and the empty raw-action section (4 x 8 bytes), as
  // version 2.
  absl::StatusOr<Rollout> back = DecodeRollout(AsFormat(EncodeRollout(r), 8 + 8 + 16, 2));
  ASSERT_TRUE(back.ok()) << back.status();
  ExpectSame(r, *back);
  EXPECT_EQ(back->raw_actions.size(), 0);
}

// Format 3 (raw actions, no fingerprint) is read too: the roll-out comes back with fingerprint
// 0, which the service does not check.
TEST(RolloutEncodingTest, ReadsFormatThreeFilesWithoutAFingerprint) {
  Rollout r = MakeRollout("old-3", 5, 3);
  absl::StatusOr<Rollout> back = DecodeRollout(AsFormat(EncodeRollout(r), 8 + 8, 3));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->feature_map_fingerprint, 0u);
  r.feature_map_fingerprint = 0;
  r.finished_unix_ms = 0;
  ExpectSame(r, *back);
  // A format-4 file cut short of its fingerprint is damage, not an older format.
  EXPECT_EQ(DecodeRollout(AsFormat(EncodeRollout(r), 8 + 8, 4)).status().code(),
            absl::StatusCode::kDataLoss);
}

// Format 4 (the fingerprint, no finish time) is read too: the roll-out comes back with
// finished_unix_ms 0 (unknown). A format-5 file cut short of it is damage.
TEST(RolloutEncodingTest, ReadsFormatFourFilesWithoutAFinishTime) {
  Rollout r = MakeRollout("old-4", 5, 3);
  absl::StatusOr<Rollout> back = DecodeRollout(AsFormat(EncodeRollout(r), 8, 4));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->finished_unix_ms, 0);
  EXPECT_EQ(back->feature_map_fingerprint, r.feature_map_fingerprint);
  r.finished_unix_ms = 0;
  ExpectSame(r, *back);
  EXPECT_EQ(DecodeRollout(AsFormat(EncodeRollout(r), 4, 5)).status().code(),
            absl::StatusCode::kDataLoss);
}

TEST(RolloutEncodingTest, RejectsARawActionSectionOfTheWrongShape) {
  Rollout r = MakeRollout("raw-1", 4, 3);
  r.raw_actions.resize(3, 1);  // 3 draws for 4 steps
  EXPECT_THAT(DecodeRollout(EncodeRollout(r)).status().message(),
              HasSubstr("raw_actions must be empty or 4 x 1 (steps x action dims), got 3 x 1"));
  auto buffer = RolloutBuffer::Open(FreshDir("bad_raw"));
  ASSERT_TRUE(buffer.ok());
  EXPECT_EQ((*buffer)->Put(r).code(), absl::StatusCode::kInvalidArgument);
}

// A checksum-valid file whose measurement section is not a valid table is refused as damage,
// and Put refuses such a roll-out in the first place.
TEST(RolloutEncodingTest, RejectsAnInconsistentMeasurementSection) {
  Rollout r = MakeRollout("m-1", 4, 3);
  r.measurement_names = {"theta", "theta_dot"};  // 2 names for 3 columns
  absl::StatusOr<Rollout> back = DecodeRollout(EncodeRollout(r));
  EXPECT_EQ(back.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(back.status().message(),
              HasSubstr("measurements must be 4 x 2 (steps x measurement names), got 4 x 3"));
  r = MakeRollout("m-2", 4, 3);
  r.measurements(1, 1) = std::nan("");
  EXPECT_THAT(DecodeRollout(EncodeRollout(r)).status().message(),
              HasSubstr("measurements[1][1] is nan"));
  auto buffer = RolloutBuffer::Open(FreshDir("bad_measurements"));
  ASSERT_TRUE(buffer.ok());
  EXPECT_EQ((*buffer)->Put(r).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*buffer)->size(), 0);
}

TEST(RolloutEncodingTest, RejectsDamagedBytes) {
  const std::string bytes = EncodeRollout(MakeRollout("r-1"));
  EXPECT_THAT(DecodeRollout("hello").status().message(), HasSubstr("bad magic"));
  EXPECT_THAT(DecodeRollout(bytes.substr(0, bytes.size() - 3)).status().message(),
              HasSubstr("checksum mismatch"));
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x40;
  EXPECT_EQ(DecodeRollout(flipped).status().code(), absl::StatusCode::kDataLoss);
}

TEST(RolloutBufferTest, PutIsDurableUnderTheFinalNameWithNoTemporaryLeft) {
  const std::string dir = FreshDir("put");
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok()) << buf.status();
  ASSERT_TRUE((*buf)->Put(MakeRollout("a")).ok());
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename());
  EXPECT_THAT(names, ElementsAre("0000000000000001_a.rollout"));
  EXPECT_EQ((*buf)->size(), 1);
}

TEST(RolloutBufferTest, SurvivesARestartInOrder) {
  const std::string dir = FreshDir("restart");
  {
    auto buf = RolloutBuffer::Open(dir);
    ASSERT_TRUE(buf.ok());
    for (const char* id : {"c", "a", "b"}) ASSERT_TRUE((*buf)->Put(MakeRollout(id)).ok());
  }
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  EXPECT_THAT((*buf)->Ids(), ElementsAre("c", "a", "b"));  // Put order, not name order
  absl::StatusOr<Rollout> a = (*buf)->Load("a");
  ASSERT_TRUE(a.ok()) << a.status();
  ExpectSame(*a, MakeRollout("a"));
  // New roll-outs go after the old ones.
  ASSERT_TRUE((*buf)->Put(MakeRollout("d")).ok());
  ASSERT_TRUE((*buf)->Remove("c").ok());
  auto again = RolloutBuffer::Open(dir);
  EXPECT_THAT((*again)->Ids(), ElementsAre("a", "b", "d"));
}

TEST(RolloutBufferTest, AnInterruptedPutLeavesNothingBehindAfterRestart) {
  const std::string dir = FreshDir("crash");
  {
    auto buf = RolloutBuffer::Open(dir);
    ASSERT_TRUE((*buf)->Put(MakeRollout("kept")).ok());
  }
  // What a crash between write and rename leaves: a partial temporary.
  const std::string bytes = EncodeRollout(MakeRollout("torn"));
  std::ofstream(absl::StrCat(dir, "/.tmp_0000000000000002_torn.rollout"), std::ios::binary)
      << bytes.substr(0, bytes.size() / 2);
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  EXPECT_THAT((*buf)->Ids(), ElementsAre("kept"));
  EXPECT_FALSE(fs::exists(absl::StrCat(dir, "/.tmp_0000000000000002_torn.rollout")));
}

// CountFinished counts what Open would index, and touches nothing: a temporary (another
// bridge's write in progress), a sub-directory and a stray file stay as they are.
TEST(RolloutBufferTest, CountFinishedCountsWhatOpenIndexesAndTouchesNothing) {
  const std::string dir = FreshDir("count");
  {
    auto buf = RolloutBuffer::Open(dir);
    ASSERT_TRUE((*buf)->Put(MakeRollout("a")).ok());
    ASSERT_TRUE((*buf)->Put(MakeRollout("b")).ok());
  }
  const std::string tmp = absl::StrCat(dir, "/.tmp_0000000000000003_c.rollout");
  std::ofstream(tmp) << "half";
  std::ofstream(absl::StrCat(dir, "/notes.txt")) << "not a roll-out";
  fs::create_directories(absl::StrCat(dir, "/sub"));
  EXPECT_EQ(RolloutBuffer::CountFinished(dir), 2);
  EXPECT_TRUE(fs::exists(tmp));
  EXPECT_EQ(RolloutBuffer::CountFinished(absl::StrCat(dir, "/missing")), 0);
  EXPECT_FALSE(fs::exists(absl::StrCat(dir, "/missing")));
  EXPECT_EQ((*RolloutBuffer::Open(dir))->size(), 2);
}

TEST(RolloutBufferTest, UnreadableFileIsQuarantinedNotDeleted) {
  const std::string dir = FreshDir("corrupt");
  {
    auto buf = RolloutBuffer::Open(dir);
    ASSERT_TRUE((*buf)->Put(MakeRollout("good")).ok());
    ASSERT_TRUE((*buf)->Put(MakeRollout("bad")).ok());
  }
  const std::string bad = absl::StrCat(dir, "/0000000000000002_bad.rollout");
  fs::resize_file(bad, fs::file_size(bad) - 10);
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  absl::StatusOr<Rollout> r = (*buf)->Load("bad");
  EXPECT_EQ(r.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr("moved to"));
  EXPECT_TRUE(fs::exists(absl::StrCat(dir, "/corrupt/0000000000000002_bad.rollout")));
  EXPECT_THAT((*buf)->Ids(), ElementsAre("good"));
  EXPECT_EQ((*buf)->quarantined(), 1);
}

// Two files with one order prefix are both indexed, the later name last (before, one replaced
// the other in the index: it was neither sent nor counted, and the bridge said "0 left").
TEST(RolloutBufferTest, TwoFilesWithOnePrefixAreBothKept) {
  const std::string dir = FreshDir("prefix");
  {
    auto buf = RolloutBuffer::Open(dir);
    for (const char* id : {"a", "b", "c"}) ASSERT_TRUE((*buf)->Put(MakeRollout(id)).ok());
  }
  fs::rename(absl::StrCat(dir, "/0000000000000002_b.rollout"),
             absl::StrCat(dir, "/0000000000000001_b.rollout"));
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  EXPECT_THAT((*buf)->Ids(), ElementsAre("a", "c", "b"));
  ASSERT_TRUE((*buf)->Load("b").ok());
  ASSERT_TRUE((*buf)->Put(MakeRollout("d")).ok());
  EXPECT_THAT((*buf)->Ids(), ElementsAre("a", "c", "b", "d"));
  ASSERT_TRUE((*buf)->Remove("b").ok());
  EXPECT_FALSE(fs::exists(absl::StrCat(dir, "/0000000000000001_b.rollout")));
  EXPECT_TRUE(fs::exists(absl::StrCat(dir, "/0000000000000001_a.rollout")));
  EXPECT_EQ((*RolloutBuffer::Open(dir))->size(), 3);
}

TEST(RolloutBufferTest, RejectsUnsafeAndDuplicateIds) {
  auto buf = RolloutBuffer::Open(FreshDir("ids"));
  ASSERT_TRUE(buf.ok());
  for (const char* id : {"", "../escape", "a/b", ".hidden", "sp ace"}) {
    EXPECT_EQ((*buf)->Put(MakeRollout(id)).code(), absl::StatusCode::kInvalidArgument) << id;
  }
  ASSERT_TRUE((*buf)->Put(MakeRollout("x")).ok());
  EXPECT_EQ((*buf)->Put(MakeRollout("x")).code(), absl::StatusCode::kAlreadyExists);
}

class RecordingUploader : public RolloutSender {
 public:
  absl::StatusOr<UploadOutcome> Upload(const std::vector<Rollout>& batch, absl::Time) override {
    absl::MutexLock lock(&mu_);
    if (!fail_.ok()) return fail_;
    UploadOutcome outcome;
    for (const Rollout& r : batch) {
      ids_.push_back(r.id);
      if (auto it = refuse_.find(r.id); it != refuse_.end()) outcome.refused.insert(*it);
    }
    batches_.push_back(static_cast<int>(batch.size()));
    return outcome;
  }
  void set_failure(absl::Status s) {
    absl::MutexLock lock(&mu_);
    fail_ = std::move(s);
  }
  // Answers `id` as refused for good with `reason`.
  void refuse(const std::string& id, const std::string& reason) {
    absl::MutexLock lock(&mu_);
    refuse_[id] = reason;
  }
  std::vector<std::string> ids() {
    absl::MutexLock lock(&mu_);
    return ids_;
  }
  std::vector<int> batches() {
    absl::MutexLock lock(&mu_);
    return batches_;
  }
  bool HasAtLeast(size_t n) {
    absl::MutexLock lock(&mu_);
    return ids_.size() >= n;
  }

 private:
  absl::Mutex mu_;
  absl::Status fail_;
  std::map<std::string, std::string> refuse_;
  std::vector<std::string> ids_;
  std::vector<int> batches_;
};

// The tests' scratch directories (test_dirs.h) do not outlive the program: a child makes one
// with a file inside and exits normally; afterwards the directory is gone.
TEST(TestDirsTest, AFreshTestDirIsRemovedWhenTheProgramExits) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(fds[0]);
    const std::string d = testing_util::FreshTestDir("test_dirs", "child");
    fs::create_directories(d + "/sub");
    std::ofstream(d + "/sub/file") << "kept until exit";
    const bool written = write(fds[1], d.data(), d.size()) == static_cast<ssize_t>(d.size());
    close(fds[1]);
    std::exit(written && fs::exists(d + "/sub/file") ? 0 : 1);  // runs the static destructors
  }
  close(fds[1]);
  std::string path;
  char buf[512];
  for (ssize_t n; (n = read(fds[0], buf, sizeof(buf))) > 0;) path.append(buf, n);
  close(fds[0]);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  ASSERT_THAT(path, HasSubstr("/test_dirs_child_"));
  EXPECT_FALSE(fs::exists(path)) << path;
}

TEST(UploadPumpTest, UploadsOldestFirstInBatchesAndRemovesOnlyWhatWasAcknowledged) {
  auto buf = RolloutBuffer::Open(FreshDir("pump"));
  ASSERT_TRUE(buf.ok());
  for (int i = 0; i < 5; ++i) ASSERT_TRUE((*buf)->Put(MakeRollout(absl::StrCat("r", i))).ok());
  RecordingUploader up;
  ManualClock clock;
  UploadPumpOptions o;
  o.batch_size = 2;
  auto pump = UploadPump::Create(buf->get(), &up, &clock, o);
  ASSERT_TRUE(pump.ok());

  up.set_failure(absl::UnavailableError("learner down"));
  EXPECT_EQ((*pump)->PumpOnce().status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ((*buf)->size(), 5);
  EXPECT_EQ((*pump)->stats().failed_attempts, 1);
  EXPECT_EQ((*pump)->stats().last_error, "learner down");

  up.set_failure(absl::OkStatus());
  EXPECT_EQ(*(*pump)->PumpOnce(), 2);
  EXPECT_EQ(*(*pump)->PumpOnce(), 2);
  EXPECT_EQ(*(*pump)->PumpOnce(), 1);
  EXPECT_EQ(*(*pump)->PumpOnce(), 0);
  EXPECT_THAT(up.ids(), ElementsAre("r0", "r1", "r2", "r3", "r4"));
  EXPECT_THAT(up.batches(), ElementsAre(2, 2, 1));
  EXPECT_EQ((*buf)->size(), 0);
  EXPECT_EQ((*pump)->stats().uploaded, 5);
  EXPECT_EQ((*pump)->stats().last_success, clock.Now());
}

// An unreadable buffered roll-out is told to the log and counted (before, it was moved to
// corrupt/ with only last_error set, which nothing printed, and the bridge exited 0).
TEST(UploadPumpTest, AnUnreadableRolloutIsLoggedAndCounted) {
  const std::string dir = FreshDir("pump-corrupt");
  {
    auto buf = RolloutBuffer::Open(dir);
    for (const char* id : {"good", "bad", "worse"}) ASSERT_TRUE((*buf)->Put(MakeRollout(id)).ok());
  }
  fs::resize_file(absl::StrCat(dir, "/0000000000000002_bad.rollout"), 1000);
  std::ofstream(absl::StrCat(dir, "/0000000000000003_worse.rollout"), std::ios::trunc) << "text";
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  RecordingUploader up;
  ManualClock clock;
  UploadPumpOptions o;
  std::vector<std::string> logged;
  o.log = [&logged](std::string_view line) { logged.emplace_back(line); };
  auto pump = UploadPump::Create(buf->get(), &up, &clock, o);
  ASSERT_TRUE(pump.ok());
  EXPECT_EQ(*(*pump)->PumpOnce(), 1);
  EXPECT_THAT(up.ids(), ElementsAre("good"));
  ASSERT_EQ(logged.size(), 2u);
  EXPECT_THAT(logged[0], HasSubstr("buffered roll-out 'bad'"));
  EXPECT_THAT(logged[1], HasSubstr("buffered roll-out 'worse'"));
  EXPECT_THAT(logged[1], HasSubstr("moved to " + dir + "/corrupt"));
  EXPECT_EQ((*buf)->quarantined(), 2);
  EXPECT_EQ((*pump)->stats().last_quarantine, logged[1]);
  EXPECT_EQ((*buf)->size(), 0);
}

// A roll-out the learner refuses for good leaves the upload path but not the disk: it is moved to
// refused/ with the learner's reason beside it, and counted apart from the uploaded ones. Before,
// the pump deleted it like an acknowledged one (a learner that answered a full disk with a final
// error cost the robot its data).
TEST(UploadPumpTest, ARefusedRolloutIsSetAsideWithItsReasonNotDeleted) {
  const std::string dir = FreshDir("refused");
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  for (const char* id : {"r0", "r1", "r2"}) ASSERT_TRUE((*buf)->Put(MakeRollout(id)).ok());
  RecordingUploader up;
  up.refuse("r1", "rollouts[1]: 50 steps is longer than the maximum of 40");
  ManualClock clock;
  auto pump = UploadPump::Create(buf->get(), &up, &clock, UploadPumpOptions{});
  ASSERT_TRUE(pump.ok());
  EXPECT_EQ(*(*pump)->PumpOnce(), 3);
  EXPECT_EQ((*buf)->size(), 0);
  EXPECT_EQ((*pump)->stats().uploaded, 2);
  EXPECT_EQ((*pump)->stats().refused, 1);
  EXPECT_EQ((*pump)->stats().last_refusal,
            "rollouts[1]: 50 steps is longer than the maximum of 40");
  EXPECT_EQ((*buf)->set_aside(), 1);
  const std::string kept = absl::StrCat(dir, "/refused/0000000000000002_r1.rollout");
  ASSERT_TRUE(fs::exists(kept));
  std::ifstream reason(kept + ".reason.txt");
  std::string line;
  std::getline(reason, line);
  EXPECT_EQ(line, "rollouts[1]: 50 steps is longer than the maximum of 40");
  // What is kept is the roll-out, whole, and no longer in the buffer after a restart.
  std::ifstream in(kept, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  absl::StatusOr<Rollout> back = DecodeRollout(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->id, "r1");
  auto reopened = RolloutBuffer::Open(dir);
  ASSERT_TRUE(reopened.ok());
  EXPECT_EQ((*reopened)->size(), 0);
  EXPECT_FALSE(fs::exists(absl::StrCat(dir, "/0000000000000001_r0.rollout")));
}

// A refused roll-out whose file cannot be moved (here refused/ cannot be created: a file is in
// its place; on a robot, a full or read-only disk) stays buffered, is not counted, and the attempt
// is an error, so the background loop backs off. Before, it was counted as refused and the pump
// resent it at once, without end (17 000 uploads in half a second).
TEST(UploadPumpTest, ARefusedRolloutThatCannotBeMovedStaysBufferedAndIsAnError) {
  const std::string dir = FreshDir("refused-blocked");
  auto buf = RolloutBuffer::Open(dir);
  ASSERT_TRUE(buf.ok());
  for (const char* id : {"r0", "r1"}) ASSERT_TRUE((*buf)->Put(MakeRollout(id)).ok());
  std::ofstream(absl::StrCat(dir, "/refused")) << "in the way\n";
  RecordingUploader up;
  up.refuse("r1", "refused for a test");
  ManualClock clock;
  auto pump = UploadPump::Create(buf->get(), &up, &clock, UploadPumpOptions{});
  ASSERT_TRUE(pump.ok());
  const absl::StatusOr<int> n = (*pump)->PumpOnce();
  EXPECT_EQ(n.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(n.status().message(), HasSubstr("could not drop a roll-out"));
  EXPECT_THAT((*buf)->Ids(), ElementsAre("r1"));
  EXPECT_EQ((*pump)->stats().uploaded, 1);
  EXPECT_EQ((*pump)->stats().refused, 0);
  EXPECT_EQ((*pump)->stats().failed_attempts, 1);
  // With room again it is set aside and counted once.
  fs::remove(absl::StrCat(dir, "/refused"));
  EXPECT_EQ(*(*pump)->PumpOnce(), 1);
  EXPECT_EQ((*buf)->size(), 0);
  EXPECT_EQ((*pump)->stats().refused, 1);
  EXPECT_TRUE(fs::exists(absl::StrCat(dir, "/refused/0000000000000002_r1.rollout")));
}

// A buffer in a fresh directory and a started background pump on the real clock that sends to
// `sender` (polling an empty buffer every 5 ms).
struct RunningPump {
  RunningPump(const std::string& name, RolloutSender* sender) {
    auto b = RolloutBuffer::Open(FreshDir(name));
    EXPECT_TRUE(b.ok()) << b.status();
    if (!b.ok()) return;
    buffer = *std::move(b);
    UploadPumpOptions o;
    o.idle_poll = absl::Milliseconds(5);
    auto p = UploadPump::Create(buffer.get(), sender, RealClock(), o);
    EXPECT_TRUE(p.ok()) << p.status();
    if (!p.ok()) return;
    pump = *std::move(p);
    pump->Start();
  }
  std::unique_ptr<RolloutBuffer> buffer;
  std::unique_ptr<UploadPump> pump;
};

TEST(UploadPumpTest, BackgroundThreadDrainsTheBuffer) {
  RecordingUploader up;
  RunningPump running("background", &up);
  ASSERT_TRUE(running.pump != nullptr);
  auto* buf = &running.buffer;
  auto* pump = &running.pump;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE((*buf)->Put(MakeRollout(absl::StrCat("bg", i))).ok());
    (*pump)->Notify();
  }
  // Liveness bound only (no timing is asserted): poll until the pump has caught up.
  for (int i = 0; i < 3000 && !(up.HasAtLeast(3) && (*buf)->size() == 0); ++i) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  (*pump)->Stop();
  EXPECT_THAT(up.ids(), ElementsAre("bg0", "bg1", "bg2"));
  EXPECT_EQ((*buf)->size(), 0);
}

// A sender whose Upload() waits until it is interrupted (a learner that never answers), or 60 s
// at most, so that a regression fails the test instead of hanging it. As ClientRolloutSender's,
// an interrupt counts only while the upload waits: one before is lost. With
// `prepare_until_interrupted` it first prepares (loading, queueing) until an interrupt has come
// and been lost that way, so the loss does not depend on how the threads are scheduled.
class HangingSender : public RolloutSender {
 public:
  explicit HangingSender(bool prepare_until_interrupted = false)
      : prepare_until_interrupted_(prepare_until_interrupted) {}
  absl::StatusOr<UploadOutcome> Upload(const std::vector<Rollout>&, absl::Time) override {
    absl::MutexLock lock(&mu_);
    preparing_ = true;
    if (prepare_until_interrupted_) {
      mu_.AwaitWithTimeout(absl::Condition(this, &HangingSender::InterruptedOnce),
                           absl::Seconds(60));
    }
    preparing_ = false;
    waiting_ = true;
    const bool interrupted = mu_.AwaitWithTimeout(absl::Condition(&interrupted_),
                                                  absl::Seconds(60));
    interrupted_ = false;
    waiting_ = false;
    return interrupted ? absl::UnavailableError("interrupted")
                       : absl::DeadlineExceededError("never interrupted");
  }
  void Interrupt() override {
    absl::MutexLock lock(&mu_);
    ++interrupts_;
    if (waiting_) interrupted_ = true;  // not sticky
  }
  bool busy() {
    absl::MutexLock lock(&mu_);
    return preparing_ || waiting_;
  }
  bool waiting() {
    absl::MutexLock lock(&mu_);
    return waiting_;
  }
  int interrupts() {
    absl::MutexLock lock(&mu_);
    return interrupts_;
  }

 private:
  bool InterruptedOnce() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return interrupts_ >= 1; }

  const bool prepare_until_interrupted_;
  absl::Mutex mu_;
  bool preparing_ = false;
  bool waiting_ = false;
  bool interrupted_ = false;
  int interrupts_ = 0;
};

// Stop(give_up_after) interrupts an upload still in flight then, and the roll-out stays buffered
// (before, Stop() waited for the upload's own deadline, 10 s, past the bridge's --drain_timeout).
TEST(UploadPumpTest, StopInterruptsAnUploadInFlightAtItsGiveUpTime) {
  HangingSender sender;
  RunningPump running("stop-interrupts", &sender);
  ASSERT_TRUE(running.pump != nullptr);
  ASSERT_TRUE(running.buffer->Put(MakeRollout("stuck")).ok());
  running.pump->Notify();
  for (int i = 0; i < 3000 && !sender.waiting(); ++i) absl::SleepFor(absl::Milliseconds(10));
  ASSERT_TRUE(sender.waiting());
  const absl::Time start = absl::Now();
  running.pump->Stop(absl::Milliseconds(50));
  // Far below the sender's 60 s: the interrupt ended the upload (a loose bound, not a timing).
  EXPECT_LT(absl::Now() - start, absl::Seconds(30));
  EXPECT_GE(sender.interrupts(), 1);
  EXPECT_FALSE(sender.busy());
  EXPECT_EQ(running.buffer->size(), 1);  // still on disk for the next run
  EXPECT_EQ(running.pump->stats().uploaded, 0);
  EXPECT_EQ(running.pump->stats().last_error, "interrupted");
}

// A stop whose time is up while the upload is still preparing (review find: the one interrupt
// came before the upload waited and was lost, so Stop waited the upload's own deadline).
TEST(UploadPumpTest, StopInterruptsAnUploadThatWasStillPreparing) {
  HangingSender sender(/*prepare_until_interrupted=*/true);
  RunningPump running("stop-preparing", &sender);
  ASSERT_TRUE(running.pump != nullptr);
  ASSERT_TRUE(running.buffer->Put(MakeRollout("stuck")).ok());
  running.pump->Notify();
  for (int i = 0; i < 3000 && !sender.busy(); ++i) absl::SleepFor(absl::Milliseconds(1));
  ASSERT_TRUE(sender.busy());
  const absl::Time start = absl::Now();
  running.pump->Stop(absl::ZeroDuration());
  EXPECT_LT(absl::Now() - start, absl::Seconds(30));
  EXPECT_EQ(running.pump->stats().last_error, "interrupted");  // not "never interrupted"
  EXPECT_GE(sender.interrupts(), 2);  // the first one, during the preparation, was lost
  EXPECT_EQ(running.buffer->size(), 1);
}

// Stop() of a pump whose thread is idle does not interrupt anything.
TEST(UploadPumpTest, StopOfAnIdlePumpInterruptsNothing) {
  HangingSender sender;
  RunningPump running("stop-idle", &sender);
  ASSERT_TRUE(running.pump != nullptr);
  running.pump->Stop(absl::Seconds(30));
  EXPECT_EQ(sender.interrupts(), 0);
}

}  // namespace
}  // namespace reps
