#include "robot_bridge/rollout_buffer.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace reps {
namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "the roll-out file encoding assumes a little-endian host");

constexpr char kMagic[8] = {'R', 'E', 'P', 'S', 'R', 'O', 'L', '1'};
// 1: no measurements; 2 appends the measurement section after `clipped`; 3 the raw actions
// after that; 4 the policy's feature-map fingerprint at the end; 5 (written now) the finish time
// after it. All are read, so files buffered by an older bridge are still sent after an upgrade
// (fingerprint 0: unchecked; finish time 0: unknown).
constexpr uint32_t kFormatVersion = 5;
constexpr uint64_t kMaxElements = uint64_t{1} << 31;  // per array: rejects absurd headers
constexpr char kSuffix[] = ".rollout";
constexpr char kTmpPrefix[] = ".tmp_";

// A finished roll-out file is named "<order>_<id>.rollout": true and its parts for such a name.
bool ParseFileName(const std::string& name, int64_t* order, std::string* id) {
  const size_t suffix = name.size() >= sizeof(kSuffix) - 1 ? name.size() - (sizeof(kSuffix) - 1)
                                                          : std::string::npos;
  const size_t sep = name.find('_');
  if (suffix == std::string::npos || name.compare(suffix, std::string::npos, kSuffix) != 0 ||
      sep == std::string::npos || sep >= suffix || !absl::SimpleAtoi(name.substr(0, sep), order)) {
    return false;
  }
  *id = name.substr(sep + 1, suffix - sep - 1);
  return true;
}

uint64_t Fnv1a64(std::string_view bytes) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}

template <typename T>
void Put(std::string* out, T v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

void PutString(std::string* out, const std::string& s) {
  Put<uint32_t>(out, static_cast<uint32_t>(s.size()));
  out->append(s);
}

void PutDoubles(std::string* out, const double* p, size_t n) {
  out->append(reinterpret_cast<const char*>(p), n * sizeof(double));
}

// A matrix's values row-major (its dimensions are written by the caller), so a file reads in
// time order.
void PutRowMajor(std::string* out, const Eigen::MatrixXd& m) {
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    const Eigen::RowVectorXd row = m.row(i);
    PutDoubles(out, row.data(), static_cast<size_t>(row.size()));
  }
}

class Reader {
 public:
  explicit Reader(std::string_view b) : b_(b) {}
  template <typename T>
  absl::Status Get(const char* field, T* v) {
    if (b_.size() - pos_ < sizeof(T)) return Truncated(field);
    std::memcpy(v, b_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return absl::OkStatus();
  }
  absl::Status GetString(const char* field, std::string* s) {
    uint32_t n = 0;
    if (absl::Status st = Get(field, &n); !st.ok()) return st;
    if (b_.size() - pos_ < n) return Truncated(field);
    s->assign(b_.data() + pos_, n);
    pos_ += n;
    return absl::OkStatus();
  }
  absl::Status GetBytes(const char* field, void* dst, uint64_t n) {
    if (b_.size() - pos_ < n) return Truncated(field);
    std::memcpy(dst, b_.data() + pos_, n);
    pos_ += n;
    return absl::OkStatus();
  }
  // A rows x cols matrix written by PutRowMajor; the caller has checked that the bytes are
  // there.
  Eigen::MatrixXd GetRowMajor(const char* field, uint64_t rows, uint64_t cols) {
    Eigen::MatrixXd m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    Eigen::RowVectorXd row(static_cast<Eigen::Index>(cols));
    for (uint64_t i = 0; i < rows; ++i) {
      (void)GetBytes(field, row.data(), cols * sizeof(double));
      m.row(static_cast<Eigen::Index>(i)) = row;
    }
    return m;
  }
  size_t pos() const { return pos_; }

 private:
  absl::Status Truncated(const char* field) const {
    return absl::DataLossError(
        absl::StrCat("roll-out file is truncated in field '", field, "' at byte ", pos_));
  }
  std::string_view b_;
  size_t pos_ = 0;
};

bool ValidId(const std::string& id) {
  if (id.empty() || id.size() > 200 || id[0] == '.') return false;
  for (char c : id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string ErrnoText(int e) { return std::strerror(e); }

absl::Status FsyncDirectory(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    return absl::InternalError(absl::StrCat("open directory ", dir, ": ", ErrnoText(errno)));
  }
  const int rc = ::fsync(fd);
  const int e = errno;
  ::close(fd);
  if (rc != 0) return absl::InternalError(absl::StrCat("fsync ", dir, ": ", ErrnoText(e)));
  return absl::OkStatus();
}

absl::Status WriteFileDurably(const std::string& tmp, const std::string& final_path,
                              const std::string& dir, std::string_view bytes) {
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return absl::InternalError(absl::StrCat("create ", tmp, ": ", ErrnoText(errno)));
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      return absl::InternalError(absl::StrCat("write ", tmp, ": ", ErrnoText(e)));
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int e = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    return absl::InternalError(absl::StrCat("fsync ", tmp, ": ", ErrnoText(e)));
  }
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    return absl::InternalError(absl::StrCat("close ", tmp, ": ", ErrnoText(e)));
  }
  if (::rename(tmp.c_str(), final_path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    return absl::InternalError(
        absl::StrCat("rename ", tmp, " to ", final_path, ": ", ErrnoText(e)));
  }
  return FsyncDirectory(dir);
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

absl::Status NotBuffered(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("roll-out '", id, "' is not buffered"));
}

}  // namespace

