#include "model/layers.h"

#include "model/batch_norm_act.h"
#include "model/deconv.h"
#include "model/precision.h"
#include "model/shared_weight_conv.h"

#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/nn/init.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <numeric>
#include <stdexcept>

namespace rdvo::model {
namespace {

std::atomic<TransposedConvImpl>& DeconvImpl() {
  static std::atomic<TransposedConvImpl> impl{[] {
    const char* env = std::getenv("RDVO_DECONV");
    return env != nullptr && std::strcmp(env, "native") == 0 ? TransposedConvImpl::kNative
                                                              : TransposedConvImpl::kSubPixel;
  }()};
  return impl;
}

}  // namespace

void SetTransposedConvImpl(TransposedConvImpl impl) { DeconvImpl() = impl; }
TransposedConvImpl GetTransposedConvImpl() { return DeconvImpl(); }

torch::Tensor SubPixelConvTranspose3x3(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  TORCH_CHECK(x.dim() == 4 && weight.dim() == 4 && weight.size(0) == x.size(1) && weight.size(2) == 3 &&
                  weight.size(3) == 3,
              "SubPixelConvTranspose3x3: expected x [B,in,H,W] and weight [in,out,3,3], got ", x.sizes(), " and ",
              weight.sizes());
  // Output pixel (2m + r, 2n + s) of the deconv (padding 1) collects input (m + u, n + v), u, v in {0, 1},
  // through kernel tap (a, b) = (1 + r - 2u, 1 + s - 2v) when that tap exists (a, b in [0, 2]):
  //   r = 0: u = 0 -> a = 1;             r = 1: u = 0 -> a = 2, u = 1 -> a = 0 (same for s, v, b).
  // K[o * 4 + r * 2 + s, c, u, v] = W[c, o, a, b] (0 where no tap), the channel order pixel_shuffle wants.
  const int64_t in = weight.size(0), out = weight.size(1);
  const torch::Tensor wt = weight.permute({1, 0, 2, 3});  // [out, in, 3, 3]
  const torch::Tensor zero = torch::zeros({out, in}, weight.options());
  auto tap = [&](int r, int u, int s, int v) -> torch::Tensor {
    const int a = 1 + r - 2 * u, b = 1 + s - 2 * v;
    if (a < 0 || a > 2 || b < 0 || b > 2) return zero;
    return wt.select(2, a).select(2, b);  // [out, in]
  };
  std::vector<torch::Tensor> phases;  // (r, s) order; each [out, in, 2, 2]
  for (int r = 0; r < 2; ++r)
    for (int s = 0; s < 2; ++s)
      phases.push_back(torch::stack({torch::stack({tap(r, 0, s, 0), tap(r, 0, s, 1)}, -1),
                                     torch::stack({tap(r, 1, s, 0), tap(r, 1, s, 1)}, -1)},
                                    -2));
  const torch::Tensor K = torch::stack(phases, 1).reshape({out * 4, in, 2, 2});
  const torch::Tensor b4 = bias.defined() ? bias.repeat_interleave(4) : torch::Tensor();
  const torch::Tensor xp = torch::constant_pad_nd(x, {0, 1, 0, 1}, 0.0);
  return torch::pixel_shuffle(torch::conv2d(xp, K, b4), 2);
}

void ConvNormActOptions::Check() const {
  if (in_channels_ < 1 || out_channels_ < 1)
    throw std::invalid_argument("ConvNormActOptions: channel counts must be >= 1");
  if (kernel_ < 1 || kernel_ % 2 == 0) throw std::invalid_argument("ConvNormActOptions: kernel must be odd");
  if (stride_ < 1) throw std::invalid_argument("ConvNormActOptions: stride must be >= 1");
  if (transposed_ && stride_ != 2)
    throw std::invalid_argument("ConvNormActOptions: transposed convs must have stride 2");
}

int64_t EffectiveGroups(int64_t groups, int64_t channels) { return std::gcd(groups, channels); }

BatchNormNoScaleImpl::BatchNormNoScaleImpl(int64_t channels, double momentum, double eps)
    : momentum_(momentum), eps_(eps) {
  TORCH_CHECK(channels >= 1, "BatchNormNoScale: channels must be >= 1, got ", channels);
  bias = register_parameter("bias", torch::zeros({channels}));
  running_mean = register_buffer("running_mean", torch::zeros({channels}));
  running_var = register_buffer("running_var", torch::ones({channels}));
  num_batches_tracked = register_buffer("num_batches_tracked", torch::zeros({}, torch::kLong));
}

torch::Tensor BatchNormNoScaleImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == bias.size(0), "BatchNormNoScale: expected [B,", bias.size(0),
              ",H,W], got ", x.sizes());
  if (is_training()) num_batches_tracked.add_(1);  // bookkeeping as torch::nn::BatchNorm2d (momentum is fixed)
  return torch::batch_norm(x, /*weight=*/{}, bias, running_mean, running_var, is_training(), momentum_, eps_,
                           /*cudnn_enabled=*/false);
}

