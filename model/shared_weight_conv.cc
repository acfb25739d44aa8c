#include "model/shared_weight_conv.h"

#include <ATen/autocast_mode.h>
#include <torch/autograd.h>

#include <cstdlib>
#include <map>
#include <stdexcept>
#include <unordered_map>
#include <utility>
#include <vector>

namespace rdvo::model {

namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// What the frames' nodes of one layer leave for the layer's weight-gradient node: each frame's input and
// output gradient (inputs with fewer channels than the weight: the first frames of a ConvLSTM).
struct FrameGradients : torch::CustomClassHolder {
  int64_t stride = 1, padding = 0;
  std::vector<std::pair<torch::Tensor, torch::Tensor>> frames;  // (x, d_out)
};

c10::intrusive_ptr<FrameGradients> FramesOf(AutogradContext* ctx) {
  return c10::static_intrusive_pointer_cast<FrameGradients>(ctx->saved_data["frames"].toCapsule());
}

std::vector<int64_t> Pair(int64_t v) { return {v, v}; }

// The weight's first `channels` input channels (all of them: the weight itself).
torch::Tensor InputSlice(const torch::Tensor& weight, int64_t channels) {
  return channels == weight.size(1) ? weight : weight.narrow(1, 0, channels);
}

// The layer's node: forward passes the weight and bias through (views: the frames' nodes use them);
// backward, once autograd has run every frame's node, turns all kept frames into the weight and bias
// gradients, one batched oneDNN call (per input shape; the nets give one).
// Under bf16 autocast the outputs are the weight and bias cast to bfloat16 (once per sequence, as
// CastCacheScope does for the other layers), the frames' convolutions run in bfloat16, and the one
// batched weight gradient is cast back to the parameters' float32.
struct SharedWeightFunction : public torch::autograd::Function<SharedWeightFunction> {
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& weight, const torch::Tensor& bias,
                               c10::intrusive_ptr<FrameGradients> frames, bool bf16) {
    ctx->set_materialize_grads(false);
    ctx->saved_data["frames"] = c10::IValue::make_capsule(frames);
    ctx->saved_data["has_bias"] = bias.numel() > 0;
    torch::Tensor w = bf16 ? weight.to(torch::kBFloat16) : weight.view_as(weight);
    torch::Tensor b = bf16 && bias.numel() > 0 ? bias.to(torch::kBFloat16) : bias.view_as(bias);
    ctx->save_for_backward({w});  // the frames' weight (its shape and type; bwd-weights reads no values)
    return {w, b};
  }

  static variable_list backward(AutogradContext* ctx, variable_list /*unused: frames return none*/) {
    const torch::Tensor weight = ctx->get_saved_variables()[0];
    const bool has_bias = ctx->saved_data["has_bias"].toBool();
    const auto frames = FramesOf(ctx);
    // Group by input shape (every kept x has the weight's width), keeping the frames' order.
    std::map<std::vector<int64_t>, std::pair<std::vector<torch::Tensor>, std::vector<torch::Tensor>>> groups;
    for (auto& [x, d_out] : frames->frames) {
      auto& g = groups[x.sizes().vec()];
      g.first.push_back(std::move(x));
      g.second.push_back(std::move(d_out));
    }
    frames->frames.clear();
    // The gradients in the parameters' type (float32 under bf16 autocast, whose frames ran in bfloat16).
    const auto param_type = weight.scalar_type() == torch::kBFloat16 ? torch::kFloat : weight.scalar_type();
    torch::Tensor d_weight, d_bias;
    for (auto& [shape, g] : groups) {
      const torch::Tensor x = g.first.size() == 1 ? g.first[0] : torch::cat(g.first, 0);
      const torch::Tensor d_out = g.second.size() == 1 ? g.second[0] : torch::cat(g.second, 0);
      const std::vector<int64_t> bias_sizes{weight.size(0)};
      auto [unused, dw, db] = at::convolution_backward(
          d_out, x, weight, has_bias ? c10::optional<at::IntArrayRef>(bias_sizes) : c10::nullopt, Pair(frames->stride),
          Pair(frames->padding), Pair(1), /*transposed=*/false, Pair(0), /*groups=*/1, {false, true, has_bias});
      d_weight = d_weight.defined() ? d_weight.add_(dw.to(param_type)) : dw.to(param_type);
      if (has_bias) d_bias = d_bias.defined() ? d_bias.add_(db.to(param_type)) : db.to(param_type);
    }
    return {d_weight, d_bias, torch::Tensor(), torch::Tensor()};
  }
};