std::string EncodeRollout(const Rollout& r) {
  std::string out;
  out.append(kMagic, sizeof(kMagic));
  Put<uint32_t>(&out, kFormatVersion);
  PutString(&out, r.id);
  PutString(&out, r.worker_id);
  Put<int64_t>(&out, r.policy_version);
  Put<uint8_t>(&out, r.ended_by_reset ? 1 : 0);
  Put<uint64_t>(&out, static_cast<uint64_t>(r.observations.rows()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.observations.cols()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.actions.rows()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.actions.cols()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.rewards.size()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.clipped.size()));
  PutRowMajor(&out, r.observations);
  PutRowMajor(&out, r.actions);
  PutDoubles(&out, r.rewards.data(), static_cast<size_t>(r.rewards.size()));
  out.append(reinterpret_cast<const char*>(r.clipped.data()), r.clipped.size());
  Put<uint64_t>(&out, static_cast<uint64_t>(r.measurement_names.size()));
  for (const std::string& n : r.measurement_names) PutString(&out, n);
  Put<uint64_t>(&out, static_cast<uint64_t>(r.measurements.rows()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.measurements.cols()));
  PutRowMajor(&out, r.measurements);
  // Version 3: the policy's draws before clipping (rows x cols, row-major; 0 x 0 for none).
  Put<uint64_t>(&out, static_cast<uint64_t>(r.raw_actions.rows()));
  Put<uint64_t>(&out, static_cast<uint64_t>(r.raw_actions.cols()));
  PutRowMajor(&out, r.raw_actions);
  // Version 4: the fingerprint of the feature map of the policy that produced it (0: unknown).
  Put<uint64_t>(&out, r.feature_map_fingerprint);
  // Version 5: when the bridge finished it (Unix ms; 0: unknown).
  Put<int64_t>(&out, r.finished_unix_ms);
  Put<uint64_t>(&out, Fnv1a64(out));
  return out;
}

