#include "model/batch_norm_act.h"

#include <ATen/Parallel.h>
#include <c10/util/BFloat16.h>
#include <immintrin.h>
#include <torch/autograd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

namespace rdvo::model {

namespace internal {
namespace {
std::atomic<bool> g_force_scalar_batch_norm_act{false};
}  // namespace
void ForceScalarBatchNormAct(bool on) { g_force_scalar_batch_norm_act.store(on); }
}  // namespace internal

namespace {

constexpr int64_t kBlock = 256;  // float partial sums over this many values, then added in double

bool UseAvx2() {
  static const bool have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return have && !internal::g_force_scalar_batch_norm_act.load(std::memory_order_relaxed);
}

// One channel's constants: z = (x - mean) * scale + beta; act(z) = max(z, 0) + slope * min(z, 0) (slope 0:
// ReLU, 1: identity), act'(z) = z > 0 ? 1 : slope.
struct Channel {
  float mean, scale, beta, slope;
};

inline float Act(float z, float slope) { return std::max(z, 0.f) + slope * std::min(z, 0.f); }
// gy * act'(z), z = v * scale + beta
inline float ActGrad(float gy, float v, const Channel& ch) { return v * ch.scale + ch.beta > 0.f ? gy : gy * ch.slope; }

inline float Load(const float* p) { return *p; }
inline float Load(const c10::BFloat16* p) { return static_cast<float>(*p); }
inline void Store(float* p, float v) { *p = v; }
inline void Store(c10::BFloat16* p, float v) { *p = c10::BFloat16(v); }

__attribute__((target("avx2,fma"))) inline __m256 Load8(const float* p) { return _mm256_loadu_ps(p); }
__attribute__((target("avx2,fma"))) inline __m256 Load8(const c10::BFloat16* p) {
  const __m128i h = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  return _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16));
}
__attribute__((target("avx2,fma"))) inline void Store8(float* p, __m256 v) { _mm256_storeu_ps(p, v); }
// Round to nearest even, NaN -> 0x7FC0: c10::BFloat16's conversion.
__attribute__((target("avx2,fma"))) inline void Store8(c10::BFloat16* p, __m256 v) {
  const __m256i bits = _mm256_castps_si256(v);
  const __m256i lsb = _mm256_and_si256(_mm256_srli_epi32(bits, 16), _mm256_set1_epi32(1));
  __m256i r = _mm256_srli_epi32(_mm256_add_epi32(bits, _mm256_add_epi32(lsb, _mm256_set1_epi32(0x7FFF))), 16);
  const __m256i nan = _mm256_castps_si256(_mm256_cmp_ps(v, v, _CMP_UNORD_Q));
  r = _mm256_blendv_epi8(r, _mm256_set1_epi32(0x7FC0), nan);
  const __m256i packed = _mm256_permute4x64_epi64(_mm256_packus_epi32(r, r), 0x08);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(p), _mm256_castsi256_si128(packed));
}
__attribute__((target("avx2,fma"))) inline double Sum8(__m256 v) {
  alignas(32) float f[8];
  _mm256_store_ps(f, v);
  double s = 0;
  for (const float x : f) s += x;
  return s;
}
__attribute__((target("avx2,fma"))) inline __m256 Act8(__m256 z, __m256 slope) {
  const __m256 zero = _mm256_setzero_ps();
  return _mm256_fmadd_ps(slope, _mm256_min_ps(z, zero), _mm256_max_ps(z, zero));
}
// gy * act'(z)
__attribute__((target("avx2,fma"))) inline __m256 ActGrad8(__m256 gy, __m256 z, __m256 slope) {
  const __m256 pos = _mm256_cmp_ps(z, _mm256_setzero_ps(), _CMP_GT_OQ);
  return _mm256_blendv_ps(_mm256_mul_ps(gy, slope), gy, pos);
}

