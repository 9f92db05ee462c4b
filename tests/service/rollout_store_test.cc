#include "server/service/rollout_store.h"

#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using testing_util::ExploratoryPolicyProto;
using testing_util::MakeRolloutProto;
using testing_util::SmallConfig;
using testing_util::TempDir;

std::unique_ptr<RolloutStore> OpenStore(const std::string& path) {
  absl::StatusOr<std::unique_ptr<RolloutStore>> s = RolloutStore::Open({path});
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *std::move(s) : nullptr;
}

std::vector<const v1::Rollout*> Ptrs(const std::vector<v1::Rollout>& v) {
  std::vector<const v1::Rollout*> out;
  for (const v1::Rollout& r : v) out.push_back(&r);
  return out;
}

v1::IterationMetrics Iteration(int64_t iteration, int64_t version) {
  v1::IterationMetrics m;
  m.set_iteration(iteration);
  m.set_policy_version(version);
  m.set_feasible(version > 0);
  m.set_eta(1.5);
  m.set_kl(0.49);
  m.set_window_last_seq(iteration * 10);
  return m;
}

TEST(RolloutStoreTest, CreatesSchemaInWalModeWithVersion) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  ASSERT_NE(store, nullptr);
  store->Close();
  // The file is a plain SQLite database a person can query.
  const std::string cmd = absl::StrCat("sqlite3 '", dir.File("learner.db"),
                                       "' 'PRAGMA journal_mode; PRAGMA user_version; SELECT name "
                                       "FROM sqlite_master WHERE type IN (\"table\",\"view\") "
                                       "ORDER BY name;'");
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[256];
  while (fgets(buf, sizeof buf, p) != nullptr) out += buf;
  ASSERT_EQ(pclose(p), 0) << out;
  EXPECT_EQ(out,
            "wal\n1\nexperiments\niterations\nlearning_curve\npolicies\npolicies_view\nrollouts\n"
            "rollouts_view\nsqlite_sequence\n");
}

TEST(RolloutStoreTest, RefusesUnknownSchemaVersion) {
  TempDir dir;
  const std::string path = dir.File("learner.db");
  ASSERT_EQ(std::system(absl::StrCat("sqlite3 '", path, "' 'PRAGMA user_version = 7;'").c_str()), 0);
  absl::StatusOr<std::unique_ptr<RolloutStore>> s = RolloutStore::Open({path});
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.status().message()), ::testing::HasSubstr("schema version 7"));
}

// A file SQLite cannot use is named in the error (before: "sqlite exec: file is not a
// database", INTERNAL, with no path), as a read-only one is.
TEST(RolloutStoreTest, AFileThatIsNoStoreIsNamed) {
  TempDir dir;
  const std::string path = dir.File("learner.db");
  std::ofstream(path) << std::string(4096, 'x');
  absl::StatusOr<std::unique_ptr<RolloutStore>> s = RolloutStore::Open({path});
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.status().message()),
              ::testing::HasSubstr(absl::StrCat("store '", path, "': ")));
}

TEST(RolloutStoreTest, DuplicateIdsAreNotStoredTwice) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  ASSERT_TRUE(e.ok()) << e.status();
  std::vector<v1::Rollout> batch = {MakeRolloutProto("r1", 3), MakeRolloutProto("r2", 4)};
  auto first = store->InsertRollouts(e->experiment_id, Ptrs(batch), 10);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->inserted, 2);
  EXPECT_EQ(first->seqs, (std::vector<int64_t>{1, 2}));
  // Same ids again plus one new: only the new one is stored; the stored content is unchanged.
  batch[0].set_worker_id("someone-else");
  batch.push_back(MakeRolloutProto("r3", 5));
  auto second = store->InsertRollouts(e->experiment_id, Ptrs(batch), 11);
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->inserted, 1);
  EXPECT_EQ(second->seqs, (std::vector<int64_t>{0, 0, 3}));
  EXPECT_EQ(second->duplicate_ids, (std::vector<std::string>{"r1", "r2"}));
  EXPECT_EQ(second->total_rollouts, 3);
  EXPECT_EQ(*store->CountRollouts(e->experiment_id), 3);
  auto r1 = store->FindRollout(e->experiment_id, "r1");
  ASSERT_TRUE(r1.ok() && r1->has_value());
  EXPECT_EQ((*r1)->worker_id, "w0");
}

