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
  TORCH_ARG(Activation, activation) = Activation::kLeakyRelu;
  TORCH_ARG(double, leaky_slope) = 0.2;

 public:
  void Check() const;
};

// Submodules "conv" (Conv2d or ConvTranspose2d; bias only when norm == none) and "norm" (BatchNorm2d or
// GroupNorm; absent when norm == none). The activation runs in place on the norm output.
class ConvNormActImpl : public torch::nn::Module {
 public:
  explicit ConvNormActImpl(const ConvNormActOptions& options);
  torch::Tensor forward(const torch::Tensor& x);
  const ConvNormActOptions& options() const { return options_; }

 private:
  ConvNormActOptions options_;
  torch::nn::Conv2d conv_{nullptr};
  torch::nn::ConvTranspose2d deconv_{nullptr};
  torch::nn::BatchNorm2d bn_{nullptr};
  torch::nn::GroupNorm gn_{nullptr};
};
TORCH_MODULE(ConvNormAct);

// Number of GroupNorm groups actually used for `channels`: gcd(groups, channels).
int64_t EffectiveGroups(int64_t groups, int64_t channels);

// Crops (top-left aligned) or zero-pads (bottom/right) x [B,C,h,w] to [B,C,height,width].
torch::Tensor CropOrPad(const torch::Tensor& x, int64_t height, int64_t width);

// Output size of a stride-2 "same" conv: ceil(n / 2).
inline int64_t HalfSize(int64_t n) { return (n + 1) / 2; }

// Sum of numel over parameters (recursively).
int64_t CountParameters(const torch::nn::Module& module);

}  // namespace rdvo::model
