#include "model/conv_lstm.h"

#include "model/precision.h"

// Note on conv_lstm.h's "zero state is materialised so that no state and explicit zero state are
// bit-identical": since the first-frame shortcut below, "no state" skips the h half of the gate
// convolution (which only multiplies zeros) and equals the explicit zero state up to float rounding
// (conv_lstm_test), at about half the cost.

#include <stdexcept>

#include "model/layers.h"

namespace rdvo::model {

RecurrentState RecurrentState::Detached() const {
  RecurrentState out;
  out.levels.reserve(levels.size());
  for (const auto& s : levels) out.levels.push_back({s.h.detach(), s.c.detach()});
  return out;
}

RecurrentState RecurrentState::Slice(int64_t begin, int64_t length) const {
  RecurrentState out;
  out.levels.reserve(levels.size());
  for (const auto& s : levels) out.levels.push_back({s.h.narrow(0, begin, length), s.c.narrow(0, begin, length)});
  return out;
}

void ConvLSTMCellOptions::Check() const {
  if (in_channels_ < 1 || hidden_channels_ < 1)
    throw std::invalid_argument("ConvLSTMCellOptions: channel counts must be >= 1");
  if (kernel_ < 1 || kernel_ % 2 == 0) throw std::invalid_argument("ConvLSTMCellOptions: kernel must be odd");
}

ConvLSTMCellImpl::ConvLSTMCellImpl(const ConvLSTMCellOptions& options) : options_(options) {
  options_.Check();
  const int64_t hid = options_.hidden_channels();
  conv_ = register_module(
      "conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(options_.in_channels() + hid, 4 * hid, options_.kernel())
                                    .padding(options_.kernel() / 2)
                                    .bias(true)));
  torch::NoGradGuard no_grad;
  conv_->bias.zero_();
  conv_->bias.narrow(0, hid, hid).fill_(options_.forget_bias());  // gate order [i, f, o, g]
}

void ConvLSTMCellImpl::ResetParametersOfficial() {
  const int64_t hid = options_.hidden_channels();
  TruncatedNormal_(conv_->weight, 0.1);
  torch::NoGradGuard no_grad;
  conv_->bias.zero_();
  conv_->bias.narrow(0, hid, hid).fill_(options_.forget_bias());
}

std::pair<torch::Tensor, ConvLSTMState> ConvLSTMCellImpl::forward(const torch::Tensor& x,
                                                                  const c10::optional<ConvLSTMState>& state) {
  const int64_t hid = options_.hidden_channels();
  const int64_t in = options_.in_channels();
  TORCH_CHECK(x.dim() == 4 && x.size(1) == in, "ConvLSTMCell: expected x [B,", in, ",H,W], got ", x.sizes());
  const bool zero_state = !(state.has_value() && state->h.defined());
  if (!zero_state) {
    const torch::Tensor& h = state->h;
    const torch::Tensor& c = state->c;
    TORCH_CHECK(h.dim() == 4 && h.size(0) == x.size(0) && h.size(1) == hid && h.size(2) == x.size(2) &&
                    h.size(3) == x.size(3) && c.sizes() == h.sizes(),
                "ConvLSTMCell: state h ", h.sizes(), " / c ", c.sizes(), " does not match x ", x.sizes(),
                " with hidden=", hid);
  }
  // One convolution for all four gates. Without a state (h = c = 0, the first frame) only the x half
  // of the kernel can contribute, so the h half is skipped: the same value up to float rounding, with
  // (in + hid) / in times fewer multiply-adds forward and backward, and no cat/zeros. The weight's h
  // slice gets an exactly zero gradient either way.
  const torch::Tensor& w = conv_->weight;
  // ToFloat32: under bf16 autocast the convolution's output is bfloat16; the gates, c and h are float32.
  const torch::Tensor gates = ToFloat32(
      zero_state ? torch::conv2d(x, w.narrow(1, 0, in), conv_->bias, /*stride=*/1, /*padding=*/options_.kernel() / 2)
                 : conv_->forward(torch::cat({x, state->h}, 1)));
  // Gates [i, f, o, g]: one sigmoid over the three contiguous sigmoid gates, one tanh.
  const torch::Tensor sig = torch::sigmoid(gates.narrow(1, 0, 3 * hid));
  const torch::Tensor g = torch::tanh(gates.narrow(1, 3 * hid, hid));
  const torch::Tensor i = sig.narrow(1, 0, hid);
  const torch::Tensor o = sig.narrow(1, 2 * hid, hid);
  // c' = f * c + i * g (= i * g when c = 0).
  torch::Tensor c_next = zero_state ? i * g : torch::addcmul(sig.narrow(1, hid, hid) * state->c, i, g);
  torch::Tensor h_next = o * torch::tanh(c_next);
  return {h_next, ConvLSTMState{h_next, c_next}};
}

}  // namespace rdvo::model