// Another connection holding the write lock (a person's `sqlite3 learner.db` in a transaction)
// makes an insert wait busy_timeout and then answer UNAVAILABLE, which clients retry. Before,
// BEGIN IMMEDIATE's failure was INTERNAL, a final refusal.
TEST(RolloutStoreTest, ALockedDatabaseIsUnavailableAndStoresNothing) {
  TempDir dir;
  RolloutStoreOptions options{dir.File("learner.db")};
  options.busy_timeout = absl::Milliseconds(100);
  absl::StatusOr<std::unique_ptr<RolloutStore>> store = RolloutStore::Open(options);
  ASSERT_TRUE(store.ok()) << store.status();
  auto e = (*store)->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  ASSERT_TRUE(e.ok()) << e.status();
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(dir.File("learner.db").c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  std::vector<v1::Rollout> batch = {MakeRolloutProto("r1", 3), MakeRolloutProto("r2", 4)};
  auto locked = (*store)->InsertRollouts(e->experiment_id, Ptrs(batch), 10);
  EXPECT_EQ(locked.status().code(), absl::StatusCode::kUnavailable) << locked.status();
  ASSERT_EQ(sqlite3_exec(other, "ROLLBACK", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(other);
  EXPECT_EQ(*(*store)->CountRollouts(e->experiment_id), 0);
  auto later = (*store)->InsertRollouts(e->experiment_id, Ptrs(batch), 11);
  ASSERT_TRUE(later.ok()) << later.status();
  EXPECT_EQ(later->inserted, 2);
}

// A full database (max_pages here, a full disk in the field) answers RESOURCE_EXHAUSTED, not
// INTERNAL, and rolls the whole batch back.
TEST(RolloutStoreTest, AFullDatabaseIsResourceExhaustedAndStoresNothingOfTheBatch) {
  TempDir dir;
  int64_t experiment_id = 0;
  {
    auto store = OpenStore(dir.File("learner.db"));
    auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
    ASSERT_TRUE(e.ok()) << e.status();
    experiment_id = e->experiment_id;
  }
  RolloutStoreOptions options{dir.File("learner.db")};
  options.max_pages = 1;  // no room beyond what the file has now
  absl::StatusOr<std::unique_ptr<RolloutStore>> store = RolloutStore::Open(options);
  ASSERT_TRUE(store.ok()) << store.status();
  std::vector<v1::Rollout> batch;
  for (int i = 0; i < 100; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("r", i), 100));
  auto full = (*store)->InsertRollouts(experiment_id, Ptrs(batch), 10);
  EXPECT_EQ(full.status().code(), absl::StatusCode::kResourceExhausted) << full.status();
  EXPECT_EQ(*(*store)->CountRollouts(experiment_id), 0);
}

TEST(RolloutStoreTest, SameIdInAnotherExperimentIsIndependent) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto a = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  auto b = store->CreateExperiment(SmallConfig("b"), ExploratoryPolicyProto("b", 2, 1.0), 5);
  ASSERT_TRUE(a.ok() && b.ok());
  std::vector<v1::Rollout> batch = {MakeRolloutProto("r1", 3)};
  EXPECT_EQ(store->InsertRollouts(a->experiment_id, Ptrs(batch), 1)->inserted, 1);
  EXPECT_EQ(store->InsertRollouts(b->experiment_id, Ptrs(batch), 1)->inserted, 1);
  EXPECT_EQ(store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5)
                .status()
                .code(),
            absl::StatusCode::kAlreadyExists);
}

