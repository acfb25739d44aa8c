#include "model/depth_net.h"

#include <cmath>
#include <string>

namespace rdvo::model {

DepthNetImpl::DepthNetImpl(const DepthNetOptions& options) : config_(options.config()) {
  config_.Check();
  const ModelConfig& c = config_;
  auto block = [&](int64_t in, int64_t out, bool transposed) {
    ConvNormActOptions o(in, out, 3);
    o.stride(2).transposed(transposed).norm(c.norm).norm_groups(c.norm_groups).bn_momentum(c.bn_momentum)
        .norm_eps(c.norm_eps).bn_scale(c.bn_scale).tf_same_padding(c.tf_same_padding)
        .activation(Activation::kLeakyRelu).leaky_slope(c.leaky_slope);
    return o;
  };
  std::vector<int64_t> enc_c;
  int64_t in = 3;
  for (int l = 0; l < kLevels; ++l) {
    const int64_t ch = c.Scaled(c.depth_enc_channels[l]);
    enc_c.push_back(ch);
    enc_.push_back(register_module("enc" + std::to_string(l), ConvNormAct(block(in, ch, false))));
    enc_lstm_.push_back(register_module("enc" + std::to_string(l) + "_lstm",
                                        ConvLSTMCell(ConvLSTMCellOptions(ch, ch, c.lstm_kernel).forget_bias(c.forget_bias))));
    in = ch;
  }
  for (int j = 0; j < kLevels - 1; ++j) {
    const int64_t ch = c.Scaled(c.depth_dec_channels[j]);
    const int64_t skip = enc_c[kLevels - 2 - j];
    dec_up_.push_back(register_module("dec" + std::to_string(j) + "_up", ConvNormAct(block(in, ch, true))));
    dec_.push_back(register_module("dec" + std::to_string(j), ConvNormAct(block(ch + skip, ch, false).stride(1))));
    in = ch;
  }
  const int64_t out_ch = c.Scaled(c.depth_out_channels);
  out_up_ = register_module("out_up", ConvNormAct(block(in, out_ch, true)));
  const bool official_head = c.depth_head == "official";
  if (official_head)
    out_dec_ = register_module("out_dec", ConvNormAct(block(out_ch, out_ch, false).stride(1)));
  const int64_t out_k = official_head ? 1 : 3;
  out_conv_ = register_module("out_conv",
                              torch::nn::Conv2d(torch::nn::Conv2dOptions(out_ch, 1, out_k).padding(out_k / 2)));
  if (c.init == "official") {  // in construction order, from torch's default generator
    for (int l = 0; l < kLevels; ++l) {
      enc_[l]->ResetParametersOfficial();
      enc_lstm_[l]->ResetParametersOfficial();
    }
    for (int j = 0; j < kLevels - 1; ++j) {
      dec_up_[j]->ResetParametersOfficial();
      dec_[j]->ResetParametersOfficial();
    }
    out_up_->ResetParametersOfficial();
    if (out_dec_) out_dec_->ResetParametersOfficial();
    XavierUniformZeroBias(out_conv_->weight, out_conv_->bias);
  }
  if (c.depth_init > 0) {
    // xi = a * sigmoid(y) + b = 1 / depth_init at y = bias: bias = logit((1 / depth_init - b) / a).
    const double s = (1.0 / c.depth_init - c.inv_depth_min) / c.inv_depth_scale;
    torch::NoGradGuard no_grad;
    out_conv_->bias.fill_(std::log(s / (1.0 - s)));
  }
}

std::pair<torch::Tensor, DepthState> DepthNetImpl::forward(const torch::Tensor& frame, const DepthState& state) {
  TORCH_CHECK(frame.dim() == 4 && frame.size(1) == 3, "DepthNet: expected frame [B,3,H,W], got ", frame.sizes());
  TORCH_CHECK(state.empty() || static_cast<int>(state.levels.size()) == kLevels, "DepthNet: state has ",
              state.levels.size(), " levels, expected ", kLevels);
  const AutocastGuard autocast(precision_);
  DepthState next;
  next.levels.reserve(kLevels);
  std::vector<torch::Tensor> skips;
  skips.reserve(kLevels);
  torch::Tensor x = frame;
  for (int l = 0; l < kLevels; ++l) {
    const torch::Tensor y = enc_[l]->forward(x);
    auto [h, s] = enc_lstm_[l]->forward(
        y, state.empty() ? c10::optional<ConvLSTMState>() : c10::optional<ConvLSTMState>(state.levels[l]));
    next.levels.push_back(std::move(s));
    skips.push_back(h);
    x = h;
  }
  for (int j = 0; j < kLevels - 1; ++j) {
    const torch::Tensor& skip = skips[kLevels - 2 - j];
    const torch::Tensor up = CropOrPad(dec_up_[j]->forward(x), skip.size(2), skip.size(3));
    x = dec_[j]->forward(torch::cat({up, skip}, 1));
  }
  torch::Tensor up = CropOrPad(out_up_->forward(x), frame.size(2), frame.size(3));
  if (out_dec_) up = out_dec_->forward(up);
  torch::Tensor inv_depth;
  {
    const AutocastGuard fp32_head(Precision::kFp32);  // the 1-channel output conv and sigmoid in float32
    inv_depth = torch::sigmoid(out_conv_->forward(ToFloat32(up)));
  }
  inv_depth = torch::add(inv_depth * config_.inv_depth_scale, config_.inv_depth_min);
  return {inv_depth, std::move(next)};
}

}  // namespace rdvo::model
