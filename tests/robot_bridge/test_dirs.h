// Scratch directories for the robot bridge's tests: a fresh path under gtest's TempDir() per
// call, unique within and across processes, removed with everything in it when the test program
// exits normally. (Until 2026-12-24 the tests left every one in /tmp: about 35 per run.)
#ifndef REPS_TESTS_ROBOT_BRIDGE_TEST_DIRS_H_
#define REPS_TESTS_ROBOT_BRIDGE_TEST_DIRS_H_

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <mutex>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

namespace reps {
namespace testing_util {

// The path TempDir()/<prefix>_<name>_<pid>_<n>, not created (removed if it exists), and
// registered for removal at exit.
inline std::string FreshTestDir(const std::string& prefix, const std::string& name) {
  struct Made {
    std::mutex mu;
    std::vector<std::string> dirs;
    ~Made() {
      for (const std::string& d : dirs) {
        std::error_code ignored;  // a test may have removed it already
        std::filesystem::remove_all(d, ignored);
      }
    }
  };
  static Made made;  // one per program (an inline function's static), destroyed at exit
  static std::atomic<int> counter{0};
  const std::string dir =
      absl::StrCat(::testing::TempDir(), "/", prefix, "_", name, "_", getpid(), "_", counter++);
  std::filesystem::remove_all(dir);
  std::lock_guard<std::mutex> lock(made.mu);
  made.dirs.push_back(dir);
  return dir;
}

}  // namespace testing_util
}  // namespace reps

#endif  // REPS_TESTS_ROBOT_BRIDGE_TEST_DIRS_H_
