#include "server/learner/malloc_tuning.h"

#include <cstdlib>
#include <cstring>
#include <thread>

#include "gtest/gtest.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace reps {
namespace {

TEST(MallocTuningTest, RejectsOutOfRangeValuesByName) {
  for (int64_t bad : {int64_t{-1}, kMaxMallocRetainMib + 1}) {
    const absl::Status s = KeepFreedMemoryForReuse(bad);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(s.message().find("malloc_retain_mib"), absl::string_view::npos) << s;
    EXPECT_NE(s.message().find(std::to_string(bad)), absl::string_view::npos) << s;
  }
  EXPECT_TRUE(KeepFreedMemoryForReuse(0).ok());  // glibc's defaults: nothing changed
}

#if defined(__GLIBC__)
// With glibc's defaults an 8 MiB block is mmap'ed (the threshold is 128 KiB until a free of a
// larger mmap'ed block raises it, to at most 32 MiB) and a 64 MiB one always; after the tuning
// both come from the heap: the number of mmap'ed blocks does not grow while they are held.
TEST(MallocTuningTest, LargeBlocksComeFromTheHeapAfterTuning) {
  ASSERT_TRUE(KeepFreedMemoryForReuse(kDefaultMallocRetainMib).ok());
  for (std::size_t mib : {8u, 64u}) {
    const std::size_t bytes = mib << 20;
    const std::size_t mapped_before = mallinfo2().hblks;
    char* block = static_cast<char*>(std::malloc(bytes));
    ASSERT_NE(block, nullptr);
    std::memset(block, 1, bytes);
    EXPECT_EQ(mallinfo2().hblks, mapped_before) << "the " << mib << " MiB block was mmap'ed";
    std::free(block);
    // Freed, it stays with the process for the next one (the heap top is trimmed only beyond
    // the retained amount): the arena holds at least that much free memory.
    EXPECT_GE(mallinfo2().fordblks, bytes) << mib << " MiB";
  }
}

// The service runs updates on learner threads, whose arenas' heaps are at most 64 MiB; with
// mmap off a larger block must still be served (glibc retries in the main arena).
TEST(MallocTuningTest, ThreadsStillGetBlocksLargerThanAnArenaHeap) {
  ASSERT_TRUE(KeepFreedMemoryForReuse(kDefaultMallocRetainMib).ok());
  bool ok = false;
  std::thread worker([&ok] {
    constexpr std::size_t kBytes = 200u << 20;
    char* block = static_cast<char*>(std::malloc(kBytes));
    if (block == nullptr) return;
    std::memset(block, 1, kBytes);
    ok = block[kBytes - 1] == 1;
    std::free(block);
  });
  worker.join();
  EXPECT_TRUE(ok) << "a 200 MiB block on a thread";
}
#endif

}  // namespace
}  // namespace reps