TEST(RolloutStoreTest, NewestRolloutsIsBoundedAndOldestFirst) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  std::vector<v1::Rollout> batch;
  for (int i = 1; i <= 12; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("r", i), i));
  ASSERT_TRUE(store->InsertRollouts(e->experiment_id, Ptrs(batch), 1).ok());
  auto window = store->NewestRollouts(e->experiment_id, /*max_seq=*/10, /*limit=*/4);
  ASSERT_TRUE(window.ok()) << window.status();
  ASSERT_EQ(window->size(), 4u);
  EXPECT_EQ((*window)[0].first, 7);
  EXPECT_EQ((*window)[3].first, 10);
  EXPECT_EQ((*window)[3].second.id(), "r10");
  EXPECT_EQ((*window)[3].second.rewards_size(), 10);
}

TEST(RolloutStoreTest, PruningKeepsIdsButDropsOldData) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  std::vector<v1::Rollout> batch;
  for (int i = 1; i <= 10; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("r", i), 2));
  ASSERT_TRUE(store->InsertRollouts(e->experiment_id, Ptrs(batch), 1, /*keep_data=*/4).ok());
  auto window = store->NewestRollouts(e->experiment_id, 100, 100);
  ASSERT_EQ(window->size(), 4u);
  EXPECT_EQ(window->front().second.id(), "r7");
  // A pruned id is still a duplicate.
  std::vector<v1::Rollout> again = {MakeRolloutProto("r1", 2)};
  EXPECT_EQ(store->InsertRollouts(e->experiment_id, Ptrs(again), 2, 4)->inserted, 0);
}

// The prune scans only the roll-outs that newly fell out of the kept ones (it rescanned every
// older row before, BM_InsertKeepingData). Whatever the batch sizes, the interleaving of two
// experiments, inserts without keep_data, duplicates-only batches or a reopen in between,
// exactly the newest keep_data roll-outs keep their data.
TEST(RolloutStoreTest, IncrementalPruningKeepsExactlyTheNewest) {
  TempDir dir;
  const std::string path = dir.File("learner.db");
  int64_t ids[2] = {0, 0};
  int64_t stored[2] = {0, 0};
  int next = 0;
  auto insert = [&](RolloutStore* store, int e, int count, int keep) {
    std::vector<v1::Rollout> batch;
    for (int i = 0; i < count; ++i) batch.push_back(MakeRolloutProto(absl::StrCat("r", next++), 2));
    auto r = store->InsertRollouts(ids[e], Ptrs(batch), 1, keep);
    ASSERT_TRUE(r.ok()) << r.status();
    stored[e] += count;
  };
  auto expect_kept = [&](RolloutStore* store, int e, int64_t kept) {
    auto with_data = store->NewestRollouts(ids[e], 1 << 30, 1 << 20);
    ASSERT_TRUE(with_data.ok()) << with_data.status();
    ASSERT_EQ(static_cast<int64_t>(with_data->size()), std::min(kept, stored[e])) << e;
    if (!with_data->empty()) {
      EXPECT_EQ(with_data->back().first, stored[e]) << e;
      EXPECT_EQ(with_data->front().first, stored[e] - std::min(kept, stored[e]) + 1) << e;
    }
  };
  {
    auto store = OpenStore(path);
    for (int e = 0; e < 2; ++e) {
      auto x = store->CreateExperiment(SmallConfig(absl::StrCat("e", e)),
                                       ExploratoryPolicyProto(absl::StrCat("e", e), 2, 1.0), 5);
      ASSERT_TRUE(x.ok()) << x.status();
      ids[e] = x->experiment_id;
    }
    insert(store.get(), 0, 7, 0);  // no pruning yet: all 7 keep their data
    expect_kept(store.get(), 0, 1000);
    const int sizes[] = {1, 3, 1, 9, 2, 1, 1, 5};
    for (int k = 0; k < 8; ++k) {
      insert(store.get(), k % 2, sizes[k], 4);
      expect_kept(store.get(), k % 2, 4);
    }
    // A batch of duplicates only stores nothing and prunes nothing.
    std::vector<v1::Rollout> again = {MakeRolloutProto("r0", 2)};
    EXPECT_EQ(store->InsertRollouts(ids[0], Ptrs(again), 2, 4)->inserted, 0);
    expect_kept(store.get(), 0, 4);
    insert(store.get(), 1, 6, 0);  // keep_data 0: no prune, so 4 + 6 with data
    expect_kept(store.get(), 1, 10);
  }
  auto store = OpenStore(path);  // a fresh process: the first prune per experiment scans all
  insert(store.get(), 1, 1, 3);
  expect_kept(store.get(), 1, 3);
  insert(store.get(), 0, 2, 3);
  expect_kept(store.get(), 0, 3);
  insert(store.get(), 0, 1, 3);
  expect_kept(store.get(), 0, 3);
}