absl::StatusOr<Rollout> DecodeRollout(std::string_view bytes) {
  if (bytes.size() < sizeof(kMagic) + sizeof(uint64_t) ||
      std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0) {
    return absl::DataLossError("not a roll-out file (bad magic or too short)");
  }
  const std::string_view body = bytes.substr(0, bytes.size() - sizeof(uint64_t));
  uint64_t stored = 0;
  std::memcpy(&stored, bytes.data() + body.size(), sizeof(stored));
  if (stored != Fnv1a64(body)) {
    return absl::DataLossError(absl::StrFormat(
        "roll-out file checksum mismatch (stored %016x, computed %016x)", stored, Fnv1a64(body)));
  }
  Reader rd(body);
  char magic[8];
  Rollout r;
  uint32_t version = 0;
  uint8_t ended = 0;
  uint64_t orows = 0, ocols = 0, arows = 0, acols = 0, nrew = 0, nclip = 0;
  for (absl::Status s :
       {rd.GetBytes("magic", magic, sizeof(magic)), rd.Get("format_version", &version)}) {
    if (!s.ok()) return s;
  }
  if (version < 1 || version > kFormatVersion) {
    return absl::DataLossError(absl::StrCat("roll-out file format_version is ", version,
                                            "; this build reads 1 to ", kFormatVersion));
  }
  for (absl::Status s :
       {rd.GetString("id", &r.id), rd.GetString("worker_id", &r.worker_id),
        rd.Get("policy_version", &r.policy_version), rd.Get("ended_by_reset", &ended),
        rd.Get("observations.rows", &orows), rd.Get("observations.cols", &ocols),
        rd.Get("actions.rows", &arows), rd.Get("actions.cols", &acols),
        rd.Get("rewards.size", &nrew), rd.Get("clipped.size", &nclip)}) {
    if (!s.ok()) return s;
  }
  for (auto [name, n] : {std::pair<const char*, uint64_t>{"observations.rows", orows},
                         {"observations.cols", ocols},
                         {"actions.rows", arows},
                         {"actions.cols", acols},
                         {"rewards.size", nrew},
                         {"clipped.size", nclip}}) {
    if (n > kMaxElements) {
      return absl::DataLossError(absl::StrCat("roll-out file field '", name, "' is ", n));
    }
  }
  const uint64_t need = (orows * ocols + arows * acols + nrew) * sizeof(double) + nclip;
  // Version 2 has the measurement section after these arrays (checked when it is read).
  if (version == 1 ? body.size() - rd.pos() != need : body.size() - rd.pos() < need) {
    return absl::DataLossError(absl::StrCat("roll-out file '", r.id, "' holds ",
                                            body.size() - rd.pos(),
                                            " payload bytes; its header says ", need));
  }
  r.ended_by_reset = ended != 0;
  r.observations = rd.GetRowMajor("observations", orows, ocols);
  r.actions = rd.GetRowMajor("actions", arows, acols);
  r.rewards.resize(static_cast<Eigen::Index>(nrew));
  (void)rd.GetBytes("rewards", r.rewards.data(), nrew * sizeof(double));
  r.clipped.resize(nclip);
  (void)rd.GetBytes("clipped", r.clipped.data(), nclip);
  if (version == 1) return r;
  uint64_t names = 0, mrows = 0, mcols = 0;
  if (absl::Status s = rd.Get("measurement_names.size", &names); !s.ok()) return s;
  if (names > static_cast<uint64_t>(Rollout::kMaxMeasurements)) {
    return absl::DataLossError(absl::StrCat("roll-out file field 'measurement_names.size' is ",
                                            names));
  }
  r.measurement_names.resize(names);
  for (std::string& n : r.measurement_names) {
    if (absl::Status s = rd.GetString("measurement_names", &n); !s.ok()) return s;
  }
  for (absl::Status s :
       {rd.Get("measurements.rows", &mrows), rd.Get("measurements.cols", &mcols)}) {
    if (!s.ok()) return s;
  }
  // Version 3 has the raw-action section after the measurements.
  const uint64_t mbytes = mrows * mcols * sizeof(double);
  if (mrows > kMaxElements || mcols > static_cast<uint64_t>(Rollout::kMaxMeasurements) ||
      (version == 2 ? body.size() - rd.pos() != mbytes : body.size() - rd.pos() < mbytes)) {
    return absl::DataLossError(absl::StrCat(
        "roll-out file '", r.id, "' has a ", mrows, " x ", mcols, " measurement section in ",
        body.size() - rd.pos(), " bytes"));
  }
  r.measurements = rd.GetRowMajor("measurements", mrows, mcols);
  if (version >= 3) {
    uint64_t rrows = 0, rcols = 0;
    for (absl::Status s : {rd.Get("raw_actions.rows", &rrows), rd.Get("raw_actions.cols", &rcols)}) {
      if (!s.ok()) return s;
    }
    // Version 4 has the fingerprint (one uint64) after the raw actions, version 5 then the
    // finish time (one int64).
    const uint64_t tail = version >= 5   ? sizeof(uint64_t) + sizeof(int64_t)
                          : version >= 4 ? sizeof(uint64_t)
                                         : 0;
    if (rrows > kMaxElements || rcols > kMaxElements ||
        body.size() - rd.pos() != rrows * rcols * sizeof(double) + tail) {
      return absl::DataLossError(absl::StrCat("roll-out file '", r.id, "' has a ", rrows, " x ",
                                              rcols, " raw_actions section in ",
                                              body.size() - rd.pos(), " bytes"));
    }
    r.raw_actions = rd.GetRowMajor("raw_actions", rrows, rcols);
    if (version >= 4) {
      if (absl::Status s = rd.Get("feature_map_fingerprint", &r.feature_map_fingerprint);
          !s.ok()) {
        return s;
      }
    }
    if (version >= 5) {
      if (absl::Status s = rd.Get("finished_unix_ms", &r.finished_unix_ms); !s.ok()) return s;
    }
    if (absl::Status s = r.ValidateRawActions(); !s.ok()) {
      return absl::DataLossError(absl::StrCat("roll-out file: ", s.message()));
    }
  }
  // A section that is well-formed bytes but not a valid measurement table (names and columns
  // disagree, rows != steps, NaN) is damage: quarantined, never sent.
  if (absl::Status s = r.ValidateMeasurements(); !s.ok()) {
    return absl::DataLossError(absl::StrCat("roll-out file: ", s.message()));
  }
  return r;
}

