#include "model/precision.h"

#include <ATen/autocast_mode.h>

#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace rdvo::model {

Precision ParsePrecision(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  throw std::invalid_argument("unknown precision '" + name + "' (expected fp32 or bf16)");
}

std::string ToString(Precision p) { return p == Precision::kBf16 ? "bf16" : "fp32"; }

std::string ToString(Bf16Isa isa) {
  switch (isa) {
    case Bf16Isa::kAmx: return "amx-bf16";
    case Bf16Isa::kAvx512Bf16: return "avx512-bf16";
    case Bf16Isa::kEmulated: return "avx512-emulated";
    case Bf16Isa::kNone: break;
  }
  return "none";
}

Bf16Isa Bf16IsaFromCpuFlags(const std::string& flags) {
  std::istringstream in(flags);
  std::set<std::string> have;
  for (std::string f; in >> f;) have.insert(f);
  if (have.count("amx_bf16")) return Bf16Isa::kAmx;
  if (have.count("avx512_bf16")) return Bf16Isa::kAvx512Bf16;
  // oneDNN's avx512_core: F + BW + VL + DQ (Skylake-SP and later).
  if (have.count("avx512f") && have.count("avx512bw") && have.count("avx512vl") && have.count("avx512dq"))
    return Bf16Isa::kEmulated;
  return Bf16Isa::kNone;
}

Bf16Isa DetectBf16Isa() {
  static const Bf16Isa isa = [] {
    std::ifstream in("/proc/cpuinfo");
    for (std::string line; std::getline(in, line);)
      if (line.rfind("flags", 0) == 0) return Bf16IsaFromCpuFlags(line.substr(line.find(':') + 1));
    return Bf16Isa::kNone;
  }();
  return isa;
}

std::string CheckPrecision(Precision p, Bf16Isa isa) {
  if (p != Precision::kBf16) return "";
  if (isa == Bf16Isa::kNone)
    throw std::invalid_argument(
        "--precision bf16 needs a CPU with AVX-512 (oneDNN has no bfloat16 convolution without it; this CPU has "
        "none): use --precision fp32");
  if (isa == Bf16Isa::kEmulated)
    return "warning: --precision bf16 on a CPU without AMX-BF16 or AVX512-BF16: oneDNN emulates bfloat16, measured "
           "2.0x slower than fp32 (BENCHMARKS.md \"Mixed precision\"); use --precision fp32";
  return "";
}

AutocastGuard::AutocastGuard(Precision p)
    : prev_enabled_(at::autocast::is_cpu_enabled()), prev_dtype_(at::autocast::get_autocast_cpu_dtype()) {
  at::autocast::set_cpu_enabled(p == Precision::kBf16);
  if (p == Precision::kBf16) {
    at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
    cast_cache_.emplace();
  }
}

AutocastGuard::~AutocastGuard() {
  at::autocast::set_cpu_enabled(prev_enabled_);
  at::autocast::set_autocast_cpu_dtype(prev_dtype_);
}  // cast_cache_ ends after this: the outermost region clears the cache

CastCacheScope::CastCacheScope() { at::autocast::increment_nesting(); }

CastCacheScope::~CastCacheScope() {
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
}

torch::Tensor ToFloat32(const torch::Tensor& x) {
  return x.scalar_type() == at::kFloat ? x : x.to(at::kFloat);
}

}  // namespace rdvo::model
