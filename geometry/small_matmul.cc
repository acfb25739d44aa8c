#include "geometry/small_matmul.h"

#include <ATen/Parallel.h>
#include <ATen/autocast_mode.h>
#include <immintrin.h>
#include <torch/torch.h>

#include <algorithm>

namespace rdvo::geometry {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

constexpr int64_t kBlock = 256;  // points per float partial sum (a multiple of 8)

// out[i * K + j] = sum_p g[i * n + p] * x[j * n + p], in double.
template <typename T, int R, int K>
void OuterSumScalar(const T* g, const T* x, int64_t n, double* out) {
  for (int i = 0; i < R; ++i)
    for (int j = 0; j < K; ++j) {
      double total = 0;
      for (int64_t p = 0; p < n; ++p) total += static_cast<double>(g[i * n + p]) * static_cast<double>(x[j * n + p]);
      out[i * K + j] = total;
    }
}

// The same for float with AVX2 + FMA: R x K accumulators of 8 lanes (at most 16 + 4 + 1 registers' worth;
// 3 x 3 keeps all of them in the 16 ymm registers), flushed into double every kBlock points.
template <int R, int K>
__attribute__((target("avx2,fma"))) void OuterSumAvx2(const float* g, const float* x, int64_t n, double* out) {
  double total[R * K] = {};
  const int64_t n8 = n - n % 8;
  for (int64_t p0 = 0; p0 < n8; p0 += kBlock) {
    const int64_t p1 = std::min(n8, p0 + kBlock);
    __m256 acc[R * K];
    for (int q = 0; q < R * K; ++q) acc[q] = _mm256_setzero_ps();
    for (int64_t p = p0; p < p1; p += 8) {
      __m256 xv[K];
      for (int j = 0; j < K; ++j) xv[j] = _mm256_loadu_ps(x + j * n + p);
      for (int i = 0; i < R; ++i) {
        const __m256 gv = _mm256_loadu_ps(g + i * n + p);
        for (int j = 0; j < K; ++j) acc[i * K + j] = _mm256_fmadd_ps(gv, xv[j], acc[i * K + j]);
      }
    }
    for (int q = 0; q < R * K; ++q) {
      alignas(32) float lanes[8];
      _mm256_store_ps(lanes, acc[q]);
      for (float v : lanes) total[q] += v;
    }
  }
  for (int i = 0; i < R; ++i)
    for (int j = 0; j < K; ++j) {
      for (int64_t p = n8; p < n; ++p) total[i * K + j] += static_cast<double>(g[i * n + p]) * x[j * n + p];
      out[i * K + j] = total[i * K + j];
    }
  _mm256_zeroupper();
}

bool HaveAvx2Fma() {
  static const bool have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return have;
}

template <int R, int K>
void OuterSumBatch(const torch::Tensor& G, const torch::Tensor& X, torch::Tensor& out64) {
  const int64_t B = G.size(0), n = G.size(2);
  double* o = out64.data_ptr<double>();
  if (G.scalar_type() == torch::kFloat32) {
    const float* g = G.data_ptr<float>();
    const float* x = X.data_ptr<float>();
    const bool avx2 = HaveAvx2Fma();
    at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
      for (int64_t b = b0; b < b1; ++b) {
        if (avx2)
          OuterSumAvx2<R, K>(g + b * R * n, x + b * K * n, n, o + b * R * K);
        else
          OuterSumScalar<float, R, K>(g + b * R * n, x + b * K * n, n, o + b * R * K);
      }
    });
  } else {
    const double* g = G.data_ptr<double>();
    const double* x = X.data_ptr<double>();
    at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
      for (int64_t b = b0; b < b1; ++b) OuterSumScalar<double, R, K>(g + b * R * n, x + b * K * n, n, o + b * R * K);
    });
  }
}

