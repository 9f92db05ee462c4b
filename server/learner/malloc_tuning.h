// Process-wide glibc malloc settings for programs that run learner updates (reps-server,
// reps-experiment, bench_learner). An update allocates and frees matrices of several MiB (the
// n x k design, the V features of every window state, the dual's weighted rows) many times.
// With glibc's defaults, blocks above 128 KiB are mmap'ed and unmapped again, and the freed
// top of the heap is returned to the kernel, so every update faults the same pages back in,
// zero-filled by the kernel (perf showed it as page faults). Measured 2026-12-18, same build:
// BM_Update/1500/500 131 ms with glibc's defaults, 79 ms with these settings; /20000/500
// 1608 ms and 862 ms. A 32 MiB mmap threshold alone was not enough at n = 20000 (2.7 s against
// 1.26 s in an earlier build): the 37 MB design stays above it.
// Call once from main(), before starting threads; not a library side effect.
#ifndef REPS_SERVER_LEARNER_MALLOC_TUNING_H_
#define REPS_SERVER_LEARNER_MALLOC_TUNING_H_

#include <cstdint>

#include "absl/status/status.h"

namespace reps {

// Serves every block from the heap instead of mmap (M_MMAP_MAX = 0) and keeps up to
// `retain_mib` MiB of freed memory at the heap's top for reuse (M_TRIM_THRESHOLD).
// retain_mib = 0 leaves glibc's defaults untouched. The cost is resident memory: a process
// keeps about its peak use (freed blocks inside the heap are reused, not returned) plus up to
// retain_mib MiB. InvalidArgument outside [0, kMaxMallocRetainMib]; Unimplemented (and nothing
// changed) on a C library other than glibc.
absl::Status KeepFreedMemoryForReuse(int64_t retain_mib);

// The default of the binaries' --malloc_retain_mib flags, and the largest value (mallopt
// takes an int number of bytes).
inline constexpr int64_t kDefaultMallocRetainMib = 1024;
inline constexpr int64_t kMaxMallocRetainMib = 2047;
// The flags' help text, one for every binary that has the flag.
inline constexpr char kMallocRetainMibHelp[] =
    "glibc malloc: serve every block from the heap, not mmap, and keep up to this many MiB of "
    "freed memory for reuse instead of returning it to the kernel; each update then reuses its "
    "pages instead of faulting them in afresh (with the defaults an update took 1.7-1.9 times "
    "as long, measured). The cost: resident memory stays near its peak, plus up to this much. "
    "0: glibc's defaults.";

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_MALLOC_TUNING_H_
