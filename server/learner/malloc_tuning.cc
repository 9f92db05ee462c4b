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
  // No mmap'ed blocks at all (M_MMAP_MAX 0): a block from mmap is unmapped when freed, so the
  // next one of its size faults in afresh; at n = 20000 the design alone is 37 MB, above the
  // largest threshold glibc accepts (32 MiB). Every block then comes from the heap and is
  // reused; the top of the heap is returned to the kernel only beyond `retain_mib`.
  const int trim = static_cast<int>(retain_mib << 20);  // < 2^31: mallopt takes an int
  if (mallopt(M_MMAP_MAX, 0) != 1 || mallopt(M_TRIM_THRESHOLD, trim) != 1) {
    return absl::InternalError(
        absl::StrCat("mallopt refused M_MMAP_MAX = 0 or M_TRIM_THRESHOLD = ", trim));
  }
  return absl::OkStatus();
#else
  return absl::UnimplementedError(
      "malloc_retain_mib: only glibc's malloc is tuned; this C library keeps its defaults");
#endif
}

}  // namespace reps
