// Numeric precision of the networks' forward and backward passes (issue 16).
//
// fp32: everything in float32 (the default).
// bf16: LibTorch's CPU autocast (the equivalent of Python's torch.cpu.amp.autocast(dtype=torch.bfloat16))
//       around the nets' layers only: convolutions and transposed convolutions run in bfloat16 on the
//       CPU's bf16 units (AMX or AVX512-BF16 through oneDNN), everything else stays float32 — master
//       weights and optimiser state (the parameters are never converted; autocast casts a bf16 copy per
//       step), BatchNorm/GroupNorm and the ConvLSTM gates, cell and hidden state (converted to float32
//       right after each convolution), the output heads (inverse depth and the pose vector, whose last
//       convolutions run in float32), and every loss term and the geometry (warps, SE(3)), which are
//       outside the nets and therefore outside autocast. The gradients reach the float32 parameters
//       through autocast's recorded casts, so the optimiser and the allreduce are unchanged.
//
// The precision is a run-time setting of a DepthNet/PoseNet instance (model::SetPrecision in
// model/sequence.h), not part of
// ModelConfig: a checkpoint trained in one precision runs in the other.
#pragma once

#include <torch/types.h>

#include <optional>
#include <string>

namespace rdvo::model {

enum class Precision { kFp32, kBf16 };

// "fp32" | "bf16"; throws std::invalid_argument naming the accepted values.
Precision ParsePrecision(const std::string& name);
std::string ToString(Precision p);

// The CPU's bfloat16 support for oneDNN's convolutions, from the kernel's CPU flags (/proc/cpuinfo):
//   kAmx         AMX-BF16 tile matrix multiply (Intel Sapphire Rapids and later);
//   kAvx512Bf16  AVX512-BF16 dot products, vdpbf16ps (Intel Cooper Lake and later, AMD Zen 4 and later);
//   kEmulated    AVX-512 (F, BW, VL, DQ) without bf16 instructions: oneDNN emulates bf16 in float32
//                arithmetic — measured 2.0x slower than fp32 (BENCHMARKS.md "Mixed precision");
//   kNone        no AVX-512: oneDNN 2.6 has no bf16 convolution at all ("could not create a primitive
//                descriptor iterator"), so bf16 is refused up front.
enum class Bf16Isa { kAmx, kAvx512Bf16, kEmulated, kNone };
std::string ToString(Bf16Isa isa);  // "amx-bf16" | "avx512-bf16" | "avx512-emulated" | "none"
// From one "flags" line of /proc/cpuinfo (the kernel's flag names: amx_bf16, avx512_bf16, avx512f, ...).
Bf16Isa Bf16IsaFromCpuFlags(const std::string& flags);
// This machine's (read once; kNone when /proc/cpuinfo is unreadable).
Bf16Isa DetectBf16Isa();
// For a run in precision p on a CPU with `isa`: "" when fine, a one-line warning with the measured
// consequence for bf16 on kEmulated; throws std::invalid_argument for bf16 on kNone.
std::string CheckPrecision(Precision p, Bf16Isa isa);

// RAII: keeps autocast's cache of bf16 weight casts alive from construction to destruction (without
// switching autocast on), so that a net called once per frame casts its float32 weights to bfloat16 once
// per scope, not once per frame: one bf16 copy saved for backward instead of T (the paper nets: 79 M
// parameters, 158 MB per copy), and the T frames' weight gradients summed before their one cast back to
// float32 — in bfloat16, as Python's autocast around a whole forward does. The weights must not change
// inside a scope (the cache would serve stale casts): model/sequence.h opens one per RunSequence and per
// streaming runner.
class CastCacheScope {
 public:
  CastCacheScope();
  ~CastCacheScope();
  CastCacheScope(const CastCacheScope&) = delete;
  CastCacheScope& operator=(const CastCacheScope&) = delete;
};

// RAII: CPU autocast on with bfloat16 for kBf16; for kFp32 autocast off (so a float32 region nested in a
// bf16 one, e.g. an output head, runs in float32). Restores the previous state on destruction and
// clears autocast's weight-cast cache when the outermost bf16 region ends, as Python's autocast does.
class AutocastGuard {
 public:
  explicit AutocastGuard(Precision p);
  ~AutocastGuard();
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  bool prev_enabled_;
  at::ScalarType prev_dtype_;
  std::optional<CastCacheScope> cast_cache_;  // bf16 only: the region's weight casts
};

// x in float32 (a no-op when it already is): where the nets leave autocast's bf16 for float32 work.
torch::Tensor ToFloat32(const torch::Tensor& x);

}  // namespace rdvo::model