TEST(RolloutStoreTest, IterationsAndPoliciesPersistAcrossReopen) {
  TempDir dir;
  const std::string path = dir.File("learner.db");
  int64_t id = 0;
  {
    auto store = OpenStore(path);
    auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
    id = e->experiment_id;
    std::vector<v1::Rollout> batch;
    for (int i = 1; i <= 6; ++i) {
      batch.push_back(MakeRolloutProto(absl::StrCat("r", i), 2, 2, 1, 1, i % 2 ? "odd" : "even"));
    }
    ASSERT_TRUE(store->InsertRollouts(id, Ptrs(batch), 1).ok());
    v1::Policy p2 = ExploratoryPolicyProto("a", 2, 0.5, 2);
    p2.set_iteration(1);
    ASSERT_TRUE(store->RecordIteration(id, Iteration(1, 2), &p2).ok());
    ASSERT_TRUE(store->RecordIteration(id, Iteration(2, 0), nullptr).ok());  // infeasible
    // The same iteration twice is refused and changes nothing.
    EXPECT_EQ(store->RecordIteration(id, Iteration(2, 0), nullptr).code(),
              absl::StatusCode::kAlreadyExists);
    // A failed update as rows were written before IterationMetrics.update_failed: the message
    // alone says it; and one written today. An infeasible dual's remark that merely mentions a
    // failure is not one.
    v1::IterationMetrics old_failed = Iteration(3, 0);
    old_failed.set_message("update failed: INTERNAL: the learner broke");
    ASSERT_TRUE(store->RecordIteration(id, old_failed, nullptr).ok());
    v1::IterationMetrics new_failed = Iteration(4, 0);
    new_failed.set_update_failed(true);
    new_failed.set_message("INTERNAL: again");  // no prefix: only the stored field can say it
    ASSERT_TRUE(store->RecordIteration(id, new_failed, nullptr).ok());
    v1::IterationMetrics remark = Iteration(5, 0);
    remark.set_message("no eta meets the KL bound; update failed: to publish");
    ASSERT_TRUE(store->RecordIteration(id, remark, nullptr).ok());
  }
  auto store = OpenStore(path);
  auto experiments = store->ListExperiments();
  ASSERT_TRUE(experiments.ok());
  ASSERT_EQ(experiments->size(), 1u);
  EXPECT_EQ((*experiments)[0].config.name(), "a");
  auto st = store->LoadState(id, 4, 10);
  ASSERT_TRUE(st.ok()) << st.status();
  EXPECT_EQ(st->total_rollouts, 6);
  ASSERT_TRUE(st->latest_policy.has_value());
  EXPECT_EQ(st->latest_policy->version(), 2);
  EXPECT_EQ(st->policy_fingerprints.size(), 2u);
  ASSERT_EQ(st->iterations.size(), 5u);
  EXPECT_FALSE(st->iterations[1].feasible());
  EXPECT_FALSE(st->iterations[0].update_failed());
  EXPECT_FALSE(st->iterations[1].update_failed());  // infeasible, not failed
  EXPECT_TRUE(st->iterations[2].update_failed());   // the old row, read from its message
  EXPECT_TRUE(st->iterations[3].update_failed());
  EXPECT_FALSE(st->iterations[4].update_failed());
  ASSERT_EQ(st->window.size(), 4u);
  EXPECT_EQ(st->window.front().seq, 3);
  ASSERT_EQ(st->workers.size(), 2u);
  EXPECT_EQ(st->workers[0].worker_id, "even");  // newest first
  EXPECT_EQ(st->workers[0].rollouts, 3);
}

