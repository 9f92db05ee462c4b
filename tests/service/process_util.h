// Child processes for the cross-process tests of the client binaries: a started program with
// its output in files (killed on destruction), a server started on a loopback port that reports
// its address through --port_file, and a run-to-completion helper with a bounded wait. Every
// wait is bounded (a guard against hangs, not a timing assertion).
#ifndef REPS_TESTS_SERVICE_PROCESS_UTIL_H_
#define REPS_TESTS_SERVICE_PROCESS_UTIL_H_

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace reps {
namespace testing_util {

inline std::string ReadFileOrEmpty(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A program running as a child process, stdout and stderr redirected to files; SIGKILLed (in
// its own process group) on destruction if still running.
class ChildProcess {
 public:
  ChildProcess(std::vector<std::string> argv, const std::string& out_file,
               const std::string& err_file, std::vector<std::string> env = {})
      : out_file_(out_file), err_file_(err_file) {
    pid_ = fork();
    if (pid_ == 0) {
      setpgid(0, 0);
      const int out = open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int err = open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int in = open("/dev/null", O_RDONLY);
      if (out >= 0) dup2(out, STDOUT_FILENO);
      if (err >= 0) dup2(err, STDERR_FILENO);
      if (in >= 0) dup2(in, STDIN_FILENO);
      for (std::string& e : env) putenv(e.data());
      std::vector<char*> args;
      for (std::string& a : argv) args.push_back(a.data());
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
  }
  ~ChildProcess() {
    if (running()) {
      kill(-pid_, SIGKILL);
      kill(pid_, SIGKILL);
      Wait(absl::Seconds(30));
    }
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  bool running() {
    if (exited_) return false;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      exited_ = true;
      status_ = status;
      return false;
    }
    return true;
  }
  void Signal(int sig) { kill(pid_, sig); }
  // The wait status after the exit, or -1 if it did not exit within `timeout`.
  int Wait(absl::Duration timeout) {
    const absl::Time end = absl::Now() + timeout;
    while (running()) {
      if (absl::Now() > end) return -1;
      absl::SleepFor(absl::Milliseconds(5));
    }
    return status_;
  }
  // The exit code, or -1 (still running after timeout / killed by a signal).
  int ExitCode(absl::Duration timeout) {
    const int s = Wait(timeout);
    return s >= 0 && WIFEXITED(s) ? WEXITSTATUS(s) : -1;
  }
  std::string out() const { return ReadFileOrEmpty(out_file_); }
  std::string err() const { return ReadFileOrEmpty(err_file_); }

 private:
  std::string out_file_;
  std::string err_file_;
  pid_t pid_ = -1;
  bool exited_ = false;
  int status_ = 0;
};

// reps-server (or the fake-learner server) on a loopback port: `args` plus --port_file.
class ServerChild {
 public:
  ServerChild(const std::string& binary, const std::string& dir, std::vector<std::string> args,
              const std::string& tag, std::vector<std::string> env = {}) {
    port_file_ = absl::StrCat(dir, "/", tag, ".port");
    std::remove(port_file_.c_str());
    args.insert(args.begin(), binary);
    args.push_back(absl::StrCat("--port_file=", port_file_));
    child_ = std::make_unique<ChildProcess>(args, absl::StrCat(dir, "/", tag, ".out"),
                                            absl::StrCat(dir, "/", tag, ".log"), std::move(env));
  }
  // Waits for the port file; false if the server exited first or took over `timeout`.
  bool WaitListening(absl::Duration timeout = absl::Seconds(60)) {
    const absl::Time end = absl::Now() + timeout;
    while (absl::Now() < end) {
      const std::string text = ReadFileOrEmpty(port_file_);
      const std::size_t at = text.find("grpc=");
      if (at != std::string::npos && text.find('\n', at) != std::string::npos) {
        address_ = text.substr(at + 5, text.find('\n', at) - at - 5);
        return true;
      }
      if (!child_->running()) return false;
      absl::SleepFor(absl::Milliseconds(5));
    }
    return false;
  }
  const std::string& address() const { return address_; }
  std::string port() const { return address_.substr(address_.rfind(':') + 1); }
  ChildProcess& process() { return *child_; }
  std::string log() const { return child_->err(); }

 private:
  std::string port_file_;
  std::string address_;
  std::unique_ptr<ChildProcess> child_;
};

struct CommandResult {
  int exit_code = -1;  // -1: did not finish within the timeout (then killed)
  std::string out;
  std::string err;
};

// Runs a program to completion (bounded), capturing its output.
inline CommandResult RunCommand(std::vector<std::string> argv, const std::string& dir,
                                absl::Duration timeout = absl::Seconds(120),
                                std::vector<std::string> env = {}) {
  static int counter = 0;
  ++counter;
  ChildProcess p(std::move(argv), absl::StrCat(dir, "/cmd", counter, ".out"),
                 absl::StrCat(dir, "/cmd", counter, ".err"), std::move(env));
  CommandResult r;
  r.exit_code = p.ExitCode(timeout);
  r.out = p.out();
  r.err = p.err();
  return r;
}

}  // namespace testing_util
}  // namespace reps

#endif  // REPS_TESTS_SERVICE_PROCESS_UTIL_H_