std::pair<int64_t, int64_t> TfSamePadding(int64_t n, int64_t kernel, int64_t stride) {
  const int64_t out = (n + stride - 1) / stride;
  const int64_t total = std::max<int64_t>((out - 1) * stride + kernel - n, 0);
  return {total / 2, total - total / 2};
}

void TruncatedNormal_(torch::Tensor& t, double std) {
  torch::NoGradGuard no_grad;
  t.normal_(0.0, std);
  for (;;) {
    const torch::Tensor outside = t.abs() > 2.0 * std;
    const int64_t n = outside.sum().item<int64_t>();
    if (n == 0) break;
    t.masked_scatter_(outside, torch::empty({n}, t.options()).normal_(0.0, std));
  }
}

void XavierUniformZeroBias(torch::Tensor& weight, torch::Tensor& bias) {
  torch::NoGradGuard no_grad;
  torch::nn::init::xavier_uniform_(weight);
  if (bias.defined()) bias.zero_();
}

ConvNormActImpl::ConvNormActImpl(const ConvNormActOptions& options) : options_(options) {
  options_.Check();
  const bool bias = options_.norm() == NormType::kNone;
  const int64_t pad = options_.kernel() / 2;
  if (options_.transposed()) {
    deconv_ = register_module(
        "conv", torch::nn::ConvTranspose2d(
                    torch::nn::ConvTranspose2dOptions(options_.in_channels(), options_.out_channels(),
                                                      options_.kernel())
                        .stride(2)
                        .padding(pad)
                        .output_padding(1)
                        .bias(bias)));
  } else {
    conv_ = register_module(
        "conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(options_.in_channels(), options_.out_channels(),
                                                           options_.kernel())
                                      .stride(options_.stride())
                                      .padding(pad)
                                      .bias(bias)));
  }
  if (options_.norm() == NormType::kBatch && !options_.bn_scale()) {
    bn_no_scale_ = register_module(
        "norm", BatchNormNoScale(options_.out_channels(), options_.bn_momentum(), options_.norm_eps()));
  } else if (options_.norm() == NormType::kBatch) {
    bn_ = register_module("norm", torch::nn::BatchNorm2d(torch::nn::BatchNorm2dOptions(options_.out_channels())
                                                             .momentum(options_.bn_momentum())
                                                             .eps(options_.norm_eps())));
  } else if (options_.norm() == NormType::kGroup) {
    gn_ = register_module(
        "norm", torch::nn::GroupNorm(torch::nn::GroupNormOptions(
                                         EffectiveGroups(options_.norm_groups(), options_.out_channels()),
                                         options_.out_channels())
                                         .eps(options_.norm_eps())));
  }
}

