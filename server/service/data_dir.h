// The server's data directory: created if missing (mode 0700 for what is created) and held by
// one reps-server at a time. A second server on the same directory would serve a stale copy of
// the store and fight the first over policy versions (measured: it retried "policy version 2
// ALREADY_EXISTS" forever), so the directory is locked with flock(2) on <dir>/LOCK for the
// server's lifetime; the lock goes with the process, so a crash (kill -9) never leaves it
// held. No gRPC here.
#ifndef REPS_SERVER_SERVICE_DATA_DIR_H_
#define REPS_SERVER_SERVICE_DATA_DIR_H_

#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace reps {

// mkdir -p with mode 0700 for created directories. FailedPrecondition names the directory
// ("data_dir: cannot create '<path>': <errno text>", "... is not a directory").
absl::Status MakeDirs(const std::string& path);

class DataDirLock {
 public:
  // Creates `dir` (MakeDirs) and locks it. FailedPrecondition when another process holds it
  // ("data_dir '<dir>' is in use by another reps-server (pid <p>) ..."), or when the lock file
  // cannot be created there (an unwritable directory: the errno text and the path).
  static absl::StatusOr<DataDirLock> Acquire(const std::string& dir);

  DataDirLock(DataDirLock&& other) noexcept;
  DataDirLock& operator=(DataDirLock&& other) noexcept;
  DataDirLock(const DataDirLock&) = delete;
  DataDirLock& operator=(const DataDirLock&) = delete;
  ~DataDirLock();  // releases the lock (the file stays)

  const std::string& path() const { return path_; }  // <dir>/LOCK

 private:
  DataDirLock(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  int fd_ = -1;
  std::string path_;
};

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_DATA_DIR_H_
