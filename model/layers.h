// Building blocks shared by DepthNet and PoseNet: conv (or stride-2 deconv) + norm + activation, and a
// crop/pad helper for odd sizes.
#pragma once

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <utility>

#include "model/config.h"

namespace rdvo::model {

enum class Activation { kLeakyRelu, kRelu, kNone };

struct ConvNormActOptions {
  ConvNormActOptions(int64_t in_channels, int64_t out_channels, int64_t kernel)
      : in_channels_(in_channels), out_channels_(out_channels), kernel_(kernel) {}
  TORCH_ARG(int64_t, in_channels);
  TORCH_ARG(int64_t, out_channels);
  TORCH_ARG(int64_t, kernel);            // odd; padding = kernel / 2
  TORCH_ARG(int64_t, stride) = 1;
  // Transposed conv with stride 2 and output_padding 1: exactly doubles H and W.
  TORCH_ARG(bool, transposed) = false;
  TORCH_ARG(NormType, norm) = NormType::kBatch;
  TORCH_ARG(int64_t, norm_groups) = 8;
  TORCH_ARG(double, bn_momentum) = 0.01;
  TORCH_ARG(double, norm_eps) = 1e-3;
  TORCH_ARG(bool, bn_scale) = true;  // BatchNorm with gamma (false: offset beta only, BatchNormNoScale)
  // Stride-2 conv / deconv with TF "SAME" padding instead of symmetric kernel/2 (see ModelConfig).
  TORCH_ARG(bool, tf_same_padding) = false;
  TORCH_ARG(Activation, activation) = Activation::kLeakyRelu;
  TORCH_ARG(double, leaky_slope) = 0.2;

 public:
  void Check() const;
};

// BatchNorm over [B,C,H,W] with a learnable offset ("bias", beta) but no scale (gamma = 1), as TF slim's
// batch_norm(scale=False). Buffers as torch::nn::BatchNorm2d's ("running_mean", "running_var",
// "num_batches_tracked"); running stats: r = (1 - momentum) r + momentum * batch stat (unbiased variance).
class BatchNormNoScaleImpl : public torch::nn::Module {
 public:
  BatchNormNoScaleImpl(int64_t channels, double momentum, double eps);
  torch::Tensor forward(const torch::Tensor& x);
  double momentum() const { return momentum_; }
  double eps() const { return eps_; }
  torch::Tensor bias, running_mean, running_var, num_batches_tracked;

 private:
  double momentum_, eps_;
};
TORCH_MODULE(BatchNormNoScale);

// Submodules "conv" (Conv2d or ConvTranspose2d; bias only when norm == none) and "norm" (BatchNorm2d,
// BatchNormNoScale or GroupNorm; absent when norm == none). The activation runs in place on the norm output.
class ConvNormActImpl : public torch::nn::Module {
 public:
  explicit ConvNormActImpl(const ConvNormActOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  const ConvNormActOptions& options() const { return options_; }
  // The released code's initialisation (ModelConfig::init "official"): Glorot-uniform conv weight, zero
  // conv bias (if any); norm parameters keep their defaults (gamma 1, beta 0).
  void ResetParametersOfficial();

 private:
  torch::Tensor DeconvForward(const torch::Tensor& x);  // stride-2 deconv, symmetric padding
  ConvNormActOptions options_;
  torch::nn::Conv2d conv_{nullptr};
  torch::nn::ConvTranspose2d deconv_{nullptr};
  torch::nn::BatchNorm2d bn_{nullptr};
  BatchNormNoScale bn_no_scale_{nullptr};
  torch::nn::GroupNorm gn_{nullptr};
};
TORCH_MODULE(ConvNormAct);

// Number of GroupNorm groups actually used for `channels`: gcd(groups, channels).
int64_t EffectiveGroups(int64_t groups, int64_t channels);

// Crops (top-left aligned) or zero-pads (bottom/right) x [B,C,h,w] to [B,C,height,width].
torch::Tensor CropOrPad(const torch::Tensor& x, int64_t height, int64_t width);

// Output size of a stride-2 "same" conv: ceil(n / 2).
inline int64_t HalfSize(int64_t n) { return (n + 1) / 2; }

// TF "SAME" padding of one spatial dimension of size n for a stride-s, kernel-k conv: {before, after}
// with before = total / 2, total = max((ceil(n / s) - 1) * s + k - n, 0).
std::pair<int64_t, int64_t> TfSamePadding(int64_t n, int64_t kernel, int64_t stride);

// The released code's initialisers: TF truncated_normal_initializer (normal(0, std), values beyond 2 std
// re-drawn until none is left) and slim's xavier_initializer (Glorot uniform, fan in/out over the
// receptive field; LibTorch's xavier_uniform_ computes the same fans for Conv2d and ConvTranspose2d).
void TruncatedNormal_(torch::Tensor& t, double std);
void XavierUniformZeroBias(torch::Tensor& weight, torch::Tensor& bias);

// Sum of numel over parameters (recursively).
int64_t CountParameters(const torch::nn::Module& module);

}  // namespace rdvo::model
