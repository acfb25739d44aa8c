#include "model/runtime.h"

#include <cstdlib>
#include <cstring>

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

}  // namespace rdvo::model