// ---------------------------------------------------------------- the four passes over one contiguous run
// (1) s1 += sum(x - k), s2 += sum((x - k)^2)
template <typename T>
void ShiftedSums(const T* x, int64_t n, float k, double* s1, double* s2) {
  for (int64_t i0 = 0; i0 < n; i0 += kBlock) {
    float a = 0, b = 0;
    for (int64_t i = i0, e = std::min(n, i0 + kBlock); i < e; ++i) {
      const float v = Load(x + i) - k;
      a += v;
      b += v * v;
    }
    *s1 += a;
    *s2 += b;
  }
}
template <typename T>
__attribute__((target("avx2,fma"))) void ShiftedSumsAvx2(const T* x, int64_t n, float k, double* s1, double* s2) {
  const int64_t n8 = n & ~int64_t{7};
  const __m256 kv = _mm256_set1_ps(k);
  for (int64_t i0 = 0; i0 < n8; i0 += kBlock) {
    __m256 a = _mm256_setzero_ps(), b = _mm256_setzero_ps();
    for (int64_t i = i0, e = std::min(n8, i0 + kBlock); i < e; i += 8) {
      const __m256 v = _mm256_sub_ps(Load8(x + i), kv);
      a = _mm256_add_ps(a, v);
      b = _mm256_fmadd_ps(v, v, b);
    }
    *s1 += Sum8(a);
    *s2 += Sum8(b);
  }
  ShiftedSums(x + n8, n - n8, k, s1, s2);
}

// (2) y = act((x - mean) * scale + beta)
template <typename T>
void Apply(const T* x, int64_t n, const Channel& ch, float* y) {
  for (int64_t i = 0; i < n; ++i) y[i] = Act((Load(x + i) - ch.mean) * ch.scale + ch.beta, ch.slope);
}
template <typename T>
__attribute__((target("avx2,fma"))) void ApplyAvx2(const T* x, int64_t n, const Channel& ch, float* y) {
  const int64_t n8 = n & ~int64_t{7};
  const __m256 mean = _mm256_set1_ps(ch.mean), scale = _mm256_set1_ps(ch.scale), beta = _mm256_set1_ps(ch.beta),
               slope = _mm256_set1_ps(ch.slope);
  for (int64_t i = 0; i < n8; i += 8)
    Store8(y + i, Act8(_mm256_fmadd_ps(_mm256_sub_ps(Load8(x + i), mean), scale, beta), slope));
  Apply(x + n8, n - n8, ch, y + n8);
}

// (3) g = gy * act'(z): sg += sum(g), sgx += sum(g * (x - mean))
template <typename T>
void GradSums(const T* x, const float* gy, int64_t n, const Channel& ch, double* sg, double* sgx) {
  for (int64_t i0 = 0; i0 < n; i0 += kBlock) {
    float a = 0, b = 0;
    for (int64_t i = i0, e = std::min(n, i0 + kBlock); i < e; ++i) {
      const float v = Load(x + i) - ch.mean;
      const float g = ActGrad(gy[i], v, ch);
      a += g;
      b += g * v;
    }
    *sg += a;
    *sgx += b;
  }
}
template <typename T>
__attribute__((target("avx2,fma"))) void GradSumsAvx2(const T* x, const float* gy, int64_t n, const Channel& ch,
                                                       double* sg, double* sgx) {
  const int64_t n8 = n & ~int64_t{7};
  const __m256 mean = _mm256_set1_ps(ch.mean), scale = _mm256_set1_ps(ch.scale), beta = _mm256_set1_ps(ch.beta),
               slope = _mm256_set1_ps(ch.slope);
  for (int64_t i0 = 0; i0 < n8; i0 += kBlock) {
    __m256 a = _mm256_setzero_ps(), b = _mm256_setzero_ps();
    for (int64_t i = i0, e = std::min(n8, i0 + kBlock); i < e; i += 8) {
      const __m256 v = _mm256_sub_ps(Load8(x + i), mean);
      const __m256 g = ActGrad8(_mm256_loadu_ps(gy + i), _mm256_fmadd_ps(v, scale, beta), slope);
      a = _mm256_add_ps(a, g);
      b = _mm256_fmadd_ps(g, v, b);
    }
    *sg += Sum8(a);
    *sgx += Sum8(b);
  }
  GradSums(x + n8, gy + n8, n - n8, ch, sg, sgx);
}

