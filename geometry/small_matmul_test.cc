#include "geometry/small_matmul.h"

#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "geometry/gradcheck_test_util.h"

namespace rdvo::geometry {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

class SmallMatmulTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(2);
    torch::manual_seed(11);
  }
};

double MaxRel(const torch::Tensor& a, const torch::Tensor& b) {
  return ((a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max() / b.to(torch::kFloat64).abs().max())
      .item<double>();
}

// Every shape 1..4 x 1..4, point counts with and without a tail of fewer than 8 and across several
// 256-point blocks, against the float64 product of the same float values.
TEST_F(SmallMatmulTest, OuterSumMatchesDoubleProduct) {
  for (int64_t r = 1; r <= 4; ++r)
    for (int64_t k = 1; k <= 4; ++k)
      for (int64_t n : {1, 7, 8, 256, 1000, 53248 + 5}) {
        const auto G = torch::randn({5, r, n});
        const auto X = torch::randn({5, k, n}) + 0.5;
        const auto ref = torch::bmm(G.to(torch::kFloat64), X.to(torch::kFloat64).transpose(1, 2));
        const auto got = SmallOuterSum(G, X);
        ASSERT_EQ(got.sizes(), (std::vector<int64_t>{5, r, k}));
        ASSERT_EQ(got.scalar_type(), torch::kFloat32);
        // Float partial sums over 256 points: a few float ulps of the magnitude, far below OpenBLAS's own
        // float accumulation error over 53 k points.
        EXPECT_LT((got.to(torch::kFloat64) - ref).abs().max().item<double>(),
                  1e-6 * std::max(1.0, ref.abs().max().item<double>()))
            << r << "x" << k << " n=" << n;
      }
  // float64 inputs are summed in float64 exactly as the reference does.
  const auto G = torch::randn({3, 3, 999}, kF64), X = torch::randn({3, 3, 999}, kF64);
  EXPECT_LT(MaxRel(SmallOuterSum(G, X), torch::bmm(G, X.transpose(1, 2))), 1e-14);
}

TEST_F(SmallMatmulTest, ForwardIsBmmAndGradientsMatchAutograd) {
  // M as the rotation block of 4 x 4 transforms (a non-contiguous view), as TransformPoints passes it.
  const auto T = torch::randn({6, 4, 4}).requires_grad_();
  const auto X = torch::randn({6, 3, 4099}).requires_grad_();
  const auto G = torch::randn({6, 3, 4099});
  const auto M = T.narrow(1, 0, 3).narrow(2, 0, 3);
  const auto y = SmallMatmul(M, X);
  const auto y_ref = torch::matmul(M, X);
  EXPECT_TRUE(torch::equal(y, y_ref));
  const auto grads = torch::autograd::grad({y}, {T, X}, {G});
  const auto grads_ref = torch::autograd::grad({y_ref}, {T, X}, {G});
  EXPECT_TRUE(torch::equal(grads[1], grads_ref[1]));  // dX = M^T G: the same bmm
  EXPECT_LT(MaxRel(grads[0], grads_ref[0]), 1e-5);
  EXPECT_EQ(grads[0].narrow(1, 3, 1).abs().max().item<double>(), 0.0);  // the 4th row gets nothing
}

TEST_F(SmallMatmulTest, CentralDifferencesInDoublePrecision) {
  const auto T = torch::randn({2, 4, 4}, kF64);
  const auto X = torch::randn({2, 3, 11}, kF64);
  EXPECT_TRUE(testing::Gradcheck(
      [](const std::vector<torch::Tensor>& in) { return SmallMatmul(in[0].narrow(1, 0, 3).narrow(2, 0, 3), in[1]); },
      {T, X}));
  const auto M = torch::randn({3, 2, 4}, kF64);
  const auto X4 = torch::randn({3, 4, 9}, kF64);
  EXPECT_TRUE(testing::Gradcheck([](const std::vector<torch::Tensor>& in) { return SmallMatmul(in[0], in[1]); },
                                 {M, X4}));
}

TEST_F(SmallMatmulTest, OnlyTheRequestedGradients) {
  const auto K = torch::randn({2, 3, 3});
  const auto X = torch::randn({2, 3, 50}).requires_grad_();
  SmallMatmul(K, X).sum().backward();
  EXPECT_TRUE(X.grad().defined());
  EXPECT_TRUE(torch::allclose(X.grad(), K.transpose(1, 2).sum(2, true).expand({2, 3, 50})));
  const auto R = torch::randn({2, 3, 3}).requires_grad_();
  SmallMatmul(R, torch::ones({2, 3, 50})).sum().backward();
  EXPECT_TRUE(torch::allclose(R.grad(), torch::full({2, 3, 3}, 50.0)));
}

TEST_F(SmallMatmulTest, UnderAutocastIsMatmul) {
  const auto R = torch::randn({2, 3, 3}).requires_grad_();
  const auto X = torch::randn({2, 3, 40}).requires_grad_();
  at::autocast::set_cpu_enabled(true);
  at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
  const auto y = SmallMatmul(R, X);
  const auto y_ref = torch::matmul(R, X);
  at::autocast::set_cpu_enabled(false);
  at::autocast::clear_cache();
  EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(torch::equal(y, y_ref));
  y.sum().backward();  // a bfloat16 gradient reaches the float32 leaves
  EXPECT_EQ(R.grad().scalar_type(), torch::kFloat32);
}

TEST_F(SmallMatmulTest, RejectsBadOperands) {
  EXPECT_THROW(SmallMatmul(torch::randn({2, 5, 3}), torch::randn({2, 3, 9})), c10::Error);  // 5 rows
  EXPECT_THROW(SmallMatmul(torch::randn({2, 3, 3}), torch::randn({1, 3, 9})), c10::Error);  // batch
  EXPECT_THROW(SmallMatmul(torch::randn({2, 3, 2}), torch::randn({2, 3, 9})), c10::Error);  // inner
  EXPECT_THROW(SmallMatmul(torch::randn({2, 3, 3}), torch::randn({2, 3, 9}, kF64)), c10::Error);  // dtype
  EXPECT_THROW(SmallMatmul(torch::randn({3, 3}), torch::randn({3, 9})), c10::Error);  // not batched
  EXPECT_THROW(SmallOuterSum(torch::randn({2, 3, 9}), torch::randn({2, 3, 8})), c10::Error);
}

}  // namespace
}  // namespace rdvo::geometry