// One frame's convolution: forward as torch::conv2d; backward only the input gradient, keeping (x, d_out)
// for the layer's node.
struct FrameConvFunction : public torch::autograd::Function<FrameConvFunction> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& weight,
                               const torch::Tensor& bias, c10::intrusive_ptr<FrameGradients> frames) {
    ctx->set_materialize_grads(false);
    ctx->saved_data["frames"] = c10::IValue::make_capsule(frames);
    ctx->save_for_backward({x, weight});
    return torch::conv2d(x, InputSlice(weight, x.size(1)), bias.numel() > 0 ? bias : torch::Tensor(), Pair(frames->stride), Pair(frames->padding));
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    const torch::Tensor& d_out = grad_outputs[0];
    if (!d_out.defined()) return {torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor& x = saved[0];
    const torch::Tensor& weight = saved[1];
    const auto frames = FramesOf(ctx);
    torch::Tensor d_x;
    if (ctx->needs_input_grad(0)) {
      d_x = std::get<0>(at::convolution_backward(d_out, x, InputSlice(weight, x.size(1)), c10::nullopt, Pair(frames->stride), Pair(frames->padding),
                                                 Pair(1), false, Pair(0), 1, {true, false, false}));
    }
    // A narrower input (a ConvLSTM's first frame, h = 0) is kept zero-padded to the weight's width, so that
    // every frame joins the one batched weight-gradient call (the zero half contributes exactly zero).
    torch::Tensor x_full = x;
    if (x.size(1) < weight.size(1)) {
      x_full = torch::cat({x, torch::zeros({x.size(0), weight.size(1) - x.size(1), x.size(2), x.size(3)}, x.options())}, 1);
    }
    frames->frames.emplace_back(std::move(x_full), d_out.contiguous());
    return {d_x, torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

struct Layer {
  torch::Tensor weight, bias;  // the layer node's outputs: what the frames' nodes take
  c10::intrusive_ptr<FrameGradients> frames;
  bool bf16 = false;
};

thread_local SharedWeightConvScope* current_scope = nullptr;

}  // namespace

struct SharedWeightConvScope::Impl {
  SharedConvMode mode;
  std::unordered_map<const c10::TensorImpl*, Layer> layers;  // by the parameter's TensorImpl
};

SharedConvMode ParseSharedConvMode(const std::string& s) {
  if (s == "off") return SharedConvMode::kOff;
  if (s == "auto") return SharedConvMode::kAuto;
  if (s == "all") return SharedConvMode::kAll;
  throw std::invalid_argument("RDVO_SHARED_CONV must be off, auto or all (got '" + s + "')");
}

SharedConvMode SharedConvModeFromEnv() {
  static const SharedConvMode mode = [] {
    const char* env = std::getenv("RDVO_SHARED_CONV");
    return env == nullptr || *env == '\0' ? SharedConvMode::kAuto : ParseSharedConvMode(env);
  }();
  return mode;
}

bool DefersWeightGradient(SharedConvMode mode, int64_t weight_elements, int64_t input_elements,
                          int64_t output_elements) {
  switch (mode) {
    case SharedConvMode::kOff: return false;
    case SharedConvMode::kAll: return true;
    case SharedConvMode::kAuto:
      return static_cast<double>(weight_elements) >
             kSharedConvWeightFactor * static_cast<double>(input_elements + output_elements);
  }
  return false;
}

SharedWeightConvScope::SharedWeightConvScope(std::optional<SharedConvMode> mode)
    : impl_(std::make_unique<Impl>()), previous_(current_scope) {
  impl_->mode = mode ? *mode : previous_ != nullptr ? previous_->impl_->mode : SharedConvModeFromEnv();
  current_scope = this;
}

SharedWeightConvScope::~SharedWeightConvScope() { current_scope = previous_; }

torch::Tensor SharedWeightConv2d(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                 int64_t stride, int64_t padding) {
  TORCH_CHECK(x.dim() == 4 && weight.dim() == 4 && x.size(1) >= 1 && x.size(1) <= weight.size(1),
              "SharedWeightConv2d: expected x [B,C,H,W] with 1 <= C <= the weight's ", weight.sizes(), " input channels, got ",
              x.sizes());
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)), "SharedWeightConv2d: bias ",
              bias.sizes(), " does not match the weight ", weight.sizes());
  SharedWeightConvScope* scope = current_scope;
  // Under CPU autocast only bfloat16 (rdvo's --precision bf16) with float32 weights.
  const bool autocast = at::autocast::is_cpu_enabled();
  const bool bf16 = autocast && at::autocast::get_autocast_cpu_dtype() == at::kBFloat16;
  const auto wt = weight.scalar_type(), xt = x.scalar_type();
  const bool types = bf16 ? wt == torch::kFloat && (xt == torch::kFloat || xt == torch::kBFloat16)
                          : !autocast && (wt == torch::kFloat || wt == torch::kDouble) && xt == wt;
  const bool eligible = scope != nullptr && scope->impl_->mode != SharedConvMode::kOff &&
                        torch::GradMode::is_enabled() && weight.requires_grad() && types;
  if (eligible) {
    const int64_t ho = (x.size(2) + 2 * padding - weight.size(2)) / stride + 1;
    const int64_t wo = (x.size(3) + 2 * padding - weight.size(3)) / stride + 1;
    const int64_t out_elements = x.size(0) * weight.size(0) * ho * wo;
    if (DefersWeightGradient(scope->impl_->mode, weight.numel(), x.numel(), out_elements)) {
      auto [it, inserted] = scope->impl_->layers.try_emplace(weight.unsafeGetTensorImpl());
      Layer& layer = it->second;
      if (inserted) {
        layer.frames = c10::make_intrusive<FrameGradients>();
        layer.frames->stride = stride;
        layer.frames->padding = padding;
        layer.bf16 = bf16;
        const auto out = SharedWeightFunction::apply(
            weight, bias.defined() ? bias : torch::empty({0}, weight.options()), layer.frames, bf16);
        layer.weight = out[0];
        layer.bias = out[1];
      }
      TORCH_CHECK(layer.frames->stride == stride && layer.frames->padding == padding && layer.bf16 == bf16,
                  "SharedWeightConv2d: one weight used with two strides, paddings or precisions in one scope");
      return FrameConvFunction::apply(bf16 ? x.to(torch::kBFloat16) : x, layer.weight, layer.bias, layer.frames);
    }
  }
  return torch::conv2d(x, InputSlice(weight, x.size(1)), bias, Pair(stride), Pair(padding));
}

}  // namespace rdvo::model
