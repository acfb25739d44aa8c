// Process-wide runtime settings that make LibTorch training and inference fast on CPU.
//
// ConfigureAllocator(): glibc's malloc serves every request above its mmap threshold (at most 32 MB,
// dynamically raised from 128 kB) with a fresh mmap and returns it with munmap on free, and trims the
// heap top above 128 kB. A training step allocates and frees the same large buffers again and again
// (activations, gradients, oneDNN's per-call weight reorders: 75 MB for the paper net's deepest
// ConvLSTM), so every step page-faults its whole working set back in; on the project VM a page fault
// costs several microseconds and the deepest paper ConvLSTM's forward+backward took 1020 ms instead of
// 51 ms (BENCHMARKS.md). Keeping freed memory in the heap (M_MMAP_MAX = 0: no mmap'ed chunks, huge
// M_TRIM_THRESHOLD: no trimming) makes the second and later steps reuse resident pages. The cost: the
// peak working set stays resident (peak RSS is unchanged; RSS no longer shrinks after a peak).
// Environment RDVO_MALLOC=default skips it (for comparisons). Idempotent; call before the first
// large allocation (apps/main.cc does).
#pragma once

namespace rdvo::model {

// Returns true when the settings were applied (false: RDVO_MALLOC=default, or not glibc).
bool ConfigureAllocator();

}  // namespace rdvo::model
