// Convolutions whose weights every frame of a sequence shares (the nets run once per frame with the
// same parameters), with the weight gradient computed once per sequence instead of once per frame.
//
// Autograd's graph of a T-frame sequence has T convolution nodes per layer; each computes its frame's
// weight gradient (a weight-sized result, reordered from oneDNN's blocked layout) and autograd sums the
// T of them (T weight-sized additions). For the paper nets' deep ConvLSTM gate convolutions (1x4 to 8x26
// pixels, up to 1024 -> 2048 channels: 69 of the 79 M parameters) that weight-sized work, not the
// arithmetic, is the cost. Inside a SharedWeightConvScope each such frame's node computes only its
// input gradient and keeps (input, output gradient); one node per layer and sequence, which autograd
// runs after all frames' nodes, computes the weight and bias gradients of all frames as one batch of
// T x B and hands them to the parameters. The result is the same sum (to float rounding).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

namespace rdvo::model {

// Which convolutions defer their weight gradient inside a scope (RDVO_SHARED_CONV=off|auto|all; default
// auto): kAuto those whose weight has more elements than kSharedConvWeightFactor x (a frame's input +
// output elements): the deferred node keeps those two per frame until the sequence's backward, the
// per-frame node does weight-sized work.
enum class SharedConvMode { kOff, kAuto, kAll };
inline constexpr double kSharedConvWeightFactor = 2.0;
SharedConvMode SharedConvModeFromEnv();  // read once; throws std::invalid_argument on another value
SharedConvMode ParseSharedConvMode(const std::string& s);

// RAII: while a scope lives on this thread, SharedWeightConv2d defers eligible weight gradients. Open one
// per graph (model::RunSequence opens one per call): the weights must not change while it lives, and
// backward may run after it ended. Scopes nest (the innermost is current); without a mode a scope takes
// the enclosing scope's, or SharedConvModeFromEnv() (so a caller can choose the mode of RunSequence's).
class SharedWeightConvScope {
 public:
  explicit SharedWeightConvScope(std::optional<SharedConvMode> mode = std::nullopt);
  ~SharedWeightConvScope();
  SharedWeightConvScope(const SharedWeightConvScope&) = delete;
  SharedWeightConvScope& operator=(const SharedWeightConvScope&) = delete;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  SharedWeightConvScope* previous_;
  friend torch::Tensor SharedWeightConv2d(const torch::Tensor&, const torch::Tensor&, const torch::Tensor&, int64_t,
                                          int64_t);
};

// torch::conv2d(x, weight.narrow(1, 0, x.size(1)), bias, stride, padding) (dilation 1, groups 1; bias may
// be undefined). x may have fewer channels than the weight: it then stands for x zero-padded to the
// weight's input channels (the ConvLSTM's first frame, whose h is zero). Deferred (see above) inside a
// scope with grad mode on and weights that require grad: float32 (or float64) with CPU autocast off, or
// float32 under bf16 autocast (the frames then run in bfloat16, as autocast's conv2d would, with the weight
// cast once per scope and the one weight gradient cast back to float32); otherwise exactly torch::conv2d.
torch::Tensor SharedWeightConv2d(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                 int64_t stride, int64_t padding);

// Whether a convolution of weight [Co,Ci,k,k] on x [B,Ci',H,W] giving [B,Co,Ho,Wo] defers under `mode`.
bool DefersWeightGradient(SharedConvMode mode, int64_t weight_elements, int64_t input_elements,
                          int64_t output_elements);

}  // namespace rdvo::model
