#include "model/conv_lstm.h"

#include <stdexcept>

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

std::pair<torch::Tensor, ConvLSTMState> ConvLSTMCellImpl::forward(const torch::Tensor& x,
                                                                  const c10::optional<ConvLSTMState>& state) {
  const int64_t hid = options_.hidden_channels();
  TORCH_CHECK(x.dim() == 4 && x.size(1) == options_.in_channels(), "ConvLSTMCell: expected x [B,",
              options_.in_channels(), ",H,W], got ", x.sizes());
  torch::Tensor h, c;
  if (state.has_value() && state->h.defined()) {
    h = state->h;
    c = state->c;
    TORCH_CHECK(h.dim() == 4 && h.size(0) == x.size(0) && h.size(1) == hid && h.size(2) == x.size(2) &&
                    h.size(3) == x.size(3) && c.sizes() == h.sizes(),
                "ConvLSTMCell: state h ", h.sizes(), " / c ", c.sizes(), " does not match x ", x.sizes(),
                " with hidden=", hid);
  } else {
    h = torch::zeros({x.size(0), hid, x.size(2), x.size(3)}, x.options());
    c = h;
  }
  const torch::Tensor gates = conv_->forward(torch::cat({x, h}, 1));
  const torch::Tensor sig = torch::sigmoid(gates.narrow(1, 0, 3 * hid));
  const torch::Tensor g = torch::tanh(gates.narrow(1, 3 * hid, hid));
  const torch::Tensor i = sig.narrow(1, 0, hid);
  const torch::Tensor f = sig.narrow(1, hid, hid);
  const torch::Tensor o = sig.narrow(1, 2 * hid, hid);
  torch::Tensor c_next = torch::addcmul(f * c, i, g);
  torch::Tensor h_next = o * torch::tanh(c_next);
  return {h_next, ConvLSTMState{h_next, c_next}};
}

}  // namespace rdvo::model