absl::StatusOr<std::unique_ptr<RolloutBuffer>> RolloutBuffer::Open(const std::string& directory) {
  namespace fs = std::filesystem;
  if (directory.empty()) return absl::InvalidArgumentError("roll-out buffer directory is empty");
  std::error_code ec;
  fs::create_directories(directory, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("cannot create roll-out buffer directory ", directory, ": ", ec.message()));
  }
  std::unique_ptr<RolloutBuffer> buf(new RolloutBuffer(directory));
  absl::MutexLock lock(&buf->mu_);
  struct Found {
    int64_t order;
    std::string name, id;
  };
  std::vector<Found> found;
  for (const fs::directory_entry& e : fs::directory_iterator(directory, ec)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    if (name.rfind(kTmpPrefix, 0) == 0) {
      fs::remove(e.path(), ec);  // an interrupted Put(): never acknowledged
      continue;
    }
    int64_t order = 0;
    std::string id;
    if (!ParseFileName(name, &order, &id)) continue;  // not ours
    found.push_back({order, name, std::move(id)});
  }
  if (ec) {
    return absl::InternalError(
        absl::StrCat("cannot list roll-out buffer directory ", directory, ": ", ec.message()));
  }
  // Two files with one order prefix (copied in by hand, or from two buffers merged): both are
  // kept, the later name after every other file (before, one replaced the other in the index,
  // so it was neither sent nor counted until a restart happened to list it first).
  std::sort(found.begin(), found.end(), [](const Found& a, const Found& b) {
    return std::tie(a.order, a.name) < std::tie(b.order, b.name);
  });
  std::vector<Found*> repeated;
  for (Found& f : found) {
    if (!buf->entries_.emplace(f.order, std::make_pair(f.id, f.name)).second) {
      repeated.push_back(&f);
    }
    buf->next_order_ = std::max(buf->next_order_, f.order + 1);
  }
  for (Found* f : repeated) buf->entries_[buf->next_order_++] = {f->id, f->name};
  return buf;
}

int64_t RolloutBuffer::CountFinished(const std::string& directory) {
  namespace fs = std::filesystem;
  std::error_code ec;
  int64_t n = 0;
  for (const fs::directory_entry& e : fs::directory_iterator(directory, ec)) {
    int64_t order = 0;
    std::string id;
    if (e.is_regular_file() && ParseFileName(e.path().filename().string(), &order, &id)) ++n;
  }
  return n;
}

