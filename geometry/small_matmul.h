// Batched products of small matrices with long point sets: M [B, r, k] @ X [B, k, N] for r, k <= 4 and
// N = pixels (rotating and projecting every pixel's 3-D point).
//
// The forward is at::bmm (the same values torch::matmul gives). The backward differs from autograd's
// bmm only in how it forms dM = dY X^T [B, r, k]: a product whose inner dimension is N. OpenBLAS runs
// that shape ([r, N] x [N, k]) at ~3 GFLOP/s (27 ms for the multi-view warp's 92 x 3 x 53248 points,
// BENCHMARKS.md issue 16, lab notebook 14); here it is r * k dot products streamed once over the two
// inputs, float partial sums over blocks of 256 points added up in double. dX = M^T dY stays at::bmm.
#pragma once

#include <torch/types.h>

namespace rdvo::geometry {

// M [B, r, k] @ X [B, k, N] -> [B, r, N], float32 or float64, r and k in 1..4, same batch B (no
// broadcasting). Differentiable in both arguments. Under CPU autocast (bf16) it is torch::matmul.
torch::Tensor SmallMatmul(const torch::Tensor& M, const torch::Tensor& X);

// The weight-gradient reduction alone: G [B, r, N], X [B, k, N] -> G X^T [B, r, k] (exposed for tests).
torch::Tensor SmallOuterSum(const torch::Tensor& G, const torch::Tensor& X);

}  // namespace rdvo::geometry
