#include "model/pose_net.h"

#include <string>

namespace rdvo::model {

PoseNetImpl::PoseNetImpl(const PoseNetOptions& options) : config_(options.config()) {
  config_.Check();
  const ModelConfig& c = config_;
  int64_t in = 4;
  for (int l = 0; l < kLevels; ++l) {
    const int64_t conv_ch = c.Scaled(c.pose_conv_channels[l]);
    const int64_t lstm_ch = c.Scaled(c.pose_lstm_channels[l]);
    ConvNormActOptions o(in, conv_ch, c.pose_kernels[l]);
    o.stride(2).norm(c.norm).norm_groups(c.norm_groups).bn_momentum(c.bn_momentum).norm_eps(c.norm_eps)
        .bn_scale(c.bn_scale).tf_same_padding(c.tf_same_padding).activation(Activation::kRelu);
    enc_.push_back(register_module("enc" + std::to_string(l), ConvNormAct(o)));
    enc_lstm_.push_back(register_module(
        "enc" + std::to_string(l) + "_lstm",
        ConvLSTMCell(ConvLSTMCellOptions(conv_ch, lstm_ch, c.lstm_kernel).forget_bias(c.forget_bias))));
    in = lstm_ch;
  }
  out_conv_ = register_module("out_conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, 6, 1)));
  if (c.init == "official") {  // in construction order, from torch's default generator
    for (int l = 0; l < kLevels; ++l) {
      enc_[l]->ResetParametersOfficial();
      enc_lstm_[l]->ResetParametersOfficial();
    }
    XavierUniformZeroBias(out_conv_->weight, out_conv_->bias);
  }
}

std::pair<torch::Tensor, PoseState> PoseNetImpl::forward(const torch::Tensor& frame, const torch::Tensor& inv_depth,
                                                         const PoseState& state) {
  TORCH_CHECK(frame.dim() == 4 && frame.size(1) == 3, "PoseNet: expected frame [B,3,H,W], got ", frame.sizes());
  TORCH_CHECK(inv_depth.dim() == 4 && inv_depth.size(1) == 1 && inv_depth.size(0) == frame.size(0) &&
                  inv_depth.size(2) == frame.size(2) && inv_depth.size(3) == frame.size(3),
              "PoseNet: expected inv_depth [B,1,H,W] matching frame ", frame.sizes(), ", got ", inv_depth.sizes());
  TORCH_CHECK(state.empty() || static_cast<int>(state.levels.size()) == kLevels, "PoseNet: state has ",
              state.levels.size(), " levels, expected ", kLevels);
  const AutocastGuard autocast(precision_);
  PoseState next;
  next.levels.reserve(kLevels);
  torch::Tensor x = torch::cat({frame, inv_depth}, 1);
  for (int l = 0; l < kLevels; ++l) {
    const torch::Tensor y = enc_[l]->forward(x);
    auto [h, s] = enc_lstm_[l]->forward(
        y, state.empty() ? c10::optional<ConvLSTMState>() : c10::optional<ConvLSTMState>(state.levels[l]));
    next.levels.push_back(std::move(s));
    x = h;
  }
  torch::Tensor raw;
  {
    const AutocastGuard fp32_head(Precision::kFp32);  // the 6-channel output conv and its mean in float32
    raw = out_conv_->forward(ToFloat32(x)).mean({2, 3});
  }
  // [t, r]: translations and rotations have their own output scales (equal in the released code).
  torch::Tensor pose_vec = torch::cat(
      {raw.narrow(1, 0, 3) * config_.pose_translation_scale, raw.narrow(1, 3, 3) * config_.pose_scale}, 1);
  return {pose_vec, std::move(next)};
}

}  // namespace rdvo::model
