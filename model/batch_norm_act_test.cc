// model/batch_norm_act.h against ATen's composition (torch::batch_norm + the activation, float32; the
// bfloat16 input as ConvNormAct's cast to float32 before it), in training and eval, with and without gamma,
// on the AVX2 and the scalar loops; bfloat16 rounding of dx bit for bit against c10::BFloat16; stability
// with a large mean against float64; ConvNormAct's use of it.
#include "model/batch_norm_act.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <tuple>
#include <vector>

#include "model/layers.h"

namespace rdvo::model {
namespace {

struct Result {
  torch::Tensor y, dx, dw, db, running_mean, running_var;
};

torch::Tensor Activate(const torch::Tensor& z, Activation act, double slope) {
  switch (act) {
    case Activation::kLeakyRelu: return torch::leaky_relu(z, slope);
    case Activation::kRelu: return torch::relu(z);
    case Activation::kNone: return z;
  }
  return z;
}

// fused: BatchNormAct; otherwise the ATen composition. x_dtype: the input's dtype (float32 or bfloat16).
Result RunBn(bool fused, const torch::Tensor& x0, const torch::Tensor& gy, bool with_weight, bool training,
           Activation act, double slope, torch::ScalarType x_dtype = torch::kFloat32, double eps = 1e-3) {
  const int64_t C = x0.size(1);
  torch::manual_seed(3);
  torch::Tensor w = (torch::rand({C}) + 0.5).requires_grad_(with_weight);
  torch::Tensor b = (torch::rand({C}) - 0.5).requires_grad_(true);
  torch::Tensor rm = torch::rand({C}) - 0.5, rv = torch::rand({C}) + 0.5;
  torch::Tensor x = x0.to(x_dtype).detach().requires_grad_(true);
  torch::Tensor y;
  if (fused) {
    y = BatchNormAct(x, with_weight ? w : torch::Tensor(), b, rm, rv, training, 0.01, eps, act, slope);
  } else {
    y = Activate(torch::batch_norm(x.to(torch::kFloat32), with_weight ? w : torch::Tensor(), b, rm, rv, training, 0.01,
                                   eps, false),
                 act, slope);
  }
  EXPECT_EQ(y.scalar_type(), torch::kFloat32);
  y.backward(gy);
  return {y.detach(), x.grad(), with_weight ? w.grad() : torch::Tensor(), b.grad(), rm, rv};
}

void ExpectClose(const torch::Tensor& a, const torch::Tensor& b, double rtol, double atol, const std::string& what) {
  ASSERT_TRUE(a.defined() && b.defined()) << what;
  ASSERT_EQ(a.sizes(), b.sizes()) << what;
  const torch::Tensor af = a.to(torch::kFloat64), bf = b.to(torch::kFloat64);
  const double err = ((af - bf).abs() - rtol * bf.abs()).max().item<double>();
  EXPECT_LE(err, atol) << what << ": max |a - b| = " << (af - bf).abs().max().item<double>();
}

class BatchNormActTest : public ::testing::TestWithParam<bool> {  // param: scalar loops forced
 protected:
  void SetUp() override { internal::ForceScalarBatchNormAct(GetParam()); }
  void TearDown() override { internal::ForceScalarBatchNormAct(false); }
};

TEST_P(BatchNormActTest, Float32EqualsTheComposition) {
  torch::manual_seed(0);
  // Odd pixel counts exercise the loops' tails; [2, 32, 16, 52] is a paper-sized level.
  for (const auto& sizes : std::vector<std::vector<int64_t>>{{2, 5, 7, 9}, {3, 4, 1, 3}, {2, 32, 16, 52}, {1, 3, 1, 2}})
    for (const bool training : {true, false})
      for (const bool with_weight : {true, false})
        for (const auto& [act, slope] :
             std::vector<std::pair<Activation, double>>{{Activation::kLeakyRelu, 0.2}, {Activation::kRelu, 0.0},
                                                        {Activation::kNone, 0.0}}) {
          const torch::Tensor x = torch::randn(sizes) * 2 + 0.7, gy = torch::randn(sizes);
          SCOPED_TRACE(std::string(training ? "train" : "eval") + (with_weight ? " gamma" : " no gamma") +
                       " act " + std::to_string(static_cast<int>(act)) + " " + std::to_string(sizes[3]));
          const Result f = RunBn(true, x, gy, with_weight, training, act, slope);
          const Result r = RunBn(false, x, gy, with_weight, training, act, slope);
          ExpectClose(f.y, r.y, 1e-5, 1e-5, "y");
          ExpectClose(f.dx, r.dx, 1e-4, 1e-5, "dx");
          ExpectClose(f.db, r.db, 1e-5, 1e-4, "d beta");
          if (with_weight) ExpectClose(f.dw, r.dw, 1e-5, 1e-4, "d gamma");
          ExpectClose(f.running_mean, r.running_mean, 1e-6, 1e-6, "running mean");
          ExpectClose(f.running_var, r.running_var, 1e-6, 1e-6, "running var");
        }
}

TEST_P(BatchNormActTest, Bfloat16InputEqualsTheCastComposition) {
  torch::manual_seed(1);
  for (const bool training : {true, false}) {
    const torch::Tensor x = torch::randn({2, 24, 9, 13}), gy = torch::randn({2, 24, 9, 13});
    const Result f = RunBn(true, x, gy, true, training, Activation::kLeakyRelu, 0.2, torch::kBFloat16);
    const Result r = RunBn(false, x, gy, true, training, Activation::kLeakyRelu, 0.2, torch::kBFloat16);
    EXPECT_EQ(f.dx.scalar_type(), torch::kBFloat16);
    ExpectClose(f.y, r.y, 1e-5, 1e-5, "y");
    ExpectClose(f.dx, r.dx, 1.0 / 128, 1e-3, "dx (bfloat16)");  // one bfloat16 ulp of rounding apart
    ExpectClose(f.dw, r.dw, 1e-4, 1e-3, "d gamma");
    ExpectClose(f.db, r.db, 1e-4, 1e-3, "d beta");
    ExpectClose(f.running_var, r.running_var, 1e-6, 1e-6, "running var");
  }
}

TEST_P(BatchNormActTest, Bfloat16GradientRoundsAsC10) {
  // Eval, gamma 1, running var 1, eps 0, no activation: dx = gy exactly in float32, so the stored bfloat16 dx
  // must be c10's rounding of gy bit for bit: halfway cases (ties to even), infinities, denormals; NaN stays NaN.
  std::vector<float> values;
  for (uint32_t bits : {0x3F808000u, 0x3F818000u, 0x3F807FFFu, 0x3F808001u, 0x7F7FFFFFu, 0x00000001u, 0x80008000u,
                        0x7F800000u, 0xFF800000u, 0x7FC00001u, 0x00000000u, 0x80000000u}) {
    float f;
    std::memcpy(&f, &bits, sizeof f);
    values.push_back(f);
  }
  torch::manual_seed(2);
  const torch::Tensor random = torch::randn({64}) * 1e3;
  for (int64_t i = 0; i < random.numel(); ++i) values.push_back(random[i].item<float>());
  const auto n = static_cast<int64_t>(values.size());
  const torch::Tensor gy = torch::from_blob(values.data(), {1, 1, 1, n}, torch::kFloat32).clone();
  torch::Tensor x = torch::zeros({1, 1, 1, n}, torch::kBFloat16).requires_grad_(true);
  const torch::Tensor one = torch::ones({1}), zero = torch::zeros({1});
  BatchNormAct(x, one, zero.clone().requires_grad_(true), zero.clone(), one.clone(), /*training=*/false, 0.01,
               /*eps=*/0.0, Activation::kNone, 0.0)
      .backward(gy);
  const torch::Tensor expected = gy.to(torch::kBFloat16);
  const auto* got = x.grad().data_ptr<c10::BFloat16>();
  const auto* want = expected.data_ptr<c10::BFloat16>();
  for (int64_t i = 0; i < n; ++i) {
    if (std::isnan(values[i])) {
      EXPECT_TRUE(std::isnan(static_cast<float>(got[i]))) << "value " << i;  // NaN payloads may differ
    } else {  // bit for bit, except that -0 and +0 compare equal (dx = g + 0 turns -0 into +0)
      EXPECT_EQ(static_cast<float>(got[i]), static_cast<float>(want[i])) << "value " << i << " = " << values[i];
      if (values[i] != 0) EXPECT_EQ(got[i].x, want[i].x) << "value " << i << " = " << values[i];
    }
  }
}

TEST_P(BatchNormActTest, LargeMeanAgainstFloat64) {
  // The variance about a per-channel shift: a mean of 1000 with unit spread must not cancel.
  torch::manual_seed(4);
  const torch::Tensor x = torch::randn({2, 3, 20, 30}) + 1000, gy = torch::randn({2, 3, 20, 30});
  torch::Tensor b = torch::zeros({3}), rm = torch::zeros({3}), rv = torch::ones({3});
  const torch::Tensor y = BatchNormAct(x, torch::Tensor(), b, rm, rv, true, 0.01, 1e-3, Activation::kNone, 0.0);
  torch::Tensor rm64 = torch::zeros({3}, torch::kFloat64), rv64 = torch::ones({3}, torch::kFloat64);
  const torch::Tensor ref = torch::batch_norm(x.to(torch::kFloat64), {}, torch::zeros({3}, torch::kFloat64), rm64, rv64,
                                              true, 0.01, 1e-3, false);
  ExpectClose(y, ref, 0, 2e-3, "y vs float64");
  ExpectClose(rv, rv64, 1e-5, 1e-5, "running var vs float64");
}

INSTANTIATE_TEST_SUITE_P(Loops, BatchNormActTest, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& p) { return p.param ? "Scalar" : "Avx2"; });

TEST(BatchNormAct, RejectsBadInput) {
  const torch::Tensor v = torch::zeros({4}), rv = torch::ones({4});
  EXPECT_THROW(BatchNormAct(torch::zeros({2, 4, 3}), v, v, v, rv, true, 0.01, 1e-3, Activation::kRelu, 0),
               c10::Error);  // not 4-d
  EXPECT_THROW(BatchNormAct(torch::zeros({2, 4, 3, 3}, torch::kFloat64), v, v, v, rv, true, 0.01, 1e-3,
                            Activation::kRelu, 0),
               c10::Error);  // float64
  EXPECT_THROW(BatchNormAct(torch::zeros({2, 3, 3, 3}), v, v, v, rv, true, 0.01, 1e-3, Activation::kRelu, 0),
               c10::Error);  // channel count
  EXPECT_THROW(BatchNormAct(torch::zeros({1, 4, 1, 1}), v, v, v, rv, true, 0.01, 1e-3, Activation::kRelu, 0),
               c10::Error);  // one value per channel in training
  EXPECT_NO_THROW(BatchNormAct(torch::zeros({1, 4, 1, 1}), v, v, v, rv, false, 0.01, 1e-3, Activation::kRelu, 0));
  EXPECT_THROW(BatchNormAct(torch::zeros({2, 4, 3, 3}), v, v, v, rv, true, 0.01, 1e-3, Activation::kLeakyRelu, 2.0),
               c10::Error);  // slope
}

TEST(BatchNormAct, ConvNormActUsesItWithTheModulesState) {
  if (!UseFusedBatchNormAct()) GTEST_SKIP() << "RDVO_NORM_ACT=aten";
  torch::manual_seed(5);
  for (const bool scale : {true, false}) {
    ConvNormAct layer(ConvNormActOptions(3, 8, 3).stride(2).norm(NormType::kBatch).bn_scale(scale).bn_momentum(0.01)
                          .norm_eps(1e-3).activation(Activation::kLeakyRelu).leaky_slope(0.2));
    layer->train();
    const torch::Tensor x = torch::randn({2, 3, 11, 17});
    {
      torch::NoGradGuard no_grad;  // a first call: the running statistics move away from (0, 1)
      layer->forward(torch::randn({2, 3, 11, 17}) * 3 + 1);
    }
    // The reference from the layer's own parameters and buffers before the call.
    torch::Tensor rm, rv, w, b, cw;
    for (const auto& p : layer->named_parameters()) {
      if (p.key() == "conv.weight") cw = p.value().detach().clone();
      if (p.key() == "norm.weight") w = p.value().detach().clone();
      if (p.key() == "norm.bias") b = p.value().detach().clone();
    }
    for (const auto& p : layer->named_buffers()) {
      if (p.key() == "norm.running_mean") rm = p.value().clone();
      if (p.key() == "norm.running_var") rv = p.value().clone();
    }
    ASSERT_TRUE(cw.defined() && b.defined() && rm.defined() && rv.defined());
    ASSERT_EQ(w.defined(), scale);
    const torch::Tensor xr = x.clone().requires_grad_(true), cwr = cw.clone().requires_grad_(true),
                        wr = scale ? w.clone().requires_grad_(true) : torch::Tensor(), br = b.clone().requires_grad_(true);
    const torch::Tensor ref =
        torch::leaky_relu(torch::batch_norm(torch::conv2d(xr, cwr, {}, 2, 1), wr, br, rm, rv, true, 0.01, 1e-3, false),
                          0.2);
    const torch::Tensor xf = x.clone().requires_grad_(true);
    const torch::Tensor y = layer->forward(xf);
    ExpectClose(y, ref, 1e-5, 1e-5, scale ? "y (gamma)" : "y (no gamma)");
    // Backward through the layer: the input's, the convolution's and the norm's gradients.
    const torch::Tensor gy = torch::randn(ref.sizes());
    ref.backward(gy);
    y.backward(gy);
    ExpectClose(xf.grad(), xr.grad(), 1e-4, 1e-5, "d input");
    for (const auto& p : layer->named_parameters()) {
      if (p.key() == "conv.weight") ExpectClose(p.value().grad(), cwr.grad(), 1e-4, 1e-5, "d conv weight");
      if (p.key() == "norm.weight") ExpectClose(p.value().grad(), wr.grad(), 1e-4, 1e-5, "d gamma");
      if (p.key() == "norm.bias") ExpectClose(p.value().grad(), br.grad(), 1e-4, 1e-5, "d beta");
    }
    for (const auto& p : layer->named_buffers()) {
      if (p.key() == "norm.running_mean") ExpectClose(p.value(), rm, 1e-6, 1e-6, "running mean");
      if (p.key() == "norm.running_var") ExpectClose(p.value(), rv, 1e-6, 1e-6, "running var");
      if (p.key() == "norm.num_batches_tracked") EXPECT_EQ(p.value().item<int64_t>(), 2);
    }
    layer->eval();
    layer->forward(x);
    for (const auto& p : layer->named_buffers())
      if (p.key() == "norm.num_batches_tracked") EXPECT_EQ(p.value().item<int64_t>(), 2);  // eval: unchanged
  }
}

}  // namespace
}  // namespace rdvo::model
namespace rdvo::model {
namespace {

TEST(BatchNormAct, GradientThroughAConcatenationEqualsTheComposition) {
  // ConvNormAct's output reaches the ConvLSTM through cat[x, h]: the gradient arrives as a channel slice.
  torch::manual_seed(9);
  const torch::Tensor x = torch::randn({2, 8, 6, 10}), h = torch::randn({2, 5, 6, 10}), k = torch::randn({4, 13, 3, 3});
  const torch::Tensor w = torch::rand({8}) + 0.5, b = torch::rand({8});
  auto run = [&](bool fused) {
    torch::Tensor xr = x.clone().requires_grad_(true), wr = w.clone().requires_grad_(true),
                  br = b.clone().requires_grad_(true);
    torch::Tensor rm = torch::zeros({8}), rv = torch::ones({8});
    const torch::Tensor y = fused ? BatchNormAct(xr, wr, br, rm, rv, true, 0.01, 1e-3, Activation::kLeakyRelu, 0.2)
                                  : torch::leaky_relu(torch::batch_norm(xr, wr, br, rm, rv, true, 0.01, 1e-3, false), 0.2);
    torch::conv2d(torch::cat({y, h}, 1), k, {}, 1, 1).square().sum().backward();
    return std::vector<torch::Tensor>{xr.grad(), wr.grad(), br.grad()};
  };
  const auto f = run(true), r = run(false);
  ExpectClose(f[0], r[0], 1e-4, 1e-4, "dx");
  ExpectClose(f[1], r[1], 1e-4, 1e-3, "d gamma");
  ExpectClose(f[2], r[2], 1e-4, 1e-3, "d beta");
}

TEST(BatchNormAct, CancellingGradientAgainstFloat64) {
  // Behind a BatchNorm the output gradient of a layer nearly sums to zero per channel (d beta is a small
  // difference of large sums): the double accumulation keeps d beta, d gamma and dx at least as close to
  // float64 as ATen's float32 composition.
  torch::manual_seed(9);
  const torch::Tensor x = torch::randn({2, 8, 32, 104});
  torch::Tensor gy = torch::randn({2, 8, 32, 104});
  gy = gy - gy.mean({0, 2, 3}, true) + 1e-4;
  const torch::Tensor w = torch::rand({8}) + 0.5, b = torch::rand({8});
  auto run = [&](int mode) {  // 0 fused, 1 ATen float32, 2 ATen float64
    const auto dt = mode == 2 ? torch::kFloat64 : torch::kFloat32;
    torch::Tensor xr = x.to(dt).detach().clone().requires_grad_(true),
                  wr = w.to(dt).detach().clone().requires_grad_(true), br = b.to(dt).detach().clone().requires_grad_(true);
    torch::Tensor rm = torch::zeros({8}, dt), rv = torch::ones({8}, dt);
    const torch::Tensor y = mode == 0 ? BatchNormAct(xr, wr, br, rm, rv, true, 0.01, 1e-3, Activation::kNone, 0.0)
                                      : torch::batch_norm(xr, wr, br, rm, rv, true, 0.01, 1e-3, false);
    y.backward(gy.to(dt));
    return std::vector<torch::Tensor>{xr.grad().to(torch::kFloat64), wr.grad().to(torch::kFloat64),
                                      br.grad().to(torch::kFloat64)};
  };
  const auto f = run(0), a = run(1), r = run(2);
  for (int i = 0; i < 3; ++i) {
    const double fused_err = (f[i] - r[i]).abs().max().item<double>(), aten_err = (a[i] - r[i]).abs().max().item<double>();
    EXPECT_LE(fused_err, std::max(aten_err, 1e-6 * r[i].abs().max().item<double>())) << "gradient " << i;
  }
}

}  // namespace
}  // namespace rdvo::model
