#include "model/conv_lstm.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace rdvo::model {
namespace {

class ConvLSTMTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(0);
  }
};

TEST_F(ConvLSTMTest, ForgetBiasIsOneAndOtherBiasesZero) {
  ConvLSTMCell cell(ConvLSTMCellOptions(3, 5, 3));
  const auto b = cell->conv()->bias;
  ASSERT_EQ(b.size(0), 20);
  EXPECT_EQ(b.narrow(0, 5, 5).eq(1.0).all().item<bool>(), true);
  EXPECT_DOUBLE_EQ(b.narrow(0, 0, 5).abs().sum().item<double>(), 0.0);
  EXPECT_DOUBLE_EQ(b.narrow(0, 10, 10).abs().sum().item<double>(), 0.0);
  EXPECT_EQ(cell->conv()->weight.sizes(), (std::vector<int64_t>{20, 8, 3, 3}));
}

// The cell must equal the textbook equations with gates [i, f, o, g] computed by separate ops.
TEST_F(ConvLSTMTest, MatchesReferenceEquations) {
  ConvLSTMCell cell(ConvLSTMCellOptions(2, 4, 3));
  const auto x = torch::randn({2, 2, 5, 6});
  const ConvLSTMState s0{torch::randn({2, 4, 5, 6}), torch::randn({2, 4, 5, 6})};
  auto [h, s1] = cell->forward(x, s0);
  const auto gates = torch::conv2d(torch::cat({x, s0.h}, 1), cell->conv()->weight, cell->conv()->bias, 1, 1);
  const auto chunks = gates.chunk(4, 1);
  const auto i = torch::sigmoid(chunks[0]), f = torch::sigmoid(chunks[1]), o = torch::sigmoid(chunks[2]);
  const auto g = torch::tanh(chunks[3]);
  const auto c_ref = f * s0.c + i * g;
  const auto h_ref = o * torch::tanh(c_ref);
  EXPECT_LT((s1.c - c_ref).abs().max().item<double>(), 1e-6);
  EXPECT_LT((h - h_ref).abs().max().item<double>(), 1e-6);
  EXPECT_TRUE(torch::equal(h, s1.h));
}

TEST_F(ConvLSTMTest, ZeroStateEqualsNoState) {
  ConvLSTMCell cell(ConvLSTMCellOptions(3, 4, 3));
  const auto x = torch::randn({1, 3, 4, 4});
  auto [h_none, s_none] = cell->forward(x);
  auto [h_zero, s_zero] = cell->forward(x, ConvLSTMState{torch::zeros({1, 4, 4, 4}), torch::zeros({1, 4, 4, 4})});
  // "No state" skips the h half of the kernel (all zeros times weights): equal up to float rounding.
  EXPECT_LT((h_none - h_zero).abs().max().item<double>(), 1e-6);
  EXPECT_LT((s_none.c - s_zero.c).abs().max().item<double>(), 1e-6);
  EXPECT_GT(s_none.c.abs().sum().item<double>(), 0.0);
}

// The first-frame shortcut must give the same gradients as the explicit zero state, including the
// exactly zero gradient of the kernel's h half and of the forget gate's bias.
TEST_F(ConvLSTMTest, ZeroStateShortcutHasSameGradients) {
  ConvLSTMCell cell(ConvLSTMCellOptions(3, 4, 3));
  const auto x = torch::randn({2, 3, 5, 6});
  auto grads = [&](bool explicit_zero) {
    cell->zero_grad();
    const auto xr = x.clone().requires_grad_(true);
    auto [h, s] = explicit_zero ? cell->forward(xr, ConvLSTMState{torch::zeros({2, 4, 5, 6}), torch::zeros({2, 4, 5, 6})})
                                : cell->forward(xr);
    (h.square().sum() + s.c.sum()).backward();
    return std::vector<torch::Tensor>{xr.grad().clone(), cell->conv()->weight.grad().clone(),
                                      cell->conv()->bias.grad().clone()};
  };
  const auto a = grads(false), b = grads(true);
  for (size_t k = 0; k < a.size(); ++k) EXPECT_LT((a[k] - b[k]).abs().max().item<double>(), 1e-5) << k;
  EXPECT_EQ(a[1].narrow(1, 3, 4).abs().max().item<double>(), 0.0);  // h half of the kernel
  EXPECT_GT(a[1].narrow(1, 0, 3).abs().max().item<double>(), 0.0);
  EXPECT_EQ(a[2].narrow(0, 4, 4).abs().max().item<double>(), 0.0);  // forget gate (c = 0)
}

