#include "server/service/rollout_store.h"

#include <sqlite3.h>

#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <cstdlib>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/runtime/status_macros.h"
#include "google/protobuf/text_format.h"

namespace reps {
namespace {

// The schema, version 1. Names are chosen for people reading with the sqlite3 shell.
constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE experiments (
  experiment_id   INTEGER PRIMARY KEY AUTOINCREMENT,  -- never reused after a delete
  name            TEXT NOT NULL UNIQUE,
  created_unix_ms INTEGER NOT NULL,
  config_text     TEXT NOT NULL,   -- the config in text format, for people
  config          BLOB NOT NULL    -- serialized reps.v1.ExperimentConfig (authoritative)
);
CREATE TABLE rollouts (
  experiment_id    INTEGER NOT NULL REFERENCES experiments(experiment_id) ON DELETE CASCADE,
  seq              INTEGER NOT NULL,  -- arrival number within the experiment: 1, 2, ...
  rollout_id       TEXT NOT NULL,     -- the client-chosen id
  worker_id        TEXT NOT NULL,
  policy_version   INTEGER NOT NULL,  -- version of the policy that produced it
  steps            INTEGER NOT NULL,
  total_reward     REAL NOT NULL,     -- sum of the rewards
  ended_by_reset   INTEGER NOT NULL,
  clipped_steps    INTEGER NOT NULL,  -- steps with a clipped action
  received_unix_ms INTEGER NOT NULL,
  data             BLOB,              -- serialized reps.v1.Rollout; NULL once pruned
  PRIMARY KEY (experiment_id, seq),
  UNIQUE (experiment_id, rollout_id)
);
CREATE TABLE policies (
  experiment_id   INTEGER NOT NULL REFERENCES experiments(experiment_id) ON DELETE CASCADE,
  version         INTEGER NOT NULL,
  iteration       INTEGER NOT NULL,  -- the update that produced it (0: exploratory)
  fingerprint     TEXT NOT NULL,     -- feature-map fingerprint, 16 hex digits
  num_features    INTEGER NOT NULL,
  noise_variance  REAL NOT NULL,
  exploratory     INTEGER NOT NULL,
  created_unix_ms INTEGER NOT NULL,
  data            BLOB NOT NULL,     -- serialized reps.v1.Policy (without feature matrices)
  PRIMARY KEY (experiment_id, version)
);
CREATE TABLE iterations (
  experiment_id    INTEGER NOT NULL REFERENCES experiments(experiment_id) ON DELETE CASCADE,
  iteration        INTEGER NOT NULL,
  policy_version   INTEGER,          -- NULL: the update published no policy (see message)
  feasible         INTEGER NOT NULL,
  message          TEXT NOT NULL,
  num_rollouts     INTEGER NOT NULL,
  num_transitions  INTEGER NOT NULL,
  window_first_seq INTEGER NOT NULL,
  window_last_seq  INTEGER NOT NULL,
  eta              REAL NOT NULL,
  kl               REAL NOT NULL,
  ess              REAL NOT NULL,
  dual_iterations  INTEGER NOT NULL,
  dual_dimension   INTEGER NOT NULL,
  mean_reward      REAL NOT NULL,    -- per step over the window
  mean_reward_new  REAL NOT NULL,    -- per step over the roll-outs new since the last update
  mean_return_new  REAL NOT NULL,    -- per roll-out over those
  seconds_hyperparameters REAL NOT NULL,
  seconds_embedding REAL NOT NULL,
  seconds_dual     REAL NOT NULL,
  seconds_policy   REAL NOT NULL,
  seconds_learner  REAL NOT NULL,
  seconds_service  REAL NOT NULL,
  finished_unix_ms INTEGER NOT NULL,
  metrics          BLOB NOT NULL,    -- serialized reps.v1.IterationMetrics (incl. hyper-parameters)
  PRIMARY KEY (experiment_id, iteration)
);
CREATE VIEW rollouts_view AS
  SELECT e.name AS experiment, r.seq, r.rollout_id, r.worker_id, r.policy_version, r.steps,
         r.total_reward, r.ended_by_reset, r.clipped_steps,
         strftime('%Y-%m-%d %H:%M:%f', r.received_unix_ms / 1000.0, 'unixepoch') AS received_utc,
         r.data IS NOT NULL AS has_data
  FROM rollouts r JOIN experiments e USING (experiment_id);
CREATE VIEW policies_view AS
  SELECT e.name AS experiment, p.version, p.iteration, p.fingerprint, p.num_features,
         p.noise_variance, p.exploratory,
         strftime('%Y-%m-%d %H:%M:%f', p.created_unix_ms / 1000.0, 'unixepoch') AS created_utc
  FROM policies p JOIN experiments e USING (experiment_id);
CREATE VIEW learning_curve AS
  SELECT e.name AS experiment, i.iteration, i.policy_version, i.feasible, i.mean_reward_new,
         i.mean_return_new, i.mean_reward, i.eta, i.kl, i.ess, i.num_rollouts,
         i.num_transitions, i.seconds_learner, i.message
  FROM iterations i JOIN experiments e USING (experiment_id);
)sql";

std::string Hex64(uint64_t v) { return absl::StrFormat("%016x", v); }

uint64_t ParseHex64(const char* s) { return s == nullptr ? 0 : std::strtoull(s, nullptr, 16); }

// A locked database (another writer, a person's `sqlite3 learner.db` session) is worth a retry:
// UNAVAILABLE; a full disk or database RESOURCE_EXHAUSTED; anything else INTERNAL.
absl::StatusCode SqliteCode(int rc) {
  switch (rc & 0xff) {  // the primary code of an extended one
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::StatusCode::kUnavailable;
    case SQLITE_FULL:
      return absl::StatusCode::kResourceExhausted;
    default:
      return absl::StatusCode::kInternal;
  }
}

absl::Status SqliteError(sqlite3* db, int rc, const char* what) {
  const std::string msg = absl::StrCat("sqlite ", what, ": ",
                                       db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc),
                                       " (code ", rc, ")");
  return absl::Status(SqliteCode(rc), msg);
}

