#include "model/layers.h"

#include "model/deconv.h"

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
  if (options_.norm() == NormType::kBatch) {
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
  if (!options_.transposed()) {
    y = conv_->forward(x);
  } else if (options_.kernel() == 3 && GetTransposedConvImpl() == TransposedConvImpl::kSubPixel &&
             x.size(2) * x.size(3) >= kSubPixelMinPixels) {
    y = SubPixelConvTranspose3x3(x, deconv_->weight, deconv_->bias);
  } else {
    y = deconv_->forward(x);
  }
  if (bn_) y = bn_->forward(y);
  if (gn_) y = gn_->forward(y);
  switch (options_.activation()) {
    case Activation::kLeakyRelu: y = torch::leaky_relu_(y, options_.leaky_slope()); break;
    case Activation::kRelu: y = torch::relu_(y); break;
    case Activation::kNone: break;
  }
  return y;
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
