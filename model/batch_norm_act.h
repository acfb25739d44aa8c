// BatchNorm followed by ConvNormAct's activation as one CPU kernel with a hand-written backward.
//
// ConvNormAct's epilogue was four ATen passes over the convolution's output forward (a cast to float32
// under bf16 autocast, the batch statistics, the normalisation, the in-place activation) and four backward
// (the activation's, BatchNorm's two, the cast's), each reading and writing the whole activation. Here the
// forward reads x twice (statistics, then normalise + activate) and writes y once; the backward reads x and
// the output gradient twice (the two per-channel sums, then dx) and writes dx once, recomputing the
// pre-activation instead of keeping it. It keeps x itself (bfloat16 under autocast) for backward, not a
// float32 copy. The function is the same as the composition:
//
//   y = act(z),  z = (x - mean) * invstd * gamma + beta,  act = LeakyReLU(slope) | ReLU | identity,
//
// with the batch's mean and biased variance in training (running statistics updated as torch::batch_norm
// does: momentum, unbiased variance) and the running ones in eval; act'(z) = 1 for z > 0, else the slope (0
// for ReLU), as ATen's in-place activations' backward. Statistics and per-channel sums are accumulated in
// double (float partial sums over 256 values, the variance about a per-channel shift), so the result
// equals the composition to float rounding (batch_norm_act_test). AVX2 + FMA where the CPU has them, scalar
// otherwise.
#pragma once

#include <torch/types.h>

#include "model/layers.h"

namespace rdvo::model {

// Whether ConvNormAct uses BatchNormAct for its BatchNorm layers in training (RDVO_NORM_ACT=fused|aten, read
// once; default fused). Throws std::invalid_argument on another value. In eval (inference, the exports)
// ConvNormAct keeps ATen's composition, which the TorchScript export reproduces bit for bit.
bool UseFusedBatchNormAct();

// x [N, C, H, W] float32 or bfloat16 -> float32 [N, C, H, W]. weight [C] or undefined (gamma = 1, as
// BatchNormNoScale), bias [C]; running_mean / running_var [C] float32, updated in place when training.
// Training needs N * H * W > 1. Differentiable in x, weight and bias.
torch::Tensor BatchNormAct(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                           const torch::Tensor& running_mean, const torch::Tensor& running_var, bool training,
                           double momentum, double eps, Activation act, double slope);

namespace internal {
// Tests only: run the scalar loops even where the CPU has AVX2 + FMA.
void ForceScalarBatchNormAct(bool on);
}  // namespace internal

}  // namespace rdvo::model