// The fused pointwise node against the composition of ATen ops it replaced: the same forward values
// (the same kernels), and gradients w.r.t. the gates and c equal to float rounding, for a given c, c = 0
// (undefined) and outputs whose gradient is absent (only h' or only c' used).
TEST_F(ConvLSTMTest, FusedGatesEqualTheAutogradComposition) {
  const auto gates0 = torch::randn({2, 12, 5, 6}) * 2, c0 = torch::randn({2, 3, 5, 6});
  for (const bool with_c : {true, false}) {
    for (const int use : {0, 1, 2}) {  // loss on h' and c', h' only, c' only
      SCOPED_TRACE(std::string(with_c ? "c given" : "c = 0") + ", use " + std::to_string(use));
      auto run = [&](bool fused) {
        const auto gates = gates0.clone().requires_grad_(true);
        const auto c = with_c ? c0.clone().requires_grad_(true) : torch::Tensor();
        auto [h, c_next] = LstmGates(gates, c, fused);
        const auto w = torch::linspace(-1, 1, h.numel()).view(h.sizes());
        torch::Tensor loss = use == 2 ? (c_next * w).sum() : (h * w).sum() + (use == 0 ? c_next.square().sum() : torch::zeros({}));
        loss.backward();
        return std::vector<torch::Tensor>{h.detach(), c_next.detach(), gates.grad(), with_c ? c.grad() : torch::zeros({1})};
      };
      const auto a = run(true), b = run(false);
      EXPECT_TRUE(torch::equal(a[0], b[0]));
      EXPECT_TRUE(torch::equal(a[1], b[1]));
      for (size_t k = 2; k < a.size(); ++k) {
        ASSERT_TRUE(a[k].defined() && b[k].defined()) << k;
        EXPECT_LT((a[k] - b[k]).abs().max().item<double>(), 1e-6 * (1 + b[k].abs().max().item<double>())) << k;
      }
      if (!with_c) EXPECT_EQ(a[2].narrow(1, 3, 3).abs().max().item<double>(), 0.0);  // forget gate: c = 0
    }
  }
}

// The fused backward by central differences in double precision (every gate and c entry).
TEST_F(ConvLSTMTest, FusedGatesBackwardMatchesFiniteDifferences) {
  const auto opts = torch::TensorOptions().dtype(torch::kFloat64);
  const auto gates = (torch::randn({1, 8, 2, 3}, opts) * 1.5).requires_grad_(true);
  const auto c = torch::randn({1, 2, 2, 3}, opts).requires_grad_(true);
  const auto wh = torch::randn({1, 2, 2, 3}, opts), wc = torch::randn({1, 2, 2, 3}, opts);
  auto loss = [&](const torch::Tensor& g, const torch::Tensor& cc) {
    auto [h, c_next] = LstmGates(g, cc, /*fused=*/true);
    return (h * wh).sum() + (c_next * wc).sum();
  };
  loss(gates, c).backward();
  torch::NoGradGuard no_grad;
  const double eps = 1e-6;
  for (const auto* t : {&gates, &c}) {
    const auto flat = t->view(-1);
    const auto grad = t->grad().view(-1);
    for (int64_t k = 0; k < flat.numel(); ++k) {
      const double v = flat[k].item<double>();
      flat[k] = v + eps;
      const double up = loss(gates, c).item<double>();
      flat[k] = v - eps;
      const double down = loss(gates, c).item<double>();
      flat[k] = v;
      EXPECT_NEAR(grad[k].item<double>(), (up - down) / (2 * eps), 1e-7) << k;
    }
  }
}

TEST_F(ConvLSTMTest, RejectsMismatchedState) {
  ConvLSTMCell cell(ConvLSTMCellOptions(3, 4, 3));
  const auto x = torch::randn({1, 3, 4, 4});
  EXPECT_THROW(cell->forward(x, ConvLSTMState{torch::zeros({1, 5, 4, 4}), torch::zeros({1, 5, 4, 4})}),
               c10::Error);
  EXPECT_THROW(cell->forward(torch::randn({1, 2, 4, 4})), c10::Error);
  EXPECT_THROW(ConvLSTMCell(ConvLSTMCellOptions(3, 4, 2)), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::model