// The same codes as SqliteError (before, every failure here was INTERNAL, so a BEGIN IMMEDIATE
// that found the database locked, or a COMMIT on a full disk, read as a final error).
absl::Status Exec(sqlite3* db, const char* sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db, sql, nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    std::string msg = absl::StrCat("sqlite exec: ", err != nullptr ? err : sqlite3_errstr(rc),
                                   " (code ", rc, ")");
    sqlite3_free(err);
    return absl::Status(SqliteCode(rc), msg);
  }
  return absl::OkStatus();
}

// A prepared statement; finalised on destruction. Bind indices are 1-based.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    rc_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr);
  }
  ~Stmt() { sqlite3_finalize(stmt_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  absl::Status status() const {
    return rc_ == SQLITE_OK ? absl::OkStatus() : SqliteError(db_, rc_, "prepare");
  }
  Stmt& Int(int i, int64_t v) {
    Check(sqlite3_bind_int64(stmt_, i, v));
    return *this;
  }
  Stmt& Real(int i, double v) {
    Check(sqlite3_bind_double(stmt_, i, v));
    return *this;
  }
  Stmt& Text(int i, const std::string& v) {
    Check(sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& Blob(int i, const std::string& v) {
    Check(sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& Null(int i) {
    Check(sqlite3_bind_null(stmt_, i));
    return *this;
  }
  // Next row: true with a row, false when done; errors as a Status.
  absl::StatusOr<bool> Step() {
    if (rc_ != SQLITE_OK) return SqliteError(db_, rc_, "bind/prepare");
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    return SqliteError(db_, rc, "step");
  }
  absl::Status Run() {
    ASSIGN_OR_RETURN(bool row, Step());
    (void)row;
    return absl::OkStatus();
  }
  void Reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
  int64_t ColInt(int c) const { return sqlite3_column_int64(stmt_, c); }
  double ColReal(int c) const { return sqlite3_column_double(stmt_, c); }
  bool ColNull(int c) const { return sqlite3_column_type(stmt_, c) == SQLITE_NULL; }
  std::string ColText(int c) const {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, c));
    return p == nullptr ? std::string() : std::string(p, sqlite3_column_bytes(stmt_, c));
  }
  // Parses a blob column into a message without an intermediate copy.
  bool ColProto(int c, google::protobuf::MessageLite* msg) const {
    const void* p = sqlite3_column_blob(stmt_, c);
    const int n = sqlite3_column_bytes(stmt_, c);
    return msg->ParseFromArray(p, n);
  }

 private:
  void Check(int rc) {
    if (rc != SQLITE_OK && rc_ == SQLITE_OK) rc_ = rc;
  }
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  int rc_ = SQLITE_OK;
};

// BEGIN IMMEDIATE ... COMMIT; rolls back unless Commit() succeeded.
class Transaction {
 public:
  explicit Transaction(sqlite3* db) : db_(db) {}
  ~Transaction() {
    if (begun_ && !committed_) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  absl::Status Begin() {
    RETURN_IF_ERROR(Exec(db_, "BEGIN IMMEDIATE"));
    begun_ = true;
    return absl::OkStatus();
  }
  absl::Status Commit() {
    RETURN_IF_ERROR(Exec(db_, "COMMIT"));
    committed_ = true;
    return absl::OkStatus();
  }

 private:
  sqlite3* db_;
  bool begun_ = false;
  bool committed_ = false;
};

absl::StatusOr<sqlite3*> OpenConnection(const RolloutStoreOptions& o, bool read_only) {
  sqlite3* db = nullptr;
  const int flags = (read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) |
                    SQLITE_OPEN_NOMUTEX;
  const int rc = sqlite3_open_v2(o.path.c_str(), &db, flags, nullptr);
  if (rc != SQLITE_OK) {
    absl::Status s = absl::FailedPreconditionError(
        absl::StrCat("cannot open store '", o.path, "': ",
                     db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc)));
    sqlite3_close(db);
    return s;
  }
  sqlite3_busy_timeout(db, static_cast<int>(absl::ToInt64Milliseconds(o.busy_timeout)));
  sqlite3_extended_result_codes(db, 0);
  absl::Status s = Exec(db, "PRAGMA foreign_keys = ON");
  if (s.ok() && !read_only) {
    s = Exec(db, o.synchronous_full ? "PRAGMA synchronous = FULL" : "PRAGMA synchronous = NORMAL");
  }
  if (!s.ok()) {
    sqlite3_close(db);
    return s;
  }
  return db;
}

int64_t RowCountChanged(sqlite3* db) { return sqlite3_changes(db); }

void RowToExperiment(const Stmt& q, StoredExperiment* e, bool* ok) {
  e->experiment_id = q.ColInt(0);
  e->name = q.ColText(1);
  e->created_unix_ms = q.ColInt(2);
  *ok = q.ColProto(3, &e->config);
}

absl::Status InsertPolicy(sqlite3* db, int64_t experiment_id, const v1::Policy& p) {
  std::string data;
  p.SerializeToString(&data);
  Stmt q(db,
         "INSERT INTO policies (experiment_id, version, iteration, fingerprint, num_features, "
         "noise_variance, exploratory, created_unix_ms, data) VALUES (?,?,?,?,?,?,?,?,?)");
  RETURN_IF_ERROR(q.status());
  q.Int(1, experiment_id)
      .Int(2, p.version())
      .Int(3, p.iteration())
      .Text(4, Hex64(p.feature_map().fingerprint()))
      .Int(5, p.feature_map().num_features())
      .Real(6, p.noise_variance())
      .Int(7, p.exploratory() ? 1 : 0)
      .Int(8, p.created_unix_ms())
      .Blob(9, data);
  absl::Status s = q.Run();
  if (!s.ok() && sqlite3_errcode(db) == SQLITE_CONSTRAINT) {
    return absl::AlreadyExistsError(
        absl::StrCat("policy version ", p.version(), " is already stored or the experiment is gone"));
  }
  return s;
}

bool ExperimentExists(sqlite3* db, int64_t experiment_id) {
  Stmt q(db, "SELECT 1 FROM experiments WHERE experiment_id = ?");
  q.Int(1, experiment_id);
  absl::StatusOr<bool> row = q.Step();
  return row.ok() && *row;
}

}  // namespace

absl::Status RolloutStoreOptions::Validate() const {
  if (path.empty()) return absl::InvalidArgumentError("RolloutStoreOptions.path is empty");
  if (busy_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat("RolloutStoreOptions.busy_timeout is ",
                                                   absl::FormatDuration(busy_timeout),
                                                   "; expected > 0"));
  }
  if (max_readers < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("RolloutStoreOptions.max_readers is ", max_readers, "; expected >= 1"));
  }
  if (max_pages < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("RolloutStoreOptions.max_pages is ", max_pages, "; expected >= 0"));
  }
  return absl::OkStatus();
}