// (4) dx = a * g + b * (x - mean) + c
template <typename T>
void InputGrad(const T* x, const float* gy, int64_t n, const Channel& ch, float a, float b, float c, T* dx) {
  for (int64_t i = 0; i < n; ++i) {
    const float v = Load(x + i) - ch.mean;
    Store(dx + i, a * ActGrad(gy[i], v, ch) + (b * v + c));
  }
}
template <typename T>
__attribute__((target("avx2,fma"))) void InputGradAvx2(const T* x, const float* gy, int64_t n, const Channel& ch,
                                                        float a, float b, float c, T* dx) {
  const int64_t n8 = n & ~int64_t{7};
  const __m256 mean = _mm256_set1_ps(ch.mean), scale = _mm256_set1_ps(ch.scale), beta = _mm256_set1_ps(ch.beta),
               slope = _mm256_set1_ps(ch.slope), av = _mm256_set1_ps(a), bv = _mm256_set1_ps(b),
               cv = _mm256_set1_ps(c);
  for (int64_t i = 0; i < n8; i += 8) {
    const __m256 v = _mm256_sub_ps(Load8(x + i), mean);
    const __m256 g = ActGrad8(_mm256_loadu_ps(gy + i), _mm256_fmadd_ps(v, scale, beta), slope);
    Store8(dx + i, _mm256_fmadd_ps(av, g, _mm256_fmadd_ps(bv, v, cv)));
  }
  InputGrad(x + n8, gy + n8, n - n8, ch, a, b, c, dx + n8);
}

// ---------------------------------------------------------------- per-channel drivers
struct Shape {
  int64_t N, C, HW;
};

int64_t Grain(const Shape& s) { return std::max<int64_t>(1, 32768 / std::max<int64_t>(1, s.N * s.HW)); }

// stats [2, C] double: mean, invstd (batch statistics in training, the running ones otherwise).
template <typename T>
void Statistics(const T* x, const Shape& s, bool training, double momentum, double eps, float* running_mean,
                float* running_var, double* stats) {
  const double count = static_cast<double>(s.N * s.HW);
  const bool avx2 = UseAvx2();
  at::parallel_for(0, s.C, Grain(s), [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) {
      double mean, var;
      if (training) {
        const float k = Load(x + c * s.HW);  // shift: the variance about a value of the channel
        double s1 = 0, s2 = 0;
        for (int64_t n = 0; n < s.N; ++n) {
          const T* run = x + (n * s.C + c) * s.HW;
          if (avx2) ShiftedSumsAvx2(run, s.HW, k, &s1, &s2);
          else ShiftedSums(run, s.HW, k, &s1, &s2);
        }
        const double m1 = s1 / count;
        mean = k + m1;
        var = std::max(0.0, s2 / count - m1 * m1);
        running_mean[c] = static_cast<float>((1 - momentum) * running_mean[c] + momentum * mean);
        running_var[c] = static_cast<float>((1 - momentum) * running_var[c] + momentum * var * count / (count - 1));
      } else {
        mean = running_mean[c];
        var = running_var[c];
      }
      stats[c] = mean;
      stats[s.C + c] = 1.0 / std::sqrt(var + eps);
    }
  });
}

Channel ChannelOf(const double* stats, int64_t C, int64_t c, const float* gamma, const float* beta, float slope) {
  const double g = gamma != nullptr ? gamma[c] : 1.0;
  return {static_cast<float>(stats[c]), static_cast<float>(g * stats[C + c]), beta[c], slope};
}

template <typename T>
void Forward(const T* x, const Shape& s, const double* stats, const float* gamma, const float* beta, float slope,
             float* y) {
  const bool avx2 = UseAvx2();
  at::parallel_for(0, s.C, Grain(s), [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) {
      const Channel ch = ChannelOf(stats, s.C, c, gamma, beta, slope);
      for (int64_t n = 0; n < s.N; ++n) {
        const int64_t off = (n * s.C + c) * s.HW;
        if (avx2) ApplyAvx2(x + off, s.HW, ch, y + off);
        else Apply(x + off, s.HW, ch, y + off);
      }
    }
  });
}

