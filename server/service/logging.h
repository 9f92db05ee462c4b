// The service's one logging path: timestamped lines on stderr (UTC, millisecond resolution),
// "2024-05-01T12:00:00.123Z I experiment_manager.cc:120] message". Levels: I(nfo), W(arning),
// E(rror). Thread-safe: each line is written with one write(2) under a mutex, so lines from
// different threads never interleave. A sink can be installed for tests.
#ifndef REPS_SERVER_SERVICE_LOGGING_H_
#define REPS_SERVER_SERVICE_LOGGING_H_

#include <functional>
#include <sstream>
#include <string>

namespace reps {

enum class LogLevel { kInfo, kWarning, kError };

// Writes one line (the message must not end with a newline; one is added).
void LogLine(LogLevel level, const char* file, int line, const std::string& message);

// Replaces stderr as the destination (nullptr restores stderr). For tests.
void SetLogSink(std::function<void(const std::string& line)> sink);

namespace logging_internal {
// Collects a streamed message and logs it on destruction.
class LogMessage {
 public:
  LogMessage(LogLevel level, const char* file, int line) : level_(level), file_(file), line_(line) {}
  ~LogMessage() { LogLine(level_, file_, line_, stream_.str()); }
  std::ostream& stream() { return stream_; }

 private:
  LogLevel level_;
  const char* file_;
  int line_;
  std::ostringstream stream_;
};
}  // namespace logging_internal

}  // namespace reps

// REPS_LOG(INFO) << "text " << value;  (INFO, WARNING or ERROR)
#define REPS_LOG(severity) REPS_LOG_##severity
#define REPS_LOG_INFO \
  ::reps::logging_internal::LogMessage(::reps::LogLevel::kInfo, __FILE__, __LINE__).stream()
#define REPS_LOG_WARNING \
  ::reps::logging_internal::LogMessage(::reps::LogLevel::kWarning, __FILE__, __LINE__).stream()
#define REPS_LOG_ERROR \
  ::reps::logging_internal::LogMessage(::reps::LogLevel::kError, __FILE__, __LINE__).stream()

#endif  // REPS_SERVER_SERVICE_LOGGING_H_