torch::Tensor ConvNormActImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == options_.in_channels(), "ConvNormAct: expected [B,",
              options_.in_channels(), ",H,W], got ", x.sizes());
  torch::Tensor y;
  if (options_.tf_same_padding() && options_.stride() > 1 && !options_.transposed()) {
    // TF "SAME": pad (before, after) per dimension for this input size, then a conv without padding.
    const auto [top, bottom] = TfSamePadding(x.size(2), options_.kernel(), options_.stride());
    const auto [left, right] = TfSamePadding(x.size(3), options_.kernel(), options_.stride());
    const int64_t s = options_.stride();
    y = SharedWeightConv2d(torch::constant_pad_nd(x, {left, right, top, bottom}, 0.0), conv_->weight, conv_->bias, s,
                           /*padding=*/0);
  } else if (options_.tf_same_padding() && options_.transposed()) {
    // TF "SAME" deconv (n -> 2n) is the adjoint of the SAME stride-2 conv on 2n: input i reaches output
    // y = 2i + a - (k/2 - 1) through tap a; LibTorch's (padding k/2, output_padding 1) puts it at
    // y = 2i + a - k/2, one row/column earlier (and loses TF's row 0). With one zero row/column
    // prepended to the input (i -> i + 1) LibTorch's deconv puts it at TF's y + 1, so dropping the first
    // output row/column of that (2n + 2)-sized result leaves exactly TF's 2n (either implementation below).
    const torch::Tensor xp = torch::constant_pad_nd(x, {1, 0, 1, 0}, 0.0);
    y = DeconvForward(xp).narrow(2, 1, 2 * x.size(2)).narrow(3, 1, 2 * x.size(3));
  } else if (!options_.transposed()) {
    // (model/shared_weight_conv.h: inside RunSequence, large weights get one weight gradient per sequence.)
    y = SharedWeightConv2d(x, conv_->weight, conv_->bias, options_.stride(), options_.kernel() / 2);
  } else {
    y = DeconvForward(x);
  }
  // Training: BatchNorm + activation as one kernel (model/batch_norm_act.h), which reads a bfloat16
  // convolution output itself and computes in float32, as the composition below does. Eval (inference and
  // the exports) keeps the composition, which the TorchScript export traces op for op and reproduces bit
  // for bit (the tracer cannot see inside the kernel).
  const bool fused = UseFusedBatchNormAct() && !torch::jit::tracer::isTracing();
  const double slope = options_.activation() == Activation::kLeakyRelu ? options_.leaky_slope() : 0.0;
  if (fused && bn_ && bn_->is_training() && bn_->options.momentum().has_value() && bn_->options.track_running_stats()) {
    bn_->num_batches_tracked.add_(1);  // as BatchNorm2d's forward in training
    return BatchNormAct(y, bn_->options.affine() ? bn_->weight : torch::Tensor(), bn_->bias, bn_->running_mean,
                        bn_->running_var, /*training=*/true, *bn_->options.momentum(), bn_->options.eps(),
                        options_.activation(), slope);
  }
  if (fused && bn_no_scale_ && bn_no_scale_->is_training()) {
    bn_no_scale_->num_batches_tracked.add_(1);
    return BatchNormAct(y, torch::Tensor(), bn_no_scale_->bias, bn_no_scale_->running_mean,
                        bn_no_scale_->running_var, /*training=*/true, bn_no_scale_->momentum(),
                        bn_no_scale_->eps(), options_.activation(), slope);
  }
  // Norms in float32: under bf16 autocast the convolution's output is bfloat16 (model/precision.h).
  if (bn_ || bn_no_scale_ || gn_) y = ToFloat32(y);
  if (bn_) y = bn_->forward(y);
  if (bn_no_scale_) y = bn_no_scale_->forward(y);
  if (gn_) y = gn_->forward(y);
  switch (options_.activation()) {
    case Activation::kLeakyRelu: y = torch::leaky_relu_(y, options_.leaky_slope()); break;
    case Activation::kRelu: y = torch::relu_(y); break;
    case Activation::kNone: break;
  }
  return y;
}

torch::Tensor ConvNormActImpl::DeconvForward(const torch::Tensor& x) {
  if (options_.kernel() == 3 && GetTransposedConvImpl() == TransposedConvImpl::kSubPixel &&
      x.size(2) * x.size(3) >= kSubPixelMinPixels)
    return SubPixelConvTranspose3x3(x, deconv_->weight, deconv_->bias);
  return deconv_->forward(x);
}

void ConvNormActImpl::ResetParametersOfficial() {
  if (conv_) XavierUniformZeroBias(conv_->weight, conv_->bias);
  if (deconv_) XavierUniformZeroBias(deconv_->weight, deconv_->bias);
}

torch::Tensor CropOrPad(const torch::Tensor& x, int64_t height, int64_t width) {
  TORCH_CHECK(x.dim() == 4, "CropOrPad: expected [B,C,H,W], got ", x.sizes());
  torch::Tensor y = x;
  if (y.size(2) > height) y = y.narrow(2, 0, height);
  if (y.size(3) > width) y = y.narrow(3, 0, width);
  if (y.size(2) < height || y.size(3) < width)
    y = torch::constant_pad_nd(y, {0, width - y.size(3), 0, height - y.size(2)}, 0.0);
  return y;
}

int64_t CountParameters(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) n += p.numel();
  return n;
}

}  // namespace rdvo::model