// d_gamma / d_beta (may be null) and dx (may be null).
template <typename T>
void Backward(const T* x, const float* gy, const Shape& s, const double* stats, const float* gamma, const float* beta,
              float slope, bool training, float* d_gamma, float* d_beta, T* dx) {
  const bool avx2 = UseAvx2();
  const double count = static_cast<double>(s.N * s.HW);
  at::parallel_for(0, s.C, Grain(s), [&](int64_t c0, int64_t c1) {
    for (int64_t c = c0; c < c1; ++c) {
      const Channel ch = ChannelOf(stats, s.C, c, gamma, beta, slope);
      double sg = 0, sgx = 0;
      for (int64_t n = 0; n < s.N; ++n) {
        const int64_t off = (n * s.C + c) * s.HW;
        if (avx2) GradSumsAvx2(x + off, gy + off, s.HW, ch, &sg, &sgx);
        else GradSums(x + off, gy + off, s.HW, ch, &sg, &sgx);
      }
      const double invstd = stats[s.C + c];
      if (d_gamma != nullptr) d_gamma[c] = static_cast<float>(sgx * invstd);
      if (d_beta != nullptr) d_beta[c] = static_cast<float>(sg);
      if (dx == nullptr) continue;
      // Training: dx = A g - A sum(g) / n - A invstd^2 (x - mean) sum(g (x - mean)) / n; eval: dx = A g.
      const double a = (gamma != nullptr ? gamma[c] : 1.0) * invstd;
      const double b = training ? -a * invstd * invstd * sgx / count : 0.0;
      const double k = training ? -a * sg / count : 0.0;
      for (int64_t n = 0; n < s.N; ++n) {
        const int64_t off = (n * s.C + c) * s.HW;
        if (avx2)
          InputGradAvx2(x + off, gy + off, s.HW, ch, static_cast<float>(a), static_cast<float>(b),
                        static_cast<float>(k), dx + off);
        else
          InputGrad(x + off, gy + off, s.HW, ch, static_cast<float>(a), static_cast<float>(b), static_cast<float>(k),
                    dx + off);
      }
    }
  });
}

Shape ShapeOf(const torch::Tensor& x) { return {x.size(0), x.size(1), x.size(2) * x.size(3)}; }

const float* OptionalData(const torch::Tensor& t) { return t.numel() > 0 ? t.data_ptr<float>() : nullptr; }

