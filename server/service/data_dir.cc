#include "server/service/data_dir.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/ascii.h"

namespace reps {

absl::Status MakeDirs(const std::string& path) {
  std::string partial;
  for (std::size_t i = 0; i <= path.size(); ++i) {
    if (i == path.size() || (path[i] == '/' && i > 0)) {
      partial = path.substr(0, i);
      if (mkdir(partial.c_str(), 0700) != 0 && errno != EEXIST) {
        return absl::FailedPreconditionError(
            absl::StrCat("data_dir: cannot create '", partial, "': ", std::strerror(errno)));
      }
    }
  }
  struct stat st;
  if (stat(path.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) {
    return absl::FailedPreconditionError(absl::StrCat("data_dir: '", path, "' is not a directory"));
  }
  return absl::OkStatus();
}

absl::StatusOr<DataDirLock> DataDirLock::Acquire(const std::string& dir) {
  if (absl::Status s = MakeDirs(dir); !s.ok()) return s;
  std::string path = absl::StrCat(dir, "/LOCK");
  const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "data_dir: cannot create '", path, "': ", std::strerror(errno),
        " (the server needs to write its store in --data_dir)"));
  }
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    std::string holder;
    char buf[32] = {};
    if (pread(fd, buf, sizeof(buf) - 1, 0) > 0) {
      holder = absl::StrCat(" (pid ", absl::StripAsciiWhitespace(buf), ")");
    }
    close(fd);
    if (err == EWOULDBLOCK) {
      return absl::FailedPreconditionError(absl::StrCat(
          "data_dir '", dir, "' is in use by another reps-server", holder,
          "; stop it, or give this one another --data_dir"));
    }
    return absl::FailedPreconditionError(
        absl::StrCat("data_dir: cannot lock '", path, "': ", std::strerror(err)));
  }
  // The holder's pid, for the message above (advisory: the lock itself is what counts).
  const std::string pid = absl::StrCat(getpid(), "\n");
  if (ftruncate(fd, 0) != 0 || pwrite(fd, pid.data(), pid.size(), 0) < 0) {
    // Not fatal: the lock is held; only the message of a second server loses the pid.
  }
  return DataDirLock(fd, std::move(path));
}

DataDirLock::DataDirLock(DataDirLock&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)), path_(std::move(other.path_)) {}

DataDirLock& DataDirLock::operator=(DataDirLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) close(fd_);
    fd_ = std::exchange(other.fd_, -1);
    path_ = std::move(other.path_);
  }
  return *this;
}

DataDirLock::~DataDirLock() {
  if (fd_ >= 0) close(fd_);  // closing the last descriptor releases the flock
}

}  // namespace reps