absl::Status RolloutBuffer::Put(const Rollout& r) {
  if (!ValidId(r.id)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "roll-out id '", r.id, "' is not 1-200 characters of [A-Za-z0-9._-] not starting with '.'"));
  }
  if (absl::Status s = r.ValidateMeasurements(); !s.ok()) return s;
  if (absl::Status s = r.ValidateRawActions(); !s.ok()) return s;
  const std::string bytes = EncodeRollout(r);
  absl::MutexLock lock(&mu_);
  if (FindLocked(r.id) != entries_.end()) {
    return absl::AlreadyExistsError(absl::StrCat("roll-out '", r.id, "' is already buffered"));
  }
  const int64_t order = next_order_;
  const std::string name = absl::StrFormat("%016d_%s%s", order, r.id, kSuffix);
  const std::string tmp = absl::StrCat(dir_, "/", kTmpPrefix, name);
  if (absl::Status s = WriteFileDurably(tmp, absl::StrCat(dir_, "/", name), dir_, bytes);
      !s.ok()) {
    return s;
  }
  entries_[order] = {r.id, name};
  next_order_ = order + 1;
  return absl::OkStatus();
}

std::vector<std::string> RolloutBuffer::Ids() const {
  absl::MutexLock lock(&mu_);
  std::vector<std::string> ids;
  ids.reserve(entries_.size());
  for (const auto& [order, entry] : entries_) ids.push_back(entry.first);
  return ids;
}

RolloutBuffer::Entries::iterator RolloutBuffer::FindLocked(const std::string& id) {
  return std::find_if(entries_.begin(), entries_.end(),
                      [&id](const auto& entry) { return entry.second.first == id; });
}

absl::StatusOr<Rollout> RolloutBuffer::Load(const std::string& id) {
  absl::MutexLock lock(&mu_);
  const auto it = FindLocked(id);
  if (it == entries_.end()) return NotBuffered(id);
  const std::string path = absl::StrCat(dir_, "/", it->second.second);
  absl::StatusOr<std::string> bytes = ReadFile(path);
  absl::StatusOr<Rollout> r =
      bytes.ok() ? DecodeRollout(*bytes) : absl::StatusOr<Rollout>(bytes.status());
  if (r.ok() && r->id != id) {
    r = absl::DataLossError(absl::StrCat("file holds roll-out '", r->id, "'"));
  }
  if (r.ok()) return r;
  // Unreadable: keep it for a person to look at, out of the upload path.
  namespace fs = std::filesystem;
  std::error_code ec;
  const std::string corrupt = absl::StrCat(dir_, "/corrupt");
  fs::create_directories(corrupt, ec);
  if (!ec) fs::rename(path, absl::StrCat(corrupt, "/", it->second.second), ec);
  entries_.erase(it);
  ++quarantined_;
  // Out of the upload path either way; the message says where the file is.
  return absl::DataLossError(absl::StrCat(
      "buffered roll-out '", id, "' (", path, ") is unreadable and ",
      ec ? absl::StrCat("could not be moved to ", corrupt, " (", ec.message(),
                        "), so it stays where it is, not sent")
         : absl::StrCat("was moved to ", corrupt),
      ": ", r.status().message()));
}

absl::Status RolloutBuffer::Remove(const std::string& id) {
  absl::MutexLock lock(&mu_);
  const auto it = FindLocked(id);
  if (it == entries_.end()) return NotBuffered(id);
  const std::string path = absl::StrCat(dir_, "/", it->second.second);
  if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
    return absl::InternalError(absl::StrCat("remove ", path, ": ", ErrnoText(errno)));
  }
  entries_.erase(it);
  return FsyncDirectory(dir_);
}

