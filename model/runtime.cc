#include "model/runtime.h"

#include <ATen/ATen.h>

#include <cstdlib>
#include <cstring>

#include "model/precision.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace rdvo::model {

bool ConfigureAllocator() {
  const char* env = std::getenv("RDVO_MALLOC");
  if (env != nullptr && std::strcmp(env, "default") == 0) return false;
#if defined(__GLIBC__)
  // Order matters: the mmap threshold must not be re-lowered later by glibc's dynamic adjustment,
  // which setting any of these options disables.
  bool ok = mallopt(M_MMAP_MAX, 0) == 1;
  ok = mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 && ok;  // int argument: 1 GiB of free heap top kept
  ok = mallopt(M_TOP_PAD, 64 << 20) == 1 && ok;        // grow the heap in 64 MB steps
  return ok;
#else
  return false;
#endif
}

namespace {
std::string& Report() {
  static std::string report;
  return report;
}
}  // namespace

std::string CpuCapabilityReport() { return Report(); }

std::string ConfigureCpuCapability(bool bf16) {
  const char* env = std::getenv("ATEN_CPU_CAPABILITY");
  const std::string given = env == nullptr ? "" : env;
  const bool set = bf16 && given.empty() && DetectBf16Isa() != Bf16Isa::kNone;
  if (set) {
    setenv("ATEN_CPU_CAPABILITY", "avx512", 1);
    // ATen reads the variable at its first dispatched kernel and keeps the result (DispatchStub.cpp; the
    // function itself is not exported by Debian's libtorch): one tiny kernel makes it read it now.
    at::zeros({1}).add_(1);
    unsetenv("ATEN_CPU_CAPABILITY");
    Report() = "avx512 (set by rdvo)";
  } else if (!given.empty()) {
    Report() = given + " (ATEN_CPU_CAPABILITY)";
  } else {
    Report() = "ATen's default (avx2 where the CPU has it)";
  }
  return Report();
}

}  // namespace rdvo::model