template <int R>
void DispatchK(int64_t k, const torch::Tensor& G, const torch::Tensor& X, torch::Tensor& out64) {
  switch (k) {
    case 1: return OuterSumBatch<R, 1>(G, X, out64);
    case 2: return OuterSumBatch<R, 2>(G, X, out64);
    case 3: return OuterSumBatch<R, 3>(G, X, out64);
    case 4: return OuterSumBatch<R, 4>(G, X, out64);
  }
}

// A [B, r, .] and X [B, k, .], r and k in 1..4; A.size(a_dim) must equal X.size(x_dim).
void CheckOperands(const torch::Tensor& A, const torch::Tensor& X, const char* what, const char* a_name, int64_t a_dim,
                   int64_t x_dim) {
  TORCH_CHECK(A.defined() && X.defined() && A.dim() == 3 && X.dim() == 3, what, ": expected 3-D ", a_name,
              " and X, got ", A.defined() ? A.sizes() : at::IntArrayRef{}, " and ",
              X.defined() ? X.sizes() : at::IntArrayRef{});
  TORCH_CHECK(A.size(0) == X.size(0), what, ": batch sizes differ: ", A.sizes(), " vs ", X.sizes());
  TORCH_CHECK(A.scalar_type() == X.scalar_type() &&
                  (A.scalar_type() == torch::kFloat32 || A.scalar_type() == torch::kFloat64),
              what, ": expected float32 or float64 operands of one dtype, got ", A.scalar_type(), " and ",
              X.scalar_type());
  TORCH_CHECK(A.size(1) >= 1 && A.size(1) <= 4, what, ": ", a_name, " must have 1 to 4 rows, got ", A.sizes());
  TORCH_CHECK(X.size(1) >= 1 && X.size(1) <= 4, what, ": X must have 1 to 4 rows, got ", X.sizes());
  TORCH_CHECK(A.size(a_dim) == X.size(x_dim), what, ": inner sizes differ: ", A.sizes(), " vs ", X.sizes());
}

class SmallMatmulFunction : public torch::autograd::Function<SmallMatmulFunction> {
 public:
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& M, const torch::Tensor& X) {
    ctx->save_for_backward({M, X});
    return at::bmm(M, X);
  }

  // Not twice differentiable: the dM kernel records no graph.
  static variable_list backward(AutogradContext* ctx, variable_list grad_out) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& M = saved[0];
    const torch::Tensor& X = saved[1];
    const torch::Tensor& G = grad_out[0];
    torch::Tensor dM, dX;
    if (ctx->needs_input_grad(0)) dM = SmallOuterSum(G, X);
    if (ctx->needs_input_grad(1)) dX = at::bmm(M.transpose(1, 2), G);
    return {dM, dX};
  }
};

}  // namespace

torch::Tensor SmallOuterSum(const torch::Tensor& G, const torch::Tensor& X) {
  CheckOperands(G, X, "SmallOuterSum", "G", 2, 2);
  const torch::Tensor g = G.contiguous(), x = X.contiguous();
  const int64_t r = g.size(1), k = x.size(1);
  auto out64 = torch::empty({g.size(0), r, k}, g.options().dtype(torch::kFloat64));
  switch (r) {
    case 1: DispatchK<1>(k, g, x, out64); break;
    case 2: DispatchK<2>(k, g, x, out64); break;
    case 3: DispatchK<3>(k, g, x, out64); break;
    case 4: DispatchK<4>(k, g, x, out64); break;
  }
  return out64.to(g.scalar_type());
}

torch::Tensor SmallMatmul(const torch::Tensor& M, const torch::Tensor& X) {
  CheckOperands(M, X, "SmallMatmul", "M", 2, 1);  // M's columns = X's rows, so 1..4 as well
  // Under CPU autocast the product would run (and its gradient arrive) in bfloat16: plain matmul there.
  if (at::autocast::is_cpu_enabled()) return torch::matmul(M, X);
  return SmallMatmulFunction::apply(M, X);
}

}  // namespace rdvo::geometry
