// DepthNet (Table 1 of the paper): a recurrent encoder-decoder that maps one frame and the previous
// ConvLSTM states to inverse depth xi = a * sigmoid(.) + b (depth Z = 1 / xi).
//
//   encoder level l = 0..6: ConvNormAct(3x3, stride 2, LeakyReLU) -> ConvLSTM(c_l -> c_l, 3x3)
//                           c = 32, 64, 128, 256, 256, 256, 512 (x width_mult); at 128x416 the level
//                           outputs are 64x208 ... 1x4 (stride-2 convs round up: 13 -> 7 -> 4).
//   decoder level j = 0..5: Deconv(3x3, stride 2) + norm + LeakyReLU, crop to the size of encoder
//                           level 5-j, concat that level's ConvLSTM output, ConvNormAct(3x3)
//                           d = 256, 128, 128, 128, 64, 32.
//   output (depth_head "rdvo"): Deconv 16 (+norm+LeakyReLU) back to H x W, Conv 3x3 -> 1, sigmoid, * a + b;
//   (depth_head "official"): Deconv 16, Conv 3x3 16 + norm + LeakyReLU ("out_dec"), Conv 1x1 -> 1, ...
// The state is the 7 encoder ConvLSTM states (an empty state means zeros).
#pragma once

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <utility>
#include <vector>

#include "model/config.h"
#include "model/conv_lstm.h"
#include "model/layers.h"
#include "model/precision.h"

namespace rdvo::model {

using DepthState = RecurrentState;

struct DepthNetOptions {
  explicit DepthNetOptions(ModelConfig config) : config_(std::move(config)) {}
  TORCH_ARG(ModelConfig, config);
};

class DepthNetImpl : public torch::nn::Module {
 public:
  explicit DepthNetImpl(const DepthNetOptions& options);
  explicit DepthNetImpl(const ModelConfig& config) : DepthNetImpl(DepthNetOptions(config)) {}
  // frame [B,3,H,W] in [0,1] -> (inv_depth [B,1,H,W] in (b, a+b), next state).
  std::pair<torch::Tensor, DepthState> forward(const torch::Tensor& frame, const DepthState& state = {});
  const ModelConfig& config() const { return config_; }
  // Run-time precision of forward (model/precision.h); fp32 by default, not saved in checkpoints.
  void set_precision(Precision p) { precision_ = p; }
  Precision precision() const { return precision_; }
  static constexpr int kLevels = 7;

 private:
  ModelConfig config_;
  Precision precision_ = Precision::kFp32;
  std::vector<ConvNormAct> enc_;
  std::vector<ConvLSTMCell> enc_lstm_;
  std::vector<ConvNormAct> dec_up_;
  std::vector<ConvNormAct> dec_;
  ConvNormAct out_up_{nullptr};
  ConvNormAct out_dec_{nullptr};  // depth_head "official" only
  torch::nn::Conv2d out_conv_{nullptr};
};
TORCH_MODULE(DepthNet);

}  // namespace rdvo::model
