#include "geometry/composite.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "geometry/camera.h"
#include "geometry/flow.h"
#include "geometry/se3.h"
#include "geometry/se3_eigen.h"

namespace rdvo::geometry {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

class CompositeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(13);
  }
};

double MaxAbs(const torch::Tensor& x) { return x.abs().max().item<double>(); }

TEST_F(CompositeTest, ChainEqualsExplicitProduct) {
  const int64_t B = 2, N = 10;
  const torch::Tensor P_rel = SE3Exp(torch::randn({B, N, 6}, kF64) * 0.3);
  const torch::Tensor out = CompositePoses(P_rel);
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{B, N, N, 4, 4}));
  int pairs_below = 0;
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t t = 0; t < N; ++t) {
      for (int64_t i = 0; i < N; ++i) {
        // Explicit chain: P_{t->i} = P_{i+1->i} ... P_{t->t-1} for i < t.
        torch::Tensor expected = torch::eye(4, kF64);
        for (int64_t k = std::min(i, t) + 1; k <= std::max(i, t); ++k) expected = torch::matmul(expected, P_rel[b][k]);
        if (i > t) expected = torch::inverse(expected);
        EXPECT_LT(MaxAbs(out[b][t][i] - expected), 1e-12) << "b " << b << " t " << t << " i " << i;
        pairs_below += (b == 0 && i < t);
      }
    }
  }
  EXPECT_EQ(pairs_below, 45);
  // Diagonal is exactly the identity; P_{t->i} P_{i->t} = I.
  for (int64_t t = 0; t < N; ++t) EXPECT_EQ(MaxAbs(out[1][t][t] - torch::eye(4, kF64)), 0.0);
  EXPECT_LT(MaxAbs(torch::matmul(out[0][7][2], out[0][2][7]) - torch::eye(4, kF64)), 1e-12);
  // P_rel[:, 0] is ignored.
  torch::Tensor P_rel2 = P_rel.clone();
  P_rel2.select(1, 0).copy_(SE3Exp(torch::randn({B, 6}, kF64)));
  EXPECT_EQ(MaxAbs(CompositePoses(P_rel2) - out), 0.0);
  // Eigen cross-check of one long pair.
  Eigen::Matrix4d chain = Eigen::Matrix4d::Identity();
  for (int k = 1; k <= 9; ++k) {
    Eigen::Matrix4d M;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) M(r, c) = P_rel[0][k][r][c].item<double>();
    chain = SE3ComposeEigen(chain, M);
  }
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(out[0][9][0][r][c].item<double>(), chain(r, c), 1e-12);
  EXPECT_THROW(CompositePoses(torch::zeros({2, 3, 3, 3}, kF64)), c10::Error);
}

TEST_F(CompositeTest, ForwardMotionFlowMatchesAnalytic) {
  // Camera moving forward 0.5 m per frame: points of view t are 0.5 m further in view t-1, so
  // P_{t->t-1} = [I | (0, 0, 0.5)].
  const int64_t N = 4, H = 9, W = 11;
  torch::Tensor P_rel = SE3Identity({1, N}, kF64);
  P_rel.select(-1, 3).select(-1, 2).fill_(0.5);
  const torch::Tensor P = CompositePoses(P_rel);
  EXPECT_NEAR(P[0][3][0][2][3].item<double>(), 1.5, 1e-15);    // P_{3->0}
  EXPECT_NEAR(P[0][0][3][2][3].item<double>(), -1.5, 1e-15);   // P_{0->3}
  // Flow from view 0 to view 3 (which is 1.5 m ahead) of a point at depth Z:
  // u' - cx = (u - cx) * Z / (Z - t_z), t_z = 1.5.
  const PinholeIntrinsics intr{12.0, 13.0, 5.0, 4.0};
  const double Z = 6.0, tz = 1.5;
  const torch::Tensor depth = torch::full({1, 1, H, W}, Z, kF64);
  const torch::Tensor flow = RigidFlow(depth, P[0][0][3].unsqueeze(0), MakeK(intr, kF64).unsqueeze(0));
  for (int64_t v = 0; v < H; ++v)
    for (int64_t u = 0; u < W; ++u) {
      EXPECT_NEAR(flow[0][0][v][u].item<double>(), (u - intr.cx) * Z / (Z - tz) - (u - intr.cx), 1e-12);
      EXPECT_NEAR(flow[0][1][v][u].item<double>(), (v - intr.cy) * Z / (Z - tz) - (v - intr.cy), 1e-12);
    }
  // The principal point does not move; a pixel 3 columns right of it moves by 3 * (6/4.5 - 1) = 1.
  EXPECT_NEAR(flow[0][0][4][5].item<double>(), 0.0, 1e-12);
  EXPECT_NEAR(flow[0][0][4][8].item<double>(), 1.0, 1e-12);
}

TEST_F(CompositeTest, ViewWeights) {
  EXPECT_DOUBLE_EQ(ViewWeight(1, ViewWeightScheme::kPaper), 1.0);
  EXPECT_DOUBLE_EQ(ViewWeight(2, ViewWeightScheme::kPaper), 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(ViewWeight(3, ViewWeightScheme::kPaper), 1.0 / 7.0);
  EXPECT_DOUBLE_EQ(ViewWeight(9, ViewWeightScheme::kPaper), 1.0 / 511.0);
  EXPECT_DOUBLE_EQ(ViewWeight(1, ViewWeightScheme::kOfficial), 0.1);
  EXPECT_DOUBLE_EQ(ViewWeight(2, ViewWeightScheme::kOfficial), 0.05);
  EXPECT_DOUBLE_EQ(ViewWeight(4, ViewWeightScheme::kOfficial), 0.0125);
  EXPECT_DOUBLE_EQ(ViewWeight(0, ViewWeightScheme::kPaper), 0.0);
  EXPECT_DOUBLE_EQ(ViewWeight(0, ViewWeightScheme::kOfficial, 0.25), 0.25);
  EXPECT_THROW(ViewWeight(-1, ViewWeightScheme::kPaper), std::invalid_argument);
  EXPECT_EQ(ParseViewWeightScheme("paper"), ViewWeightScheme::kPaper);
  EXPECT_EQ(ParseViewWeightScheme("official"), ViewWeightScheme::kOfficial);
  EXPECT_THROW(ParseViewWeightScheme("uniform"), std::invalid_argument);
  const torch::Tensor M = ViewWeightMatrix(4, ViewWeightScheme::kPaper, 0.5);
  ASSERT_EQ(M.sizes(), (std::vector<int64_t>{4, 4}));
  EXPECT_EQ(M.scalar_type(), torch::kFloat64);
  EXPECT_DOUBLE_EQ(M[0][0].item<double>(), 0.5);
  EXPECT_DOUBLE_EQ(M[3][1].item<double>(), 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(M[0][3].item<double>(), 1.0 / 7.0);
  EXPECT_EQ(MaxAbs(M - M.t()), 0.0);
}

}  // namespace
}  // namespace rdvo::geometry
