#include "server/learner/malloc_tuning.h"

#include "absl/strings/str_cat.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace reps {

absl::Status KeepFreedMemoryForReuse(int64_t retain_mib) {
  if (retain_mib < 0 || retain_mib > kMaxMallocRetainMib) {
    return absl::InvalidArgumentError(absl::StrCat("malloc_retain_mib must be in [0, ",
                                                   kMaxMallocRetainMib, "] (MiB), got ",
                                                   retain_mib));
  }
  if (retain_mib == 0) return absl::OkStatus();
#if defined(__GLIBC__)
  // 32 MiB is HEAP_MAX_SIZE / 2 on 64-bit glibc, the largest value mallopt accepts.
  constexpr int kMmapThreshold = 32 << 20;
  const int trim = static_cast<int>(retain_mib << 20);  // < 2^31: mallopt takes an int
  if (mallopt(M_MMAP_THRESHOLD, kMmapThreshold) != 1 || mallopt(M_TRIM_THRESHOLD, trim) != 1) {
    return absl::InternalError(absl::StrCat(
        "mallopt refused M_MMAP_THRESHOLD = ", kMmapThreshold, " or M_TRIM_THRESHOLD = ", trim));
  }
  return absl::OkStatus();
#else
  return absl::UnimplementedError(
      "malloc_retain_mib: only glibc's malloc is tuned; this C library keeps its defaults");
#endif
}

}  // namespace reps
