#include "model/conv_lstm.h"

#include "model/precision.h"

// Note on conv_lstm.h's "zero state is materialised so that no state and explicit zero state are
// bit-identical": since the first-frame shortcut below, "no state" skips the h half of the gate
// convolution (which only multiplies zeros) and equals the explicit zero state up to float rounding
// (conv_lstm_test), at about half the cost.

#include <torch/autograd.h>

#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include "model/layers.h"
#include "model/shared_weight_conv.h"

namespace rdvo::model {

namespace {

// i, f, o = sigmoid, g = tanh of the gates; c' = f * c + i * g; h' = o * tanh(c'). Saved: the four
// activations, c and tanh(c'). c with no elements stands for c = 0 (autograd functions take no undefined
// tensors). Backward, with dct = dc' + dh' * o * (1 - tanh(c')^2):
//   d_i = dct * g * i(1-i),  d_f = dct * c * f(1-f),  d_o = dh' * tanh(c') * o(1-o),  d_g = dct * i * (1-g^2),
//   dc = dct * f.
struct LstmGatesFunction : public torch::autograd::Function<LstmGatesFunction> {
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& gates,
                                                const torch::Tensor& c) {
    const int64_t hid = gates.size(1) / 4;
    torch::Tensor act = torch::empty_like(gates);
    torch::Tensor sig = act.narrow(1, 0, 3 * hid), tanh_g = act.narrow(1, 3 * hid, hid);
    torch::sigmoid_out(sig, gates.narrow(1, 0, 3 * hid));
    torch::tanh_out(tanh_g, gates.narrow(1, 3 * hid, hid));
    const torch::Tensor i = act.narrow(1, 0, hid), f = act.narrow(1, hid, hid), o = act.narrow(1, 2 * hid, hid),
                        g = act.narrow(1, 3 * hid, hid);
    torch::Tensor c_next = c.numel() > 0 ? torch::addcmul(f * c, i, g) : i * g;
    torch::Tensor tc = torch::tanh(c_next);
    torch::Tensor h_next = o * tc;
    ctx->save_for_backward({act, c, tc});
    return {h_next, c_next};
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& act = saved[0];
    const torch::Tensor& c = saved[1];
    const torch::Tensor& tc = saved[2];
    const int64_t hid = act.size(1) / 4;
    const torch::Tensor i = act.narrow(1, 0, hid), f = act.narrow(1, hid, hid), o = act.narrow(1, 2 * hid, hid),
                        g = act.narrow(1, 3 * hid, hid);
    const torch::Tensor& dh = grad_outputs[0];
    const torch::Tensor& dc_next = grad_outputs[1];
    torch::Tensor d_gates = torch::empty_like(act);
    torch::Tensor d_i = d_gates.narrow(1, 0, hid), d_f = d_gates.narrow(1, hid, hid),
                  d_o = d_gates.narrow(1, 2 * hid, hid), d_g = d_gates.narrow(1, 3 * hid, hid);
    torch::Tensor dct;
    if (dh.defined()) {
      dct = dh * o;
      dct.mul_(1 - tc * tc);
      if (dc_next.defined()) dct.add_(dc_next);
      torch::mul_out(d_o, dh, tc);
      d_o.mul_(o * (1 - o));
    } else {
      dct = dc_next.defined() ? dc_next.clone() : torch::zeros_like(tc);
      d_o.zero_();
    }
    torch::mul_out(d_i, dct, g);
    d_i.mul_(i * (1 - i));
    const bool zero_c = c.numel() == 0;
    if (!zero_c) {
      torch::mul_out(d_f, dct, c);
      d_f.mul_(f * (1 - f));
    } else {
      d_f.zero_();  // c = 0: f does not reach c'
    }
    torch::mul_out(d_g, dct, i);
    d_g.mul_(1 - g * g);
    return {d_gates, zero_c ? torch::Tensor() : dct * f};
  }
};

}  // namespace

bool UseFusedLstmGates() {
  static const bool fused = [] {
    const char* env = std::getenv("RDVO_LSTM_GATES");
    return env != nullptr && std::strcmp(env, "fused") == 0;
  }();
  return fused;
}

std::pair<torch::Tensor, torch::Tensor> LstmGates(const torch::Tensor& gates, const torch::Tensor& c, bool fused) {
  const int64_t hid = gates.size(1) / 4;
  TORCH_CHECK(gates.dim() == 4 && gates.size(1) == 4 * hid && hid > 0, "LstmGates: gates [B, 4*hidden, H, W], got ",
              gates.sizes());
  TORCH_CHECK(!c.defined() || (c.dim() == 4 && c.size(0) == gates.size(0) && c.size(1) == hid &&
                               c.size(2) == gates.size(2) && c.size(3) == gates.size(3)),
              "LstmGates: c ", c.sizes(), " does not match gates ", gates.sizes());
  // Without a graph to record (inference, no_grad) both paths compute the same ATen kernels forward.
  if (fused && torch::GradMode::is_enabled() && (gates.requires_grad() || (c.defined() && c.requires_grad()))) {
    const auto out = LstmGatesFunction::apply(gates, c.defined() ? c : torch::empty({0}, gates.options()));
    return {out[0], out[1]};
  }
  // Gates [i, f, o, g]: one sigmoid over the three contiguous sigmoid gates, one tanh.
  const torch::Tensor sig = torch::sigmoid(gates.narrow(1, 0, 3 * hid));
  const torch::Tensor g = torch::tanh(gates.narrow(1, 3 * hid, hid));
  const torch::Tensor i = sig.narrow(1, 0, hid);
  const torch::Tensor o = sig.narrow(1, 2 * hid, hid);
  // c' = f * c + i * g (= i * g when c = 0).
  torch::Tensor c_next = c.defined() ? torch::addcmul(sig.narrow(1, hid, hid) * c, i, g) : i * g;
  torch::Tensor h_next = o * torch::tanh(c_next);
  return {h_next, c_next};
}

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
  // SharedWeightConv2d: inside RunSequence the frames' weight gradients are computed once per sequence
  // (model/shared_weight_conv.h); an x without the h half stands for [x, 0].
  const torch::Tensor gates = ToFloat32(SharedWeightConv2d(zero_state ? x : torch::cat({x, state->h}, 1), w,
                                                           conv_->bias, /*stride=*/1, options_.kernel() / 2));
  auto [h_next, c_next] = LstmGates(gates, zero_state ? torch::Tensor() : state->c, UseFusedLstmGates());
  return {h_next, ConvLSTMState{h_next, c_next}};
}

}  // namespace rdvo::model
