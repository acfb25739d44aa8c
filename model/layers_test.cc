#include "model/layers.h"

#include "model/deconv.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace rdvo::model {
namespace {

class LayersTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(0);
  }
  void TearDown() override { SetTransposedConvImpl(TransposedConvImpl::kSubPixel); }
};

// The sub-pixel rewrite must equal conv_transpose2d(stride 2, padding 1, output_padding 1) in value and in
// the gradients of input, weight and bias, for odd and even sizes.
TEST_F(LayersTest, SubPixelDeconvEqualsConvTranspose) {
  for (const auto& hw : std::vector<std::pair<int64_t, int64_t>>{{7, 9}, {1, 4}, {4, 13}, {16, 16}}) {
    auto x = torch::randn({2, 5, hw.first, hw.second}, torch::requires_grad());
    auto w = torch::randn({5, 3, 3, 3}, torch::requires_grad());
    auto b = torch::randn({3}, torch::requires_grad());
    const auto ref = torch::conv_transpose2d(x, w, b, /*stride=*/2, /*padding=*/1, /*output_padding=*/1);
    const auto g = torch::randn_like(ref);
    const auto ref_grads = torch::autograd::grad({ref}, {x, w, b}, {g});
    const auto out = SubPixelConvTranspose3x3(x, w, b);
    ASSERT_EQ(out.sizes(), ref.sizes());
    EXPECT_LT((out - ref).abs().max().item<double>(), 1e-5);
    const auto grads = torch::autograd::grad({out}, {x, w, b}, {g});
    for (size_t k = 0; k < grads.size(); ++k)
      EXPECT_LT((grads[k] - ref_grads[k]).abs().max().item<double>(), 1e-4 * (1 + ref_grads[k].abs().max().item<double>()))
          << k;
  }
}

TEST_F(LayersTest, DeconvBlockSameForBothImplementations) {
  ConvNormActOptions o(8, 4, 3);
  o.stride(2).transposed(true).norm(NormType::kGroup).norm_groups(2);
  ConvNormAct block(o);
  const auto x = torch::randn({2, 8, 16, 20});  // 320 px >= kSubPixelMinPixels: rewritten
  SetTransposedConvImpl(TransposedConvImpl::kNative);
  const auto native = block->forward(x);
  SetTransposedConvImpl(TransposedConvImpl::kSubPixel);
  const auto sub = block->forward(x);
  ASSERT_EQ(native.sizes(), (std::vector<int64_t>{2, 4, 32, 40}));
  EXPECT_LT((native - sub).abs().max().item<double>(), 1e-4);
  EXPECT_GT(native.abs().max().item<double>(), 0.1);
}

}  // namespace
}  // namespace rdvo::model
