// SharedWeightConv2d against plain autograd (torch::conv2d per frame, autograd summing the weight
// gradients) and against central finite differences; the size rule; the nets' whole-sequence gradients.
#include "model/shared_weight_conv.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <vector>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/precision.h"
#include "model/sequence.h"

namespace rdvo::model {
namespace {

double RelativeDifference(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).norm().item<double>() / std::max(b.norm().item<double>(), 1e-30);
}

// A recurrent chain like a ConvLSTM level: h_t = tanh(conv([x_t, h_{t-1}])) (h_{-1} absent: the first
// frame's input has only x's channels), loss = sum_t <h_t, r_t>.
struct Chain {
  std::vector<torch::Tensor> xs, rs;
  torch::Tensor weight, bias;
  int64_t stride = 1, padding = 1;
};

Chain MakeChain(int64_t T, int64_t B, int64_t cx, int64_t ch, int64_t H, int64_t W, torch::Dtype dtype) {
  torch::manual_seed(7);
  Chain c;
  const auto o = torch::TensorOptions().dtype(dtype);
  for (int64_t t = 0; t < T; ++t) {
    c.xs.push_back(torch::randn({B, cx, H, W}, o).requires_grad_(true));
    c.rs.push_back(torch::randn({B, ch, H, W}, o));
  }
  c.weight = (0.3 * torch::randn({ch, cx + ch, 3, 3}, o)).requires_grad_(true);
  c.bias = torch::randn({ch}, o).requires_grad_(true);
  return c;
}

torch::Tensor ChainLoss(const Chain& c, bool shared) {
  torch::Tensor h, loss = torch::zeros({}, c.weight.options());
  for (size_t t = 0; t < c.xs.size(); ++t) {
    const torch::Tensor in = h.defined() ? torch::cat({c.xs[t], h}, 1) : c.xs[t];
    const torch::Tensor y = shared ? SharedWeightConv2d(in, c.weight, c.bias, c.stride, c.padding)
                                   : torch::conv2d(in, c.weight.narrow(1, 0, in.size(1)), c.bias, c.stride, c.padding);
    h = torch::tanh(y);
    loss = loss + (h * c.rs[t]).sum();
  }
  return loss;
}

struct Grads {
  torch::Tensor loss, weight, bias;
  std::vector<torch::Tensor> xs;
};

Grads Backward(const Chain& c, std::optional<SharedConvMode> mode) {
  for (auto* p : {&c.weight, &c.bias}) const_cast<torch::Tensor*>(p)->mutable_grad() = torch::Tensor();
  for (const auto& x : c.xs) const_cast<torch::Tensor&>(x).mutable_grad() = torch::Tensor();
  Grads g;
  {
    std::optional<SharedWeightConvScope> scope;
    if (mode) scope.emplace(*mode);
    g.loss = ChainLoss(c, /*shared=*/mode.has_value());
  }  // the scope ends before backward, as RunSequence's does
  g.loss.backward();
  g.weight = c.weight.grad().clone();
  g.bias = c.bias.grad().clone();
  for (const auto& x : c.xs) g.xs.push_back(x.grad().clone());
  return g;
}

TEST(SharedWeightConv, DeferredGradientsEqualAutogradsSum) {
  const Chain c = MakeChain(/*T=*/5, /*B=*/2, /*cx=*/3, /*ch=*/4, 6, 7, torch::kFloat);
  const Grads ref = Backward(c, std::nullopt);
  const Grads all = Backward(c, SharedConvMode::kAll);
  EXPECT_EQ(all.loss.item<float>(), ref.loss.item<float>());  // forward: the same kernels
  EXPECT_LT(RelativeDifference(all.weight, ref.weight), 1e-5);
  EXPECT_LT(RelativeDifference(all.bias, ref.bias), 1e-5);
  for (size_t t = 0; t < c.xs.size(); ++t) EXPECT_LT(RelativeDifference(all.xs[t], ref.xs[t]), 1e-5) << "frame " << t;
  // The first frame's narrow input reaches only the x half of the weight: with T = 1 the h half's
  // gradient is exactly zero and the x half still matches.
  const Chain one = MakeChain(1, 2, 3, 4, 6, 7, torch::kFloat);
  const Grads one_ref = Backward(one, std::nullopt), one_all = Backward(one, SharedConvMode::kAll);
  EXPECT_EQ(one_all.weight.narrow(1, 3, 4).abs().max().item<float>(), 0.0f);
  EXPECT_LT(RelativeDifference(one_all.weight, one_ref.weight), 1e-5);
}

TEST(SharedWeightConv, StridedWithoutBiasMatchesToo) {
  Chain c = MakeChain(3, 2, 5, 5, 9, 8, torch::kFloat);
  // A stride-2 layer without bias applied to every frame (no recurrence: h would change size).
  torch::manual_seed(3);
  const torch::Tensor w = (0.3 * torch::randn({6, 5, 3, 3})).requires_grad_(true);
  auto run = [&](bool shared) {
    w.mutable_grad() = torch::Tensor();
    torch::Tensor loss = torch::zeros({});
    {
      std::optional<SharedWeightConvScope> scope;
      if (shared) scope.emplace(SharedConvMode::kAll);
      for (const auto& x : c.xs) {
        const torch::Tensor y = shared ? SharedWeightConv2d(x, w, torch::Tensor(), 2, 0) : torch::conv2d(x, w, torch::Tensor(), torch::IntArrayRef{2, 2}, torch::IntArrayRef{0, 0});
        loss = loss + y.pow(2).sum();
      }
    }
    loss.backward();
    return w.grad().clone();
  };
  const torch::Tensor ref = run(false);
  EXPECT_LT(RelativeDifference(run(true), ref), 1e-5);
}

TEST(SharedWeightConv, Bf16AutocastRunsTheFramesInBf16AndGivesFloat32Gradients) {
  if (DetectBf16Isa() == Bf16Isa::kNone) GTEST_SKIP() << "this CPU has no bf16 convolutions (no AVX-512)";
  const Chain c = MakeChain(4, 2, 3, 4, 6, 7, torch::kFloat);
  auto run = [&](bool shared) {
    c.weight.mutable_grad() = torch::Tensor();
    c.bias.mutable_grad() = torch::Tensor();
    torch::Tensor loss, first;
    {
      CastCacheScope cache;  // as RunSequence's: autocast casts the weight once
      std::optional<SharedWeightConvScope> scope;
      if (shared) scope.emplace(SharedConvMode::kAll);
      AutocastGuard bf16(Precision::kBf16);
      first = shared ? SharedWeightConv2d(c.xs[0], c.weight, c.bias, 1, 1)
                     : torch::conv2d(c.xs[0], c.weight.narrow(1, 0, 3), c.bias, 1, 1);
      loss = ChainLoss(c, shared);
    }
    loss.backward();
    return std::tuple{first, c.weight.grad().clone(), c.bias.grad().clone()};
  };
  const auto [ref_y, ref_w, ref_b] = run(false);
  const auto [y, w, b] = run(true);
  EXPECT_EQ(ref_y.scalar_type(), torch::kBFloat16);  // what autocast's conv2d gives
  EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(torch::equal(y, ref_y));
  EXPECT_EQ(w.scalar_type(), torch::kFloat);
  EXPECT_EQ(b.scalar_type(), torch::kFloat);
  // The frames' weight gradients summed inside one bf16 convolution (float32 accumulation) instead of
  // one bf16 result per frame summed in bf16: equal to bf16 rounding.
  EXPECT_LT(RelativeDifference(w, ref_w), 2e-2);
  EXPECT_LT(RelativeDifference(b, ref_b), 2e-2);
}

TEST(SharedWeightConv, CentralDifferencesInDoublePrecision) {
  const Chain c = MakeChain(3, 1, 2, 2, 4, 5, torch::kDouble);
  const Grads g = Backward(c, SharedConvMode::kAll);
  auto loss_at = [&] {
    torch::NoGradGuard no_grad;
    return ChainLoss(c, /*shared=*/false).item<double>();
  };
  const double eps = 1e-6;
  int checked = 0;
  for (auto [param, grad] : {std::pair{c.weight, g.weight}, std::pair{c.bias, g.bias}, std::pair{c.xs[0], g.xs[0]}}) {
    torch::Tensor flat = param.detach().view({-1});  // shares storage with the parameter
    const torch::Tensor gflat = grad.view({-1});
    for (int64_t i = 0; i < flat.numel(); i += 5) {
      const double v = flat[i].item<double>();
      flat[i].fill_(v + eps);
      const double up = loss_at();
      flat[i].fill_(v - eps);
      const double down = loss_at();
      flat[i].fill_(v);
      EXPECT_NEAR(gflat[i].item<double>(), (up - down) / (2 * eps), 1e-6) << "element " << i;
      ++checked;
    }
  }
  EXPECT_GT(checked, 20);
}

TEST(SharedWeightConv, PlainConvOutsideAScopeWithoutGradOrWhenOff) {
  const Chain c = MakeChain(1, 2, 3, 4, 6, 7, torch::kFloat);
  const torch::Tensor x = torch::cat({c.xs[0], torch::randn({2, 4, 6, 7})}, 1);
  const torch::Tensor ref = torch::conv2d(x, c.weight, c.bias, 1, 1);
  // No scope: torch::conv2d itself (an autograd node of the convolution, not the deferring one).
  const torch::Tensor a = SharedWeightConv2d(x, c.weight, c.bias, 1, 1);
  EXPECT_TRUE(torch::equal(a, ref));
  EXPECT_EQ(a.grad_fn()->name(), ref.grad_fn()->name());
  {
    SharedWeightConvScope off(SharedConvMode::kOff);
    EXPECT_EQ(SharedWeightConv2d(x, c.weight, c.bias, 1, 1).grad_fn()->name(), ref.grad_fn()->name());
  }
  {
    SharedWeightConvScope all(SharedConvMode::kAll);
    const torch::Tensor d = SharedWeightConv2d(x, c.weight, c.bias, 1, 1);
    EXPECT_TRUE(torch::equal(d, ref));
    EXPECT_NE(d.grad_fn()->name(), ref.grad_fn()->name());
    torch::NoGradGuard no_grad;
    EXPECT_FALSE(SharedWeightConv2d(x, c.weight, c.bias, 1, 1).requires_grad());
  }
  EXPECT_THROW(SharedWeightConv2d(torch::randn({2, 8, 6, 7}), c.weight, c.bias, 1, 1), c10::Error);  // 8 > 7 channels
}

TEST(SharedWeightConv, SizeRule) {
  // auto: the weight larger than twice a frame's input + output.
  EXPECT_TRUE(DefersWeightGradient(SharedConvMode::kAuto, 1000, 200, 299));
  EXPECT_FALSE(DefersWeightGradient(SharedConvMode::kAuto, 1000, 200, 300));
  EXPECT_TRUE(DefersWeightGradient(SharedConvMode::kAll, 1, 200, 300));
  EXPECT_FALSE(DefersWeightGradient(SharedConvMode::kOff, 1000000, 1, 1));
  EXPECT_EQ(ParseSharedConvMode("auto"), SharedConvMode::kAuto);
  EXPECT_THROW(ParseSharedConvMode("on"), std::invalid_argument);
  // The paper nets at 128x416, batch 2: the depth net's 1x4 ConvLSTM (1024 -> 2048) defers, its 32x104
  // one (256 -> 512) does not.
  EXPECT_TRUE(DefersWeightGradient(SharedConvMode::kAuto, 2048LL * 1024 * 9, 2 * 1024 * 4, 2 * 2048 * 4));
  EXPECT_FALSE(DefersWeightGradient(SharedConvMode::kAuto, 512LL * 256 * 9, 2 * 256 * 3328, 2 * 512 * 3328));
}

TEST(SharedWeightConv, NestedScopeTakesTheEnclosingMode) {
  const Chain c = MakeChain(1, 1, 3, 4, 5, 5, torch::kFloat);
  SharedWeightConvScope off(SharedConvMode::kOff);
  SharedWeightConvScope inner;  // as RunSequence's
  const torch::Tensor ref = torch::conv2d(c.xs[0], c.weight.narrow(1, 0, 3), c.bias, 1, 1);
  EXPECT_EQ(SharedWeightConv2d(c.xs[0], c.weight, c.bias, 1, 1).grad_fn()->name(), ref.grad_fn()->name());
}

// The nets over a whole sequence: every parameter's gradient with the deferred layers (all of them, and
// the default rule) equals plain autograd's.
TEST(SharedWeightConv, NetsSequenceGradientsMatchPlainAutograd) {
  ModelConfig cfg = ModelConfig::Preset("tiny");
  torch::manual_seed(1);
  DepthNet depth(cfg);
  PoseNet pose(cfg);
  const torch::Tensor images = torch::rand({2, 4, 3, cfg.height, cfg.width});
  auto grads = [&](SharedConvMode mode) {
    depth->zero_grad();
    pose->zero_grad();
    SharedWeightConvScope scope(mode);
    const SequenceOutput out = RunSequence(depth, pose, images);
    (out.inv_depth.mean() + out.pose_vec.abs().mean() + out.first_raw_pose_vec.pow(2).mean()).backward();
    std::vector<torch::Tensor> g;
    for (const auto& p : depth->parameters()) g.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    for (const auto& p : pose->parameters()) g.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
    return g;
  };
  const auto ref = grads(SharedConvMode::kOff);
  for (SharedConvMode mode : {SharedConvMode::kAll, SharedConvMode::kAuto}) {
    const auto g = grads(mode);
    ASSERT_EQ(g.size(), ref.size());
    double worst = 0;
    for (size_t i = 0; i < g.size(); ++i)
      if (ref[i].norm().item<double>() > 0) worst = std::max(worst, RelativeDifference(g[i], ref[i]));
    EXPECT_LT(worst, 1e-4) << "mode " << static_cast<int>(mode);
  }
}

}  // namespace
}  // namespace rdvo::model