// Inputs: x, weight (no elements: gamma = 1), bias, running_mean, running_var; saved: x, weight, bias, stats.
struct BatchNormActFunction : public torch::autograd::Function<BatchNormActFunction> {
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x_in,
                                                const torch::Tensor& weight, const torch::Tensor& bias,
                                                const torch::Tensor& running_mean, const torch::Tensor& running_var,
                                                bool training, double momentum, double eps, double slope) {
    const torch::Tensor x = x_in.contiguous();
    const Shape s = ShapeOf(x);
    torch::Tensor stats = torch::empty({2, s.C}, torch::kFloat64);
    torch::Tensor y = torch::empty(x.sizes(), x.options().dtype(torch::kFloat32));
    float* rm = running_mean.data_ptr<float>();
    float* rv = running_var.data_ptr<float>();
    const float sl = static_cast<float>(slope);
    if (x.scalar_type() == torch::kBFloat16) {
      const auto* xp = x.data_ptr<c10::BFloat16>();
      Statistics(xp, s, training, momentum, eps, rm, rv, stats.data_ptr<double>());
      Forward(xp, s, stats.data_ptr<double>(), OptionalData(weight), bias.data_ptr<float>(), sl, y.data_ptr<float>());
    } else {
      const float* xp = x.data_ptr<float>();
      Statistics(xp, s, training, momentum, eps, rm, rv, stats.data_ptr<double>());
      Forward(xp, s, stats.data_ptr<double>(), OptionalData(weight), bias.data_ptr<float>(), sl, y.data_ptr<float>());
    }
    ctx->save_for_backward({x, weight, bias, stats});
    ctx->saved_data["training"] = training;
    ctx->saved_data["slope"] = slope;
    return {y};
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &weight = saved[1], &bias = saved[2], &stats = saved[3];
    const bool training = ctx->saved_data["training"].toBool();
    const float slope = static_cast<float>(ctx->saved_data["slope"].toDouble());
    const Shape s = ShapeOf(x);
    const torch::Tensor gy = grad_outputs[0].to(torch::kFloat32).contiguous();
    const bool want_dx = ctx->needs_input_grad(0);
    const bool want_dw = weight.numel() > 0 && ctx->needs_input_grad(1);
    const bool want_db = ctx->needs_input_grad(2);
    torch::Tensor dx = want_dx ? torch::empty_like(x) : torch::Tensor();
    torch::Tensor dw = want_dw ? torch::empty({s.C}, torch::kFloat32) : torch::Tensor();
    torch::Tensor db = want_db ? torch::empty({s.C}, torch::kFloat32) : torch::Tensor();
    float* dwp = want_dw ? dw.data_ptr<float>() : nullptr;
    float* dbp = want_db ? db.data_ptr<float>() : nullptr;
    if (x.scalar_type() == torch::kBFloat16)
      Backward(x.data_ptr<c10::BFloat16>(), gy.data_ptr<float>(), s, stats.data_ptr<double>(), OptionalData(weight),
               bias.data_ptr<float>(), slope, training, dwp, dbp, want_dx ? dx.data_ptr<c10::BFloat16>() : nullptr);
    else
      Backward(x.data_ptr<float>(), gy.data_ptr<float>(), s, stats.data_ptr<double>(), OptionalData(weight),
               bias.data_ptr<float>(), slope, training, dwp, dbp, want_dx ? dx.data_ptr<float>() : nullptr);
    return {dx, dw, db, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(),
            torch::Tensor()};
  }
};

}  // namespace

bool UseFusedBatchNormAct() {
  static const bool fused = [] {
    const char* env = std::getenv("RDVO_NORM_ACT");
    if (env == nullptr || std::strcmp(env, "fused") == 0) return true;
    if (std::strcmp(env, "aten") == 0) return false;
    throw std::invalid_argument(std::string("RDVO_NORM_ACT must be fused or aten, got '") + env + "'");
  }();
  return fused;
}

torch::Tensor BatchNormAct(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                           const torch::Tensor& running_mean, const torch::Tensor& running_var, bool training,
                           double momentum, double eps, Activation act, double slope) {
  TORCH_CHECK(x.dim() == 4 && x.device().is_cpu() &&
                  (x.scalar_type() == torch::kFloat32 || x.scalar_type() == torch::kBFloat16),
              "BatchNormAct: x must be a CPU float32 or bfloat16 [N, C, H, W] tensor, got ", x.sizes(), " ",
              x.scalar_type());
  const int64_t C = x.size(1);
  auto check_vec = [&](const torch::Tensor& t, const char* what) {
    TORCH_CHECK(t.defined() && t.dim() == 1 && t.size(0) == C && t.scalar_type() == torch::kFloat32 &&
                    t.is_contiguous(),
                "BatchNormAct: ", what, " must be a contiguous float32 [", C, "] tensor");
  };
  if (weight.defined()) check_vec(weight, "weight");
  check_vec(bias, "bias");
  check_vec(running_mean, "running_mean");
  check_vec(running_var, "running_var");
  TORCH_CHECK(!training || x.size(0) * x.size(2) * x.size(3) > 1,
              "BatchNormAct: training needs more than one value per channel, got ", x.sizes());
  TORCH_CHECK(act != Activation::kLeakyRelu || (slope >= 0 && slope <= 1),
              "BatchNormAct: LeakyReLU slope must be in [0, 1], got ", slope);
  const double s = act == Activation::kLeakyRelu ? slope : act == Activation::kRelu ? 0.0 : 1.0;
  return BatchNormActFunction::apply(x, weight.defined() ? weight : torch::empty({0}, bias.options()), bias,
                                     running_mean, running_var, training, momentum, eps, s)[0];
}

}  // namespace rdvo::model
