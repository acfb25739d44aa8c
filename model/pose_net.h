// PoseNet / VO net (Table 2 of the paper): a recurrent encoder over cat(I_t, xi_t) (4 channels) whose
// ConvLSTMs remember the previous frames; it regresses P_{t->t-1} = T_{t-1}_t as [t(3), r(3)]
// (convert with geometry::PoseVecToMatrix(vec, config.rotation)).
//
//   level l = 0..6: ConvNormAct(k_l x k_l, stride 2, ReLU) -> ConvLSTM(conv_l -> lstm_l, 3x3)
//   paper: k = 3, conv = lstm = 32, 64, 128, 256, 256, 256, 512; official: k = 7,5,3,3,3,3,3,
//   conv = 16,32,64,128,256,256,256, lstm = 16,64,128,256,256,256,512.
//   output: Conv 1x1 -> 6, spatial mean, * pose_scale (0.01).
// The net itself always returns its regression; the sequence runners (model/sequence.h) define the
// first frame's pose as identity (zeros), since frame 0 has no previous view. Frame 0 still updates
// the state.
#pragma once

#include <torch/arg.h>
#include <torch/nn/module.h>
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

using PoseState = RecurrentState;

struct PoseNetOptions {
  explicit PoseNetOptions(ModelConfig config) : config_(std::move(config)) {}
  TORCH_ARG(ModelConfig, config);
};

class PoseNetImpl : public torch::nn::Module {
 public:
  explicit PoseNetImpl(const PoseNetOptions& options);
  explicit PoseNetImpl(const ModelConfig& config) : PoseNetImpl(PoseNetOptions(config)) {}
  // frame [B,3,H,W], inv_depth [B,1,H,W] -> (pose_vec [B,6] = [t, r] of P_{t->t-1}, next state).
  std::pair<torch::Tensor, PoseState> forward(const torch::Tensor& frame, const torch::Tensor& inv_depth,
                                              const PoseState& state = {});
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
  torch::nn::Conv2d out_conv_{nullptr};
};
TORCH_MODULE(PoseNet);

}  // namespace rdvo::model