TEST(RolloutStoreTest, DeleteRemovesEverythingAndIdIsNotReused) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  std::vector<v1::Rollout> batch = {MakeRolloutProto("r1", 3)};
  ASSERT_TRUE(store->InsertRollouts(e->experiment_id, Ptrs(batch), 1).ok());
  ASSERT_TRUE(store->DeleteExperiment(e->experiment_id).ok());
  EXPECT_EQ(store->DeleteExperiment(e->experiment_id).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->InsertRollouts(e->experiment_id, Ptrs(batch), 1).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(store->RecordIteration(e->experiment_id, Iteration(1, 0), nullptr).code(),
            absl::StatusCode::kNotFound);
  auto again = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 6);
  ASSERT_TRUE(again.ok());
  EXPECT_GT(again->experiment_id, e->experiment_id);
  EXPECT_EQ(*store->CountRollouts(again->experiment_id), 0);
}

TEST(RolloutStoreTest, CallsAfterCloseFailCleanly) {
  TempDir dir;
  auto store = OpenStore(dir.File("learner.db"));
  auto e = store->CreateExperiment(SmallConfig("a"), ExploratoryPolicyProto("a", 2, 1.0), 5);
  store->Close();
  std::vector<v1::Rollout> batch = {MakeRolloutProto("r1", 3)};
  EXPECT_EQ(store->InsertRollouts(e->experiment_id, Ptrs(batch), 1).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(store->CountRollouts(e->experiment_id).status().code(),
            absl::StatusCode::kFailedPrecondition);
  store->Close();  // idempotent
}

// The crash test: a child process ingests batches (and records an iteration with a new policy
// every few batches), reporting each acknowledgement on a pipe only after the call returned OK.
// The parent kills it with SIGKILL at an arbitrary moment, three times over on the same file,
// and checks after each restart that every acknowledged roll-out is there exactly once and the
// latest policy version / iteration count are the acknowledged ones (or one newer, when the
// child died between a commit and its report).
[[noreturn]] void IngestForever(const std::string& path, int write_fd) {
  absl::StatusOr<std::unique_ptr<RolloutStore>> opened = RolloutStore::Open({path});
  if (!opened.ok()) _exit(2);
  RolloutStore& store = **opened;
  auto list = store.ListExperiments();
  if (!list.ok()) _exit(3);
  int64_t id = 0;
  if (list->empty()) {
    auto e = store.CreateExperiment(SmallConfig("crash", 4, 2, 4),
                                    ExploratoryPolicyProto("crash", 8, 1.0), 1);
    if (!e.ok()) _exit(4);
    id = e->experiment_id;
  } else {
    id = (*list)[0].experiment_id;
  }
  auto state = store.LoadState(id, 1, 1);
  if (!state.ok()) _exit(5);
  int64_t batch = state->total_rollouts / 5;
  int64_t iteration = static_cast<int64_t>(state->iterations.size());
  int64_t version = state->latest_policy->version();
  auto report = [write_fd](const std::string& line) {
    if (write(write_fd, line.data(), line.size()) != static_cast<ssize_t>(line.size())) _exit(6);
  };
  while (true) {
    std::vector<v1::Rollout> rollouts;
    for (int k = 0; k < 5; ++k) {
      rollouts.push_back(MakeRolloutProto(absl::StrCat("b", batch, "-", k), 20, 8, 1, version));
    }
    // Every third batch also repeats one roll-out of the previous batch (a client retry).
    if (batch > 0 && batch % 3 == 0) rollouts.push_back(MakeRolloutProto(absl::StrCat("b", batch - 1, "-0"), 20, 8));
    auto r = store.InsertRollouts(id, Ptrs(rollouts), batch);
    if (!r.ok()) _exit(7);
    report(absl::StrCat("R ", batch, "\n"));
    ++batch;
    if (batch % 4 == 0) {
      ++iteration;
      v1::Policy p = ExploratoryPolicyProto("crash", 8, 1.0, version + 1);
      p.set_iteration(iteration);
      if (!store.RecordIteration(id, Iteration(iteration, version + 1), &p).ok()) _exit(8);
      ++version;
      report(absl::StrCat("P ", iteration, " ", version, "\n"));
    }
  }
}

TEST(RolloutStoreTest, KillNineDuringIngestionLosesNoAcknowledgedRollout) {
  TempDir dir;
  const std::string path = dir.File("learner.db");
  std::set<int64_t> acked_batches;
  int64_t acked_iteration = 0;
  int64_t acked_version = 1;
  for (int round = 0; round < 3; ++round) {
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      close(fds[0]);
      IngestForever(path, fds[1]);
    }
    close(fds[1]);
    FILE* in = fdopen(fds[0], "r");
    ASSERT_NE(in, nullptr);
    const int kill_after = 5 + 9 * round;
    int seen = 0;
    char line[128];
    auto parse = [&](const char* l) {
      long long a = 0, b = 0;
      if (std::sscanf(l, "R %lld", &a) == 1) acked_batches.insert(a);
      if (std::sscanf(l, "P %lld %lld", &a, &b) == 2) {
        acked_iteration = a;
        acked_version = b;
      }
    };
    while (seen < kill_after && fgets(line, sizeof line, in) != nullptr) {
      parse(line);
      ++seen;
    }
    ASSERT_EQ(kill(child, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
    while (fgets(line, sizeof line, in) != nullptr) parse(line);  // reports written before death
    fclose(in);

    auto store = OpenStore(path);
    ASSERT_NE(store, nullptr);
    auto list = store->ListExperiments();
    ASSERT_TRUE(list.ok() && list->size() == 1u);
    const int64_t id = (*list)[0].experiment_id;
    for (int64_t b : acked_batches) {
      for (int k = 0; k < 5; ++k) {
        auto found = store->FindRollout(id, absl::StrCat("b", b, "-", k));
        ASSERT_TRUE(found.ok());
        EXPECT_TRUE(found->has_value()) << "acknowledged roll-out b" << b << "-" << k << " lost";
      }
    }
    auto st = store->LoadState(id, 1, 1);
    ASSERT_TRUE(st.ok());
    // Stored roll-outs are whole batches of 5 (a batch is one transaction), never duplicated.
    EXPECT_EQ(st->total_rollouts % 5, 0);
    EXPECT_EQ(*store->CountRollouts(id), st->total_rollouts);
    const int64_t max_acked = acked_batches.empty() ? -1 : *acked_batches.rbegin();
    EXPECT_GE(st->total_rollouts / 5, max_acked + 1);
    EXPECT_LE(st->total_rollouts / 5, max_acked + 2);
    const int64_t version = st->latest_policy->version();
    const int64_t iterations = static_cast<int64_t>(st->iterations.size());
    EXPECT_TRUE(version == acked_version || version == acked_version + 1) << version;
    EXPECT_EQ(iterations + 1, version);  // iteration n published version n + 1, atomically
    // What the next round starts from is what the store says.
    acked_version = version;
    acked_iteration = iterations;
    for (int64_t b = 0; b < st->total_rollouts / 5; ++b) acked_batches.insert(b);
    store->Close();
  }
  EXPECT_GE(acked_batches.size(), 20u);
  EXPECT_GE(acked_iteration, 3);
}

}  // namespace
}  // namespace reps