class RolloutStore::ReaderLease {
 public:
  ReaderLease(RolloutStore* store, sqlite3* db) : store_(store), db_(db) {}
  ~ReaderLease() { store_->ReleaseReader(db_); }
  ReaderLease(const ReaderLease&) = delete;
  ReaderLease& operator=(const ReaderLease&) = delete;
  sqlite3* get() const { return db_; }

 private:
  RolloutStore* store_;
  sqlite3* db_;
};

#define REPS_READER(lease)                                 \
  ASSIGN_OR_RETURN(sqlite3 * lease##_db, AcquireReader()); \
  ReaderLease lease(this, lease##_db)

absl::StatusOr<std::unique_ptr<RolloutStore>> RolloutStore::Open(RolloutStoreOptions options) {
  RETURN_IF_ERROR(options.Validate());
  std::unique_ptr<RolloutStore> store(new RolloutStore(std::move(options)));
  if (absl::Status s = store->Init(); !s.ok()) {
    // SQLite's own messages ("attempt to write a readonly database", "file is not a
    // database") do not say which file; the server's log must.
    const std::string path = store->options_.path;
    if (absl::StrContains(s.message(), path)) return s;
    return absl::Status(s.code(), absl::StrCat("store '", path, "': ", s.message()));
  }
  return store;
}

RolloutStore::~RolloutStore() { Close(); }

absl::Status RolloutStore::Init() {
  absl::MutexLock lock(&write_mu_);
  ASSIGN_OR_RETURN(writer_, OpenConnection(options_, /*read_only=*/false));
  // WAL: readers never block the writer, and a commit is one append (plus fsync) to the log.
  {
    Stmt q(writer_, "PRAGMA journal_mode = WAL");
    RETURN_IF_ERROR(q.status());
    ASSIGN_OR_RETURN(bool row, q.Step());
    const std::string mode = row ? q.ColText(0) : "";
    if (mode != "wal") {
      return absl::FailedPreconditionError(
          absl::StrCat("store '", options_.path, "': cannot enable WAL mode (got '", mode, "')"));
    }
  }
  Stmt v(writer_, "PRAGMA user_version");
  RETURN_IF_ERROR(v.status());
  ASSIGN_OR_RETURN(bool row, v.Step());
  const int64_t version = row ? v.ColInt(0) : 0;
  if (version == 0) {
    Stmt t(writer_, "SELECT COUNT(*) FROM sqlite_master");
    ASSIGN_OR_RETURN(bool has, t.Step());
    if (has && t.ColInt(0) != 0) {
      return absl::FailedPreconditionError(absl::StrCat(
          "store '", options_.path, "' has tables but no schema version; not a reps-server store"));
    }
    Transaction tx(writer_);
    RETURN_IF_ERROR(tx.Begin());
    RETURN_IF_ERROR(Exec(writer_, kSchemaV1));
    RETURN_IF_ERROR(Exec(writer_, absl::StrCat("PRAGMA user_version = ", kStoreSchemaVersion).c_str()));
    RETURN_IF_ERROR(tx.Commit());
  } else if (version != kStoreSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat("store '", options_.path,
                                                      "' has schema version ", version,
                                                      "; this server reads version ",
                                                      kStoreSchemaVersion));
  }
  if (options_.max_pages > 0) {
    RETURN_IF_ERROR(
        Exec(writer_, absl::StrCat("PRAGMA max_page_count = ", options_.max_pages).c_str()));
  }
  return absl::OkStatus();
}

absl::StatusOr<sqlite3*> RolloutStore::AcquireReader() {
  absl::MutexLock lock(&pool_mu_);
  const auto available = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(pool_mu_) {
    return closed_ || !idle_readers_.empty() || open_readers_ < options_.max_readers;
  };
  if (!pool_mu_.AwaitWithTimeout(absl::Condition(&available), options_.busy_timeout)) {
    return absl::UnavailableError("store: no read connection became free in time");
  }
  if (closed_) return absl::FailedPreconditionError("store is closed");
  if (!idle_readers_.empty()) {
    sqlite3* db = idle_readers_.back();
    idle_readers_.pop_back();
    return db;
  }
  ASSIGN_OR_RETURN(sqlite3 * db, OpenConnection(options_, /*read_only=*/true));
  ++open_readers_;
  return db;
}

void RolloutStore::ReleaseReader(sqlite3* db) {
  absl::MutexLock lock(&pool_mu_);
  if (closed_) {
    sqlite3_close(db);
    --open_readers_;
    return;
  }
  idle_readers_.push_back(db);
}

void RolloutStore::Close() {
  {
    absl::MutexLock lock(&write_mu_);
    if (writer_ != nullptr) {
      sqlite3_exec(writer_, "PRAGMA wal_checkpoint(TRUNCATE)", nullptr, nullptr, nullptr);
      sqlite3_close(writer_);
      writer_ = nullptr;
    }
  }
  absl::MutexLock lock(&pool_mu_);
  closed_ = true;
  for (sqlite3* db : idle_readers_) {
    sqlite3_close(db);
    --open_readers_;
  }
  idle_readers_.clear();
}

absl::StatusOr<StoredExperiment> RolloutStore::CreateExperiment(const v1::ExperimentConfig& config,
                                                                const v1::Policy& initial_policy,
                                                                int64_t now_unix_ms) {
  if (initial_policy.version() != 1) {
    return absl::InvalidArgumentError(absl::StrCat("initial policy version is ",
                                                   initial_policy.version(), "; expected 1"));
  }
  absl::MutexLock lock(&write_mu_);
  if (writer_ == nullptr) return absl::FailedPreconditionError("store is closed");
  std::string text;
  google::protobuf::TextFormat::PrintToString(config, &text);
  std::string blob;
  config.SerializeToString(&blob);
  Transaction tx(writer_);
  RETURN_IF_ERROR(tx.Begin());
  {
    Stmt q(writer_, "SELECT 1 FROM experiments WHERE name = ?");
    q.Text(1, config.name());
    ASSIGN_OR_RETURN(bool exists, q.Step());
    if (exists) {
      return absl::AlreadyExistsError(
          absl::StrCat("experiment '", config.name(), "' already exists"));
    }
  }
  Stmt ins(writer_,
           "INSERT INTO experiments (name, created_unix_ms, config_text, config) VALUES (?,?,?,?)");
  RETURN_IF_ERROR(ins.status());
  ins.Text(1, config.name()).Int(2, now_unix_ms).Text(3, text).Blob(4, blob);
  RETURN_IF_ERROR(ins.Run());
  StoredExperiment e;
  e.experiment_id = sqlite3_last_insert_rowid(writer_);
  e.name = config.name();
  e.created_unix_ms = now_unix_ms;
  e.config = config;
  RETURN_IF_ERROR(InsertPolicy(writer_, e.experiment_id, initial_policy));
  RETURN_IF_ERROR(tx.Commit());
  return e;
}

absl::StatusOr<std::vector<StoredExperiment>> RolloutStore::ListExperiments() {
  REPS_READER(lease);
  Stmt q(lease.get(),
         "SELECT experiment_id, name, created_unix_ms, config FROM experiments ORDER BY name");
  RETURN_IF_ERROR(q.status());
  std::vector<StoredExperiment> out;
  while (true) {
    ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    StoredExperiment e;
    bool ok = false;
    RowToExperiment(q, &e, &ok);
    if (!ok) {
      return absl::DataLossError(absl::StrCat("store: config of experiment '", e.name,
                                              "' does not parse"));
    }
    out.push_back(std::move(e));
  }
  return out;
}

absl::Status RolloutStore::DeleteExperiment(int64_t experiment_id) {
  absl::MutexLock lock(&write_mu_);
  if (writer_ == nullptr) return absl::FailedPreconditionError("store is closed");
  Transaction tx(writer_);
  RETURN_IF_ERROR(tx.Begin());
  // Children first explicitly (cheaper to read in a profile than the cascade, same result).
  for (const char* sql : {"DELETE FROM rollouts WHERE experiment_id = ?",
                          "DELETE FROM policies WHERE experiment_id = ?",
                          "DELETE FROM iterations WHERE experiment_id = ?"}) {
    Stmt q(writer_, sql);
    q.Int(1, experiment_id);
    RETURN_IF_ERROR(q.Run());
  }
  Stmt q(writer_, "DELETE FROM experiments WHERE experiment_id = ?");
  q.Int(1, experiment_id);
  RETURN_IF_ERROR(q.Run());
  if (RowCountChanged(writer_) == 0) {
    return absl::NotFoundError(absl::StrCat("experiment id ", experiment_id, " is not stored"));
  }
  RETURN_IF_ERROR(tx.Commit());
  pruned_through_.erase(experiment_id);  // ids are never reused
  return absl::OkStatus();
}

absl::StatusOr<InsertResult> RolloutStore::InsertRollouts(
    int64_t experiment_id, const std::vector<const v1::Rollout*>& rollouts, int64_t now_unix_ms,
    int keep_data) {
  absl::MutexLock lock(&write_mu_);
  if (writer_ == nullptr) return absl::FailedPreconditionError("store is closed");
  Transaction tx(writer_);
  RETURN_IF_ERROR(tx.Begin());
  if (!ExperimentExists(writer_, experiment_id)) {
    return absl::NotFoundError(absl::StrCat("experiment id ", experiment_id, " is not stored"));
  }
  int64_t seq = 0;
  {
    Stmt q(writer_, "SELECT COALESCE(MAX(seq), 0) FROM rollouts WHERE experiment_id = ?");
    q.Int(1, experiment_id);
    ASSIGN_OR_RETURN(bool row, q.Step());
    if (row) seq = q.ColInt(0);
  }
  Stmt exists(writer_, "SELECT 1 FROM rollouts WHERE experiment_id = ? AND rollout_id = ?");
  RETURN_IF_ERROR(exists.status());
  Stmt ins(writer_,
           "INSERT INTO rollouts (experiment_id, seq, rollout_id, worker_id, policy_version, "
           "steps, total_reward, ended_by_reset, clipped_steps, received_unix_ms, data) "
           "VALUES (?,?,?,?,?,?,?,?,?,?,?)");
  RETURN_IF_ERROR(ins.status());
  InsertResult result;
  result.seqs.reserve(rollouts.size());
  std::string data;
  for (const v1::Rollout* r : rollouts) {
    exists.Reset();
    exists.Int(1, experiment_id).Text(2, r->id());
    ASSIGN_OR_RETURN(bool dup, exists.Step());
    if (dup) {
      result.seqs.push_back(0);
      result.duplicate_ids.push_back(r->id());
      continue;
    }
    double total = 0;
    for (double x : r->rewards()) total += x;
    int clipped = 0;
    for (bool c : r->clipped()) clipped += c ? 1 : 0;
    r->SerializeToString(&data);
    ++seq;
    ins.Reset();
    ins.Int(1, experiment_id)
        .Int(2, seq)
        .Text(3, r->id())
        .Text(4, r->worker_id())
        .Int(5, r->policy_version())
        .Int(6, r->rewards_size())
        .Real(7, total)
        .Int(8, r->ended_by_reset() ? 1 : 0)
        .Int(9, clipped)
        .Int(10, now_unix_ms)
        .Blob(11, data);
    RETURN_IF_ERROR(ins.Run());
    result.seqs.push_back(seq);
    ++result.inserted;
  }
  const int64_t prune_through = seq - keep_data;
  const auto pruned = pruned_through_.find(experiment_id);
  const int64_t pruned_before = pruned == pruned_through_.end() ? 0 : pruned->second;
  const bool prune = keep_data > 0 && result.inserted > 0 && prune_through > pruned_before;
  if (prune) {
    Stmt q(writer_,
           "UPDATE rollouts SET data = NULL WHERE experiment_id = ? AND seq > ? AND seq <= ? AND "
           "data IS NOT NULL");
    q.Int(1, experiment_id).Int(2, pruned_before).Int(3, prune_through);
    RETURN_IF_ERROR(q.Run());
  }
  RETURN_IF_ERROR(tx.Commit());
  if (prune) pruned_through_[experiment_id] = prune_through;  // only once it is durable
  result.total_rollouts = seq;
  return result;
}

absl::StatusOr<std::vector<std::pair<int64_t, v1::Rollout>>> RolloutStore::NewestRollouts(
    int64_t experiment_id, int64_t max_seq, int limit, int64_t min_policy_version) {
  REPS_READER(lease);
  Stmt q(lease.get(),
         "SELECT seq, data FROM rollouts WHERE experiment_id = ? AND seq <= ? AND data IS NOT NULL "
         "AND policy_version >= ? ORDER BY seq DESC LIMIT ?");
  RETURN_IF_ERROR(q.status());
  q.Int(1, experiment_id).Int(2, max_seq).Int(3, min_policy_version).Int(4, limit);
  std::vector<std::pair<int64_t, v1::Rollout>> out;
  out.reserve(limit > 0 ? limit : 0);
  while (true) {
    ASSIGN_OR_RETURN(bool row, q.Step());
    if (!row) break;
    out.emplace_back(q.ColInt(0), v1::Rollout());
    if (!q.ColProto(1, &out.back().second)) {
      return absl::DataLossError(absl::StrCat("store: roll-out seq ", q.ColInt(0),
                                              " of experiment id ", experiment_id,
                                              " does not parse"));
    }
  }
  std::reverse(out.begin(), out.end());
  return out;
}

absl::StatusOr<std::optional<RolloutSummary>> RolloutStore::FindRollout(
    int64_t experiment_id, const std::string& rollout_id) {
  REPS_READER(lease);
  Stmt q(lease.get(),
         "SELECT seq, rollout_id, worker_id, policy_version, steps, total_reward, "
         "received_unix_ms FROM rollouts WHERE experiment_id = ? AND rollout_id = ?");
  RETURN_IF_ERROR(q.status());
  q.Int(1, experiment_id).Text(2, rollout_id);
  ASSIGN_OR_RETURN(bool row, q.Step());
  if (!row) return std::optional<RolloutSummary>();
  RolloutSummary s;
  s.seq = q.ColInt(0);
  s.rollout_id = q.ColText(1);
  s.worker_id = q.ColText(2);
  s.policy_version = q.ColInt(3);
  s.steps = static_cast<int>(q.ColInt(4));
  s.total_reward = q.ColReal(5);
  s.received_unix_ms = q.ColInt(6);
  return std::optional<RolloutSummary>(std::move(s));
}

absl::StatusOr<int64_t> RolloutStore::CountRollouts(int64_t experiment_id) {
  REPS_READER(lease);
  Stmt q(lease.get(), "SELECT COUNT(*) FROM rollouts WHERE experiment_id = ?");
  RETURN_IF_ERROR(q.status());
  q.Int(1, experiment_id);
  ASSIGN_OR_RETURN(bool row, q.Step());
  return row ? q.ColInt(0) : 0;
}

absl::Status RolloutStore::RecordIteration(int64_t experiment_id,
                                           const v1::IterationMetrics& m,
                                           const v1::Policy* policy) {
  absl::MutexLock lock(&write_mu_);
  if (writer_ == nullptr) return absl::FailedPreconditionError("store is closed");
  Transaction tx(writer_);
  RETURN_IF_ERROR(tx.Begin());
  if (!ExperimentExists(writer_, experiment_id)) {
    return absl::NotFoundError(absl::StrCat("experiment id ", experiment_id, " is not stored"));
  }
  if (policy != nullptr) RETURN_IF_ERROR(InsertPolicy(writer_, experiment_id, *policy));
  std::string blob;
  m.SerializeToString(&blob);
  Stmt q(writer_,
         "INSERT INTO iterations (experiment_id, iteration, policy_version, feasible, message, "
         "num_rollouts, num_transitions, window_first_seq, window_last_seq, eta, kl, ess, "
         "dual_iterations, dual_dimension, mean_reward, mean_reward_new, mean_return_new, "
         "seconds_hyperparameters, seconds_embedding, seconds_dual, seconds_policy, "
         "seconds_learner, seconds_service, finished_unix_ms, metrics) "
         "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
  RETURN_IF_ERROR(q.status());
  const v1::PhaseSeconds& t = m.seconds();
  q.Int(1, experiment_id).Int(2, m.iteration());
  if (m.policy_version() > 0) {
    q.Int(3, m.policy_version());
  } else {
    q.Null(3);
  }
  q.Int(4, m.feasible() ? 1 : 0)
      .Text(5, m.message())
      .Int(6, m.num_rollouts())
      .Int(7, static_cast<int64_t>(m.num_transitions()))
      .Int(8, m.window_first_seq())
      .Int(9, m.window_last_seq())
      .Real(10, m.eta())
      .Real(11, m.kl())
      .Real(12, m.ess())
      .Int(13, m.dual_iterations())
      .Int(14, m.dual_dimension())
      .Real(15, m.mean_reward())
      .Real(16, m.mean_reward_new())
      .Real(17, m.mean_return_new())
      .Real(18, t.hyperparameters())
      .Real(19, t.embedding())
      .Real(20, t.dual())
      .Real(21, t.policy())
      .Real(22, t.total())
      .Real(23, t.service_total())
      .Int(24, m.finished_unix_ms())
      .Blob(25, blob);
  absl::Status s = q.Run();
  if (!s.ok() && sqlite3_errcode(writer_) == SQLITE_CONSTRAINT) {
    return absl::AlreadyExistsError(
        absl::StrCat("iteration ", m.iteration(), " is already stored"));
  }
  RETURN_IF_ERROR(s);
  return tx.Commit();
}

absl::StatusOr<std::optional<v1::Policy>> RolloutStore::LatestPolicy(int64_t experiment_id) {
  REPS_READER(lease);
  Stmt q(lease.get(),
         "SELECT data FROM policies WHERE experiment_id = ? ORDER BY version DESC LIMIT 1");
  RETURN_IF_ERROR(q.status());
  q.Int(1, experiment_id);
  ASSIGN_OR_RETURN(bool row, q.Step());
  if (!row) return std::optional<v1::Policy>();
  v1::Policy p;
  if (!q.ColProto(0, &p)) return absl::DataLossError("store: latest policy does not parse");
  return std::optional<v1::Policy>(std::move(p));
}

absl::StatusOr<ExperimentState> RolloutStore::LoadState(int64_t experiment_id, int window,
                                                        int max_workers) {
  REPS_READER(lease);
  sqlite3* db = lease.get();
  // One read transaction: every query below sees the same snapshot.
  RETURN_IF_ERROR(Exec(db, "BEGIN"));
  struct EndRead {
    sqlite3* db;
    ~EndRead() { sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr); }
  } end_read{db};
  ExperimentState st;
  {
    Stmt q(db, "SELECT COALESCE(MAX(seq), 0) FROM rollouts WHERE experiment_id = ?");
    q.Int(1, experiment_id);
    ASSIGN_OR_RETURN(bool row, q.Step());
    st.total_rollouts = row ? q.ColInt(0) : 0;
  }
  {
    Stmt q(db, "SELECT version, fingerprint, data FROM policies WHERE experiment_id = ? "
               "ORDER BY version");
    q.Int(1, experiment_id);
    int64_t last = 0;
    while (true) {
      ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      st.policy_fingerprints.emplace_back(q.ColInt(0), ParseHex64(q.ColText(1).c_str()));
      last = q.ColInt(0);
    }
    if (last > 0) {
      Stmt p(db, "SELECT data FROM policies WHERE experiment_id = ? AND version = ?");
      p.Int(1, experiment_id).Int(2, last);
      ASSIGN_OR_RETURN(bool prow, p.Step());
      if (prow) {
        v1::Policy policy;
        if (!p.ColProto(0, &policy)) return absl::DataLossError("store: policy does not parse");
        st.latest_policy = std::move(policy);
      }
    }
  }
  {
    Stmt q(db, "SELECT metrics FROM iterations WHERE experiment_id = ? ORDER BY iteration");
    q.Int(1, experiment_id);
    while (true) {
      ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      v1::IterationMetrics m;
      if (!q.ColProto(0, &m)) return absl::DataLossError("store: iteration row does not parse");
      // Rows written before IterationMetrics.update_failed existed said so only in their message.
      if (!m.feasible() && absl::StartsWith(m.message(), "update failed: ")) {
        m.set_update_failed(true);
      }
      st.iterations.push_back(std::move(m));
    }
  }
  {
    Stmt q(db,
           "SELECT seq, rollout_id, worker_id, policy_version, steps, total_reward, "
           "received_unix_ms FROM rollouts WHERE experiment_id = ? ORDER BY seq DESC LIMIT ?");
    q.Int(1, experiment_id).Int(2, window);
    while (true) {
      ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      RolloutSummary s;
      s.seq = q.ColInt(0);
      s.rollout_id = q.ColText(1);
      s.worker_id = q.ColText(2);
      s.policy_version = q.ColInt(3);
      s.steps = static_cast<int>(q.ColInt(4));
      s.total_reward = q.ColReal(5);
      s.received_unix_ms = q.ColInt(6);
      st.window.push_back(std::move(s));
    }
    std::reverse(st.window.begin(), st.window.end());
  }
  {
    // SQLite takes the bare columns of a MAX() aggregate from the row holding the maximum.
    Stmt q(db,
           "SELECT worker_id, COUNT(*), policy_version, MAX(seq), received_unix_ms FROM rollouts "
           "WHERE experiment_id = ? GROUP BY worker_id ORDER BY MAX(seq) DESC LIMIT ?");
    q.Int(1, experiment_id).Int(2, max_workers);
    while (true) {
      ASSIGN_OR_RETURN(bool row, q.Step());
      if (!row) break;
      WorkerSummary w;
      w.worker_id = q.ColText(0);
      w.rollouts = q.ColInt(1);
      w.last_policy_version = q.ColInt(2);
      w.last_received_unix_ms = q.ColInt(4);
      st.workers.push_back(std::move(w));
    }
  }
  return st;
}

}  // namespace reps