absl::Status RolloutBuffer::SetAside(const std::string& id, const std::string& reason) {
  absl::MutexLock lock(&mu_);
  const auto it = FindLocked(id);
  if (it == entries_.end()) return NotBuffered(id);
  const std::string refused = absl::StrCat(dir_, "/refused");
  const std::string name = it->second.second;
  std::error_code ec;
  std::filesystem::create_directories(refused, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat("cannot create ", refused, ": ", ec.message()));
  }
  // The reason first: a crash between the two leaves the roll-out buffered (sent again and
  // refused again), never moved without it.
  const std::string note = absl::StrCat(refused, "/", name, ".reason.txt");
  if (absl::Status s = WriteFileDurably(absl::StrCat(refused, "/", kTmpPrefix, name), note,
                                        refused, absl::StrCat(reason, "\n"));
      !s.ok()) {
    return s;
  }
  const std::string from = absl::StrCat(dir_, "/", name);
  if (::rename(from.c_str(), absl::StrCat(refused, "/", name).c_str()) != 0) {
    return absl::InternalError(absl::StrCat("move ", from, " to ", refused, ": ",
                                            ErrnoText(errno)));
  }
  entries_.erase(it);
  ++set_aside_;
  if (absl::Status s = FsyncDirectory(refused); !s.ok()) return s;
  return FsyncDirectory(dir_);
}

int RolloutBuffer::set_aside() const {
  absl::MutexLock lock(&mu_);
  return set_aside_;
}

int64_t RolloutBuffer::size() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int64_t>(entries_.size());
}

int RolloutBuffer::quarantined() const {
  absl::MutexLock lock(&mu_);
  return quarantined_;
}

