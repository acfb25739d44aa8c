// ConfigureAllocator: what glibc's malloc does with a large block before and after, read from glibc's own
// accounting (mallinfo2): by default a 48 MB block (above glibc's largest dynamic mmap threshold, 32 MB)
// is a fresh mmap returned on free; configured, it comes from the heap, stays there after free and is
// reused by the next block of that size. RDVO_MALLOC=default leaves the default alone.
#include "model/runtime.h"

#include "model/precision.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace rdvo::model {
namespace {

#if defined(__GLIBC__)
constexpr size_t kBlock = size_t{48} << 20;

// Keeps the compiler from eliding a malloc/free pair.
void* volatile g_sink = nullptr;

struct Observed {
  size_t mmapped_blocks_during = 0, mmapped_blocks_after = 0;  // mallinfo2().hblks with the block held / freed
  size_t heap_during = 0, heap_after = 0;                      // mallinfo2().arena (main-arena sbrk bytes)
};

Observed AllocateAndFree() {
  Observed o;
  void* p = std::malloc(kBlock);
  EXPECT_NE(p, nullptr);
  std::memset(p, 1, kBlock);
  g_sink = p;
  const struct mallinfo2 during = mallinfo2();
  std::free(g_sink);
  const struct mallinfo2 after = mallinfo2();
  o.mmapped_blocks_during = during.hblks;
  o.mmapped_blocks_after = after.hblks;
  o.heap_during = during.arena;
  o.heap_after = after.arena;
  return o;
}

// One test: the settings are process-wide, so the order (default first) matters.
TEST(Runtime, LargeBlocksStayInTheHeapOnlyWhenConfigured) {
  // Default glibc: the block is its own mmap, unmapped on free.
  const size_t mmapped_before = mallinfo2().hblks;
  const Observed def = AllocateAndFree();
  EXPECT_EQ(def.mmapped_blocks_during, mmapped_before + 1);
  EXPECT_EQ(def.mmapped_blocks_after, mmapped_before);

  // RDVO_MALLOC=default: nothing changes.
  ::setenv("RDVO_MALLOC", "default", 1);
  EXPECT_FALSE(ConfigureAllocator());
  const Observed skipped = AllocateAndFree();
  EXPECT_EQ(skipped.mmapped_blocks_during, mmapped_before + 1);
  ::unsetenv("RDVO_MALLOC");

  // Configured: no mmap; the heap grows by at least the block and keeps it after free (no trimming), and a
  // second block of the same size reuses it (the heap does not grow again).
  ASSERT_TRUE(ConfigureAllocator());
  const size_t heap_before = mallinfo2().arena;
  const Observed first = AllocateAndFree();
  EXPECT_EQ(first.mmapped_blocks_during, mmapped_before);
  EXPECT_GE(first.heap_during, heap_before + kBlock);
  EXPECT_GE(first.heap_after, heap_before + kBlock);
  const Observed second = AllocateAndFree();
  EXPECT_EQ(second.mmapped_blocks_during, mmapped_before);
  EXPECT_EQ(second.heap_during, first.heap_during);
  EXPECT_EQ(second.heap_after, first.heap_after);
  // Idempotent.
  EXPECT_TRUE(ConfigureAllocator());
}
#else
TEST(Runtime, NotGlibc) { EXPECT_FALSE(ConfigureAllocator()); }
#endif

}  // namespace
TEST(Runtime, CpuCapabilityIsSetForBf16OnlyAndTheEnvironmentIsRestored) {
  unsetenv("ATEN_CPU_CAPABILITY");
  const std::string fp32 = ConfigureCpuCapability(false);
  EXPECT_EQ(fp32, "ATen's default (avx2 where the CPU has it)");
  EXPECT_EQ(std::getenv("ATEN_CPU_CAPABILITY"), nullptr);
  const std::string bf16 = ConfigureCpuCapability(true);
  EXPECT_EQ(bf16, DetectBf16Isa() == Bf16Isa::kNone ? fp32 : std::string("avx512 (set by rdvo)"));
  EXPECT_EQ(std::getenv("ATEN_CPU_CAPABILITY"), nullptr) << "children must see the user's environment";
  EXPECT_EQ(CpuCapabilityReport(), bf16);
  setenv("ATEN_CPU_CAPABILITY", "avx2", 1);  // the user's choice wins and stays
  EXPECT_EQ(ConfigureCpuCapability(true), "avx2 (ATEN_CPU_CAPABILITY)");
  EXPECT_STREQ(std::getenv("ATEN_CPU_CAPABILITY"), "avx2");
  unsetenv("ATEN_CPU_CAPABILITY");
}

}  // namespace rdvo::model
