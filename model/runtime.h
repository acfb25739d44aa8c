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

#include <string>

namespace rdvo::model {

// Returns true when the settings were applied (false: RDVO_MALLOC=default, or not glibc).
bool ConfigureAllocator();

// ATen's CPU capability (the ISA its own kernels — pointwise, norms, reductions, Adam — dispatch to):
// Debian's libtorch defaults to AVX2 even on AVX-512 machines. For a bf16 run (`bf16` true) on a CPU with
// AVX-512 (F, BW, VL, DQ) and ATEN_CPU_CAPABILITY unset, this sets it to avx512 for this process: measured
// +6-9 % bf16 inference frames/s and ~3 % bf16 training (ATen's bf16 kernels vectorise the conversions
// with AVX-512), while fp32 did not change beyond noise, so fp32 runs keep ATen's default (BENCHMARKS.md
// "Mixed precision"). ATen reads the variable once; it is removed again afterwards, so child processes
// (the Python references of `rdvo bench`) see the user's environment. Call before the first tensor op.
// Returns what is in use: "avx512 (set by rdvo)", "<value> (ATEN_CPU_CAPABILITY)" when the user set it, or
// "ATen's default (avx2 where the CPU has it)".
std::string ConfigureCpuCapability(bool bf16);
// What the last ConfigureCpuCapability returned ("" before any call): for reports and metrics.
std::string CpuCapabilityReport();

}  // namespace rdvo::model
