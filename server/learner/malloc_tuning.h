// Process-wide glibc malloc settings for programs that run learner updates (reps-server,
// reps-experiment, bench_learner). An update allocates and frees matrices of several MiB (the
// n x k design, the V features of every window state, the dual's weighted rows) many times.
// With glibc's defaults, blocks above 128 KiB are mmap'ed and unmapped again, and the freed
// top of the heap is returned to the kernel, so every update faults the same pages back in,
// zero-filled by the kernel: measured 2026-12-18, BM_Update/1500/500 took 208 ms with the
// defaults and 114-122 ms with these settings (the difference was page faults, in perf).
// Call once from main(), before starting threads; not a library side effect.
#ifndef REPS_SERVER_LEARNER_MALLOC_TUNING_H_
#define REPS_SERVER_LEARNER_MALLOC_TUNING_H_

#include <cstdint>

#include "absl/status/status.h"

namespace reps {

// Keeps up to `retain_mib` MiB of freed memory mapped for reuse (M_TRIM_THRESHOLD) and serves
// blocks up to 32 MiB, glibc's largest allowed threshold, from the heap (M_MMAP_THRESHOLD).
// retain_mib = 0 leaves glibc's defaults untouched. The cost is resident memory: a process may
// keep up to retain_mib MiB more than it uses. InvalidArgument outside [0, kMaxMallocRetainMib];
// Unimplemented (and nothing changed) on a C library other than glibc.
absl::Status KeepFreedMemoryForReuse(int64_t retain_mib);

// The default of the binaries' --malloc_retain_mib flags, and the largest value (mallopt
// takes an int number of bytes).
inline constexpr int64_t kDefaultMallocRetainMib = 1024;
inline constexpr int64_t kMaxMallocRetainMib = 2047;

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_MALLOC_TUNING_H_
