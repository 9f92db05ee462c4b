#include "server/service/logging.h"

#include <unistd.h>

#include <cstring>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace reps {
namespace {

absl::Mutex log_mu(absl::kConstInit);
std::function<void(const std::string&)>* log_sink ABSL_GUARDED_BY(log_mu) = nullptr;

const char* Basename(const char* path) {
  const char* slash = std::strrchr(path, '/');
  return slash != nullptr ? slash + 1 : path;
}

}  // namespace

void LogLine(LogLevel level, const char* file, int line, const std::string& message) {
  const char tag = level == LogLevel::kInfo ? 'I' : level == LogLevel::kWarning ? 'W' : 'E';
  std::string text =
      absl::StrCat(absl::FormatTime("%Y-%m-%dT%H:%M:%E3SZ", absl::Now(), absl::UTCTimeZone()), " ",
                   std::string(1, tag), " ", Basename(file), ":", line, "] ", message, "\n");
  absl::MutexLock lock(&log_mu);
  if (log_sink != nullptr) {
    (*log_sink)(text);
    return;
  }
  const char* p = text.data();
  std::size_t left = text.size();
  while (left > 0) {
    const ssize_t n = write(STDERR_FILENO, p, left);
    if (n <= 0) break;  // nowhere to report a failing stderr
    p += n;
    left -= static_cast<std::size_t>(n);
  }
}

void SetLogSink(std::function<void(const std::string& line)> sink) {
  absl::MutexLock lock(&log_mu);
  delete log_sink;
  log_sink = sink ? new std::function<void(const std::string&)>(std::move(sink)) : nullptr;
}

}  // namespace reps
