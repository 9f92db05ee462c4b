// DataDirLock: one holder at a time (a second Acquire on the same directory is refused, with
// the holder's pid), released when the holder goes (destruction, or a child that exits without
// cleaning up), created directories, and a lock file that cannot be created named with its
// errno text.
#include "server/service/data_dir.h"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/service/test_util.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using testing_util::TempDir;

TEST(DataDirLockTest, OneHolderAtATimeAndReleasedWithIt) {
  TempDir tmp;
  const std::string dir = tmp.File("a/b/data");  // created, parents included
  {
    absl::StatusOr<DataDirLock> first = DataDirLock::Acquire(dir);
    ASSERT_TRUE(first.ok()) << first.status();
    EXPECT_EQ(first->path(), dir + "/LOCK");
    struct stat st;
    ASSERT_EQ(stat(dir.c_str(), &st), 0);
    EXPECT_TRUE(S_ISDIR(st.st_mode));

    absl::StatusOr<DataDirLock> second = DataDirLock::Acquire(dir);
    ASSERT_FALSE(second.ok());
    EXPECT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(second.status().message(),
                HasSubstr(absl::StrCat("data_dir '", dir,
                                       "' is in use by another reps-server (pid ", getpid(),
                                       ")")));
    // A moved lock is still the one lock.
    DataDirLock moved = *std::move(first);
    EXPECT_FALSE(DataDirLock::Acquire(dir).ok());
  }
  EXPECT_TRUE(DataDirLock::Acquire(dir).ok());  // released with its holder
}

TEST(DataDirLockTest, AHolderThatDiesWithoutCleaningUpReleasesIt) {
  TempDir tmp;
  const std::string dir = tmp.File("data");
  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(ready[0]);
    absl::StatusOr<DataDirLock> lock = DataDirLock::Acquire(dir);
    const char c = lock.ok() ? 'y' : 'n';
    if (write(ready[1], &c, 1) != 1 || c != 'y') _exit(2);
    pause();  // until killed: no destructor runs
    _exit(0);
  }
  close(ready[1]);  // a child that dies early ends the read below with 0 bytes
  // However the checks below end, the child goes (a failed ASSERT must not leave it paused,
  // holding ctest's output pipe).
  struct Reaper {
    pid_t pid;
    bool reaped = false;
    void Kill() {
      if (reaped) return;
      kill(pid, SIGKILL);
      int status = 0;
      waitpid(pid, &status, 0);
      reaped = true;
    }
    ~Reaper() { Kill(); }
  } reaper{child};
  char c = 0;
  ASSERT_EQ(read(ready[0], &c, 1), 1);
  close(ready[0]);
  ASSERT_EQ(c, 'y');
  absl::StatusOr<DataDirLock> busy = DataDirLock::Acquire(dir);
  ASSERT_FALSE(busy.ok());
  EXPECT_THAT(busy.status().message(), HasSubstr(absl::StrCat("(pid ", child, ")")));
  reaper.Kill();
  EXPECT_TRUE(DataDirLock::Acquire(dir).ok());
}

TEST(DataDirLockTest, NamesWhatCannotBeCreated) {
  TempDir tmp;
  const std::string file = tmp.File("plain");
  std::FILE* f = std::fopen(file.c_str(), "w");
  ASSERT_NE(f, nullptr);
  std::fclose(f);
  absl::StatusOr<DataDirLock> lock = DataDirLock::Acquire(file);
  ASSERT_FALSE(lock.ok());
  EXPECT_THAT(lock.status().message(), HasSubstr(absl::StrCat("'", file, "' is not a directory")));
  // The lock file cannot be opened (here a directory in its place, which root cannot write
  // either): the path and the errno text.
  const std::string odd = tmp.File("odd");
  ASSERT_EQ(mkdir(odd.c_str(), 0700), 0);
  ASSERT_EQ(mkdir((odd + "/LOCK").c_str(), 0700), 0);
  lock = DataDirLock::Acquire(odd);
  ASSERT_FALSE(lock.ok());
  EXPECT_THAT(lock.status().message(),
              HasSubstr(absl::StrCat("cannot create '", odd, "/LOCK': Is a directory")));
}

}  // namespace
}  // namespace reps
