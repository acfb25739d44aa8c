#include "model/layers.h"

#include <numeric>
#include <stdexcept>

namespace rdvo::model {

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
  torch::Tensor y = options_.transposed() ? deconv_->forward(x) : conv_->forward(x);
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