absl::Status UploadPumpOptions::Validate() const {
  if (batch_size < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("UploadPumpOptions.batch_size is ", batch_size, "; it must be >= 1"));
  }
  for (auto [name, d] :
       {std::pair<const char*, absl::Duration>{"upload_timeout", upload_timeout},
        {"initial_backoff", initial_backoff},
        {"max_backoff", max_backoff},
        {"idle_poll", idle_poll}}) {
    if (!(d > absl::ZeroDuration()) || d == absl::InfiniteDuration()) {
      return absl::InvalidArgumentError(absl::StrCat("UploadPumpOptions.", name, " is ",
                                                     absl::FormatDuration(d),
                                                     "; it must be finite and > 0"));
    }
  }
  if (initial_backoff > max_backoff) {
    return absl::InvalidArgumentError(absl::StrCat(
        "UploadPumpOptions.initial_backoff (", absl::FormatDuration(initial_backoff),
        ") exceeds max_backoff (", absl::FormatDuration(max_backoff), ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<UploadPump>> UploadPump::Create(RolloutBuffer* buffer,
                                                               RolloutSender* uploader,
                                                               Clock* clock,
                                                               const UploadPumpOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (buffer == nullptr || uploader == nullptr || clock == nullptr) {
    return absl::InvalidArgumentError("UploadPump::Create: buffer, uploader and clock are needed");
  }
  return std::unique_ptr<UploadPump>(new UploadPump(buffer, uploader, clock, options));
}

UploadPump::~UploadPump() { Stop(); }

absl::StatusOr<int> UploadPump::PumpOnce(absl::Time deadline) {
  absl::MutexLock pump_lock(&pump_mu_);
  std::vector<std::string> ids = buffer_->Ids();
  if (ids.size() > static_cast<size_t>(options_.batch_size)) ids.resize(options_.batch_size);
  std::vector<Rollout> batch;
  std::string load_error;
  std::string quarantine;
  for (const std::string& id : ids) {
    absl::StatusOr<Rollout> r = buffer_->Load(id);
    if (r.ok()) {
      batch.push_back(*std::move(r));
      continue;
    }
    load_error = std::string(r.status().message());
    // Unreadable, moved to corrupt/: said and counted (before, only kept as last_error, which
    // nothing printed, so a bridge ended "0 left" with files set aside without a word).
    if (absl::IsDataLoss(r.status())) {  // the buffer counts them (quarantined())
      quarantine = load_error;
      if (options_.log) options_.log(load_error);
    }
  }
  if (!load_error.empty()) {
    absl::MutexLock lock(&mu_);
    stats_.last_error = load_error;
    if (!quarantine.empty()) stats_.last_quarantine = quarantine;
  }
  if (batch.empty()) return 0;
  const absl::StatusOr<UploadOutcome> sent =
      uploader_->Upload(batch, std::min(clock_->Now() + options_.upload_timeout, deadline));
  if (!sent.ok()) {
    absl::MutexLock lock(&mu_);
    ++stats_.failed_attempts;
    stats_.last_error = std::string(sent.status().message());
    return sent.status();
  }
  // Acknowledged roll-outs leave the buffer; refused ones go to refused/ with the reason (before,
  // they were deleted too, and a learner that answered a full disk with a final error cost the
  // robot's data).
  // A roll-out whose file could not be removed or moved (a full or read-only disk) stays
  // buffered and is counted when that succeeds; the failure is an error, so the background loop
  // backs off instead of resending it at once (as it did for a refused one: a tight loop).
  int64_t uploaded = 0, refused = 0;
  std::string file_error, last_refusal;
  for (const Rollout& r : batch) {
    const auto why = sent->refused.find(r.id);
    const bool is_refused = why != sent->refused.end();
    const absl::Status s =
        is_refused ? buffer_->SetAside(r.id, why->second) : buffer_->Remove(r.id);
    if (!s.ok()) {
      file_error = std::string(s.message());
      continue;
    }
    if (is_refused) {
      ++refused;
      last_refusal = why->second;
    } else {
      ++uploaded;
    }
  }
  absl::MutexLock lock(&mu_);
  stats_.uploaded += uploaded;
  stats_.refused += refused;
  if (refused > 0) stats_.last_refusal = last_refusal;
  stats_.last_success = clock_->Now();
  if (!file_error.empty()) {
    ++stats_.failed_attempts;
    stats_.last_error = file_error;
    return absl::InternalError(
        absl::StrCat("the learner answered, but the buffer could not drop a roll-out: ",
                     file_error));
  }
  return static_cast<int>(batch.size());
}

void UploadPump::Start() {
  absl::MutexLock lock(&mu_);
  if (thread_.joinable() || stop_) return;
  thread_ = std::thread([this] {
    Loop();
    absl::MutexLock done(&mu_);
    loop_done_ = true;
  });
}

void UploadPump::Notify() {
  absl::MutexLock lock(&mu_);
  notified_ = true;
}

void UploadPump::Stop(absl::Duration give_up_after) {
  bool done = true;
  {
    absl::MutexLock lock(&mu_);
    stop_ = true;
    if (thread_.joinable()) {
      done = mu_.AwaitWithTimeout(absl::Condition(&loop_done_), give_up_after);
    }
  }
  // Its Upload() returns and the loop sees stop_. An interrupt that comes before the upload
  // waits is not the upload's, so it is repeated until the thread has left.
  while (!done) {
    uploader_->Interrupt();
    absl::MutexLock lock(&mu_);
    done = mu_.AwaitWithTimeout(absl::Condition(&loop_done_), absl::Milliseconds(10));
  }
  if (thread_.joinable()) thread_.join();
}

UploadStats UploadPump::stats() const {
  absl::MutexLock lock(&mu_);
  return stats_;
}

void UploadPump::Loop() {
  absl::Duration backoff = options_.initial_backoff;
  for (;;) {
    {
      absl::MutexLock lock(&mu_);
      if (stop_) return;
      notified_ = false;
    }
    const absl::StatusOr<int> n = PumpOnce();
    absl::Duration wait;
    bool wake_on_notify = true;
    if (!n.ok()) {
      // The learner is away: new roll-outs must not cut the backoff short.
      wait = backoff;
      backoff = std::min(backoff * 2, options_.max_backoff);
      wake_on_notify = false;
    } else {
      backoff = options_.initial_backoff;
      wait = (*n > 0 && buffer_->size() > 0) ? absl::ZeroDuration() : options_.idle_poll;
    }
    // Real-time waits: this thread paces network retries, not the control loop.
    absl::MutexLock lock(&mu_);
    auto wake = [this, wake_on_notify]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      return stop_ || (wake_on_notify && notified_);
    };
    if (wait > absl::ZeroDuration()) mu_.AwaitWithTimeout(absl::Condition(&wake), wait);
  }
}

}  // namespace reps
