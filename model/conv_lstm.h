// Convolutional LSTM cell (Shi et al. 2015) as used by both rdvo nets.
//
// One convolution over cat([x, h]) produces 4*hidden channels laid out as gates [i, f, o, g]; the three
// sigmoid gates are contiguous so one sigmoid covers 3*hidden channels and one tanh the last hidden:
//   c' = f * c + i * g,   h' = o * tanh(c').
// The forget-gate bias is initialised to +1 (forget_bias), as in the released code.
// A missing state means zeros of the right shape (the first frame of a sequence); the zero state is
// materialised so that "no state" and "explicit zero state" are bit-identical.
#pragma once

#include <c10/util/Optional.h>
#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <utility>
#include <vector>

namespace rdvo::model {

struct ConvLSTMState {
  torch::Tensor h;  // [B, hidden, H, W]
  torch::Tensor c;  // [B, hidden, H, W]
};

// The recurrent state of a whole net: one ConvLSTMState per level (empty = all zeros).
struct RecurrentState {
  std::vector<ConvLSTMState> levels;
  bool empty() const { return levels.empty(); }
  // Same values, cut from the autograd graph (truncated backprop / streaming inference).
  RecurrentState Detached() const;
  // Rows [begin, begin + length) of the batch dimension.
  RecurrentState Slice(int64_t begin, int64_t length) const;
};

struct ConvLSTMCellOptions {
  ConvLSTMCellOptions(int64_t in_channels, int64_t hidden_channels, int64_t kernel)
      : in_channels_(in_channels), hidden_channels_(hidden_channels), kernel_(kernel) {}
  TORCH_ARG(int64_t, in_channels);
  TORCH_ARG(int64_t, hidden_channels);
  TORCH_ARG(int64_t, kernel);  // odd ("same" padding)
  TORCH_ARG(double, forget_bias) = 1.0;

 public:
  void Check() const;
};

// The cell's pointwise part: gates [B, 4*hidden, H, W] (pre-activation, [i, f, o, g]) and c [B, hidden, H, W]
// (undefined = zeros, the first frame) -> {h', c'}. fused: one autograd node whose backward writes the four
// gate gradients into one buffer in a few passes, instead of the composition of ATen ops (six stored
// intermediates; its narrow() backwards zero-fill and sum full-size gate gradients). Same forward values
// (the same ATen kernels), gradients equal to float rounding (conv_lstm_test); 3.4 % faster paper fp32
// training step, 64 MB less peak RSS (BENCHMARKS lab notebook 12). Opt-in (RDVO_LSTM_GATES=fused makes
// UseFusedLstmGates() true): the rounding-level difference moved the unsupervised learning test's result
// (held-out t_err 15.4 -> 23.5 %, one seed), so it stays off until that spread is measured over seeds.
std::pair<torch::Tensor, torch::Tensor> LstmGates(const torch::Tensor& gates, const torch::Tensor& c, bool fused);
bool UseFusedLstmGates();

class ConvLSTMCellImpl : public torch::nn::Module {
 public:
  explicit ConvLSTMCellImpl(const ConvLSTMCellOptions& options);
  // x [B, in, H, W] -> (h' [B, hidden, H, W], state {h', c'}).
  std::pair<torch::Tensor, ConvLSTMState> forward(const torch::Tensor& x,
                                                  const c10::optional<ConvLSTMState>& state = c10::nullopt);
  const ConvLSTMCellOptions& options() const { return options_; }
  torch::nn::Conv2d& conv() { return conv_; }
  // The released code's initialisation (ModelConfig::init "official", model.py convLSTM's
  // truncated_normal_initializer(stddev=0.1) on BasicConvLSTMCell's Matrix; its Bias starts at 0 and
  // forget_bias is added in the forward pass, which equals rdvo's forget-gate bias starting at forget_bias).
  void ResetParametersOfficial();

 private:
  ConvLSTMCellOptions options_;
  torch::nn::Conv2d conv_{nullptr};
};
TORCH_MODULE(ConvLSTMCell);

}  // namespace rdvo::model
