#include "geometry/camera.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "geometry/gradcheck_test_util.h"

namespace rdvo::geometry {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

class CameraTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(11);
  }
};

double MaxAbs(const torch::Tensor& x) { return x.abs().max().item<double>(); }

const PinholeIntrinsics kIntr{718.856, 720.5, 607.1928, 185.2157};

// Random points in front of the camera, [1, 3, h, w].
torch::Tensor RandomPoints(int64_t h, int64_t w) {
  torch::Tensor p = torch::randn({1, 3, h, w}, kF64);
  p.select(1, 2).uniform_(2.0, 30.0);
  return p;
}

TEST_F(CameraTest, IntrinsicsCheckAndConversions) {
  EXPECT_NO_THROW(kIntr.Check());
  EXPECT_THROW((PinholeIntrinsics{0, 1, 0, 0}.Check()), std::invalid_argument);
  EXPECT_THROW((PinholeIntrinsics{1, -1, 0, 0}.Check()), std::invalid_argument);
  EXPECT_THROW((PinholeIntrinsics{1, 1, std::nan(""), 0}.Check()), std::invalid_argument);
  const PinholeIntrinsics back = PinholeIntrinsics::FromK(kIntr.K());
  EXPECT_EQ(back.fx, kIntr.fx);
  EXPECT_EQ(back.cy, kIntr.cy);
  Eigen::Matrix3d skewed = kIntr.K();
  skewed(0, 1) = 0.5;
  EXPECT_THROW(PinholeIntrinsics::FromK(skewed), std::invalid_argument);
  const torch::Tensor K = MakeK(kIntr, kF64);
  EXPECT_EQ(K[0][0].item<double>(), kIntr.fx);
  EXPECT_EQ(K[1][2].item<double>(), kIntr.cy);
  EXPECT_EQ(K[2][2].item<double>(), 1.0);
  EXPECT_EQ(MakeK(kIntr).scalar_type(), torch::kFloat32);
}

TEST_F(CameraTest, ResizedUsesPixelCentreRule) {
  // KITTI 1242x375 -> 416x128.
  const PinholeIntrinsics r = kIntr.Resized(1242, 375, 416, 128);
  const double sx = 416.0 / 1242.0, sy = 128.0 / 375.0;
  EXPECT_DOUBLE_EQ(r.fx, kIntr.fx * sx);
  EXPECT_DOUBLE_EQ(r.fy, kIntr.fy * sy);
  EXPECT_DOUBLE_EQ(r.cx, (kIntr.cx + 0.5) * sx - 0.5);
  EXPECT_DOUBLE_EQ(r.cy, (kIntr.cy + 0.5) * sy - 0.5);
  const PinholeIntrinsics c = kIntr.Cropped(10.0, 4.5);
  EXPECT_DOUBLE_EQ(c.cx, kIntr.cx - 10.0);
  EXPECT_DOUBLE_EQ(c.cy, kIntr.cy - 4.5);
  EXPECT_THROW(kIntr.Resized(0, 375, 416, 128), std::invalid_argument);
  // Torch forms agree with the struct.
  const torch::Tensor K_resized = ResizeK(MakeK(kIntr, kF64).unsqueeze(0), sx, sy);
  EXPECT_LT(MaxAbs(K_resized[0] - MakeK(r, kF64)), 1e-12);
  EXPECT_LT(MaxAbs(CropK(MakeK(kIntr, kF64), 10.0, 4.5) - MakeK(c, kF64)), 1e-12);
}

TEST_F(CameraTest, ProjectingWithResizedKEqualsResizedPixels) {
  const torch::Tensor K = MakeK(kIntr, kF64).unsqueeze(0);
  const torch::Tensor points = RandomPoints(4, 5);
  const torch::Tensor px = Project(points, K).pixels;
  for (auto [sx, sy] : {std::pair<double, double>{416.0 / 1242.0, 128.0 / 375.0}, {0.5, 0.5}, {2.0, 3.0}}) {
    const torch::Tensor px_resized = Project(points, ResizeK(K, sx, sy)).pixels;
    const torch::Tensor expected_u = (px.select(1, 0) + 0.5) * sx - 0.5;
    const torch::Tensor expected_v = (px.select(1, 1) + 0.5) * sy - 0.5;
    EXPECT_LT(MaxAbs(px_resized.select(1, 0) - expected_u), 1e-9);
    EXPECT_LT(MaxAbs(px_resized.select(1, 1) - expected_v), 1e-9);
  }
  // Cropping shifts the pixels.
  const torch::Tensor px_crop = Project(points, CropK(K, 7.0, 3.0)).pixels;
  EXPECT_LT(MaxAbs(px_crop.select(1, 0) - (px.select(1, 0) - 7.0)), 1e-9);
  EXPECT_LT(MaxAbs(px_crop.select(1, 1) - (px.select(1, 1) - 3.0)), 1e-9);
}

// That the pixel-centre rule is the one rdvo's own image resize follows is checked where the resize
// lives: preprocess_test.cc, ResizedIntrinsicsFollowTheImageResize.

TEST_F(CameraTest, InvertK) {
  torch::Tensor K = MakeK(kIntr, kF64).unsqueeze(0).repeat({2, 1, 1});
  K[1][0][1] = 0.7;  // skew is handled too
  EXPECT_LT(MaxAbs(InvertK(K) - torch::inverse(K)), 1e-15);
  EXPECT_LT(MaxAbs(torch::matmul(InvertK(K), K) - torch::eye(3, kF64)), 1e-13);
}

TEST_F(CameraTest, PixelGridConvention) {
  const torch::Tensor g = PixelGrid(3, 5, kF64);
  ASSERT_EQ(g.sizes(), (std::vector<int64_t>{3, 3, 5}));
  EXPECT_EQ(g[0][2][4].item<double>(), 4.0);  // u = column
  EXPECT_EQ(g[1][2][4].item<double>(), 2.0);  // v = row
  EXPECT_EQ(g[2][1][3].item<double>(), 1.0);
  EXPECT_EQ(g[0][0][0].item<double>(), 0.0);  // origin at the top-left pixel's centre
}

TEST_F(CameraTest, BackprojectProjectRoundTrip) {
  const int64_t H = 6, W = 7;
  const PinholeIntrinsics intr{50.0, 55.0, 3.2, 2.7};
  const torch::Tensor K = MakeK(intr, kF64).unsqueeze(0).repeat({2, 1, 1});
  const torch::Tensor depth = torch::rand({2, 1, H, W}, kF64) * 10.0 + 1.0;
  const torch::Tensor points = Backproject(depth, InvertK(K));
  ASSERT_EQ(points.sizes(), (std::vector<int64_t>{2, 3, H, W}));
  EXPECT_LT(MaxAbs(points.narrow(1, 2, 1) - depth), 1e-15);
  // Pixel (u=5, v=4) at depth Z backprojects to ((u - cx) Z / fx, (v - cy) Z / fy, Z).
  const double Z = depth[1][0][4][5].item<double>();
  EXPECT_NEAR(points[1][0][4][5].item<double>(), (5 - intr.cx) * Z / intr.fx, 1e-13);
  EXPECT_NEAR(points[1][1][4][5].item<double>(), (4 - intr.cy) * Z / intr.fy, 1e-13);
  const Projection proj = Project(points, K);
  const torch::Tensor grid = PixelGrid(H, W, kF64).narrow(0, 0, 2).unsqueeze(0);
  EXPECT_LT(MaxAbs(proj.pixels - grid), 1e-12);
  EXPECT_LT(MaxAbs(proj.depth - depth), 1e-15);
  EXPECT_TRUE(proj.in_front.all().item<bool>());
}

TEST_F(CameraTest, TransformPoints) {
  const torch::Tensor points = RandomPoints(2, 3);
  torch::Tensor T = torch::eye(4, kF64).unsqueeze(0).clone();
  T[0][0][3] = 1.0;
  T[0][2][3] = -2.0;
  // 90 degrees about z: (x, y) -> (-y, x).
  T[0][0][0] = 0.0;
  T[0][0][1] = -1.0;
  T[0][1][0] = 1.0;
  T[0][1][1] = 0.0;
  const torch::Tensor out = TransformPoints(T, points);
  EXPECT_LT(MaxAbs(out.select(1, 0) - (-points.select(1, 1) + 1.0)), 1e-15);
  EXPECT_LT(MaxAbs(out.select(1, 1) - points.select(1, 0)), 1e-15);
  EXPECT_LT(MaxAbs(out.select(1, 2) - (points.select(1, 2) - 2.0)), 1e-15);
  EXPECT_THROW(TransformPoints(T, points.narrow(1, 0, 2)), c10::Error);
  EXPECT_THROW(TransformPoints(T.to(torch::kFloat32), points), c10::Error);
}

TEST_F(CameraTest, ProjectFlagsPointsBehindTheCamera) {
  torch::Tensor points = torch::zeros({1, 3, 1, 4}, kF64);
  // z = 2 (in front), z = 1e-4 (below min_depth), z = 0, z = -3 (behind).
  const double zs[4] = {2.0, 1e-4, 0.0, -3.0};
  for (int i = 0; i < 4; ++i) {
    points[0][0][0][i] = 1.0;
    points[0][1][0][i] = -0.5;
    points[0][2][0][i] = zs[i];
  }
  const torch::Tensor K = MakeK(PinholeIntrinsics{100, 100, 50, 40}, kF64).unsqueeze(0);
  const Projection p = Project(points, K, 1e-3);
  EXPECT_TRUE(p.in_front[0][0][0][0].item<bool>());
  EXPECT_FALSE(p.in_front[0][0][0][1].item<bool>());
  EXPECT_FALSE(p.in_front[0][0][0][2].item<bool>());
  EXPECT_FALSE(p.in_front[0][0][0][3].item<bool>());
  EXPECT_TRUE(torch::isfinite(p.pixels).all().item<bool>());
  EXPECT_NEAR(p.pixels[0][0][0][0].item<double>(), 50 + 100 * 1.0 / 2.0, 1e-12);
  EXPECT_NEAR(p.pixels[0][1][0][0].item<double>(), 40 - 100 * 0.5 / 2.0, 1e-12);
  EXPECT_EQ(p.depth[0][0][0][3].item<double>(), -3.0);
  // Gradients stay finite at z <= 0.
  torch::Tensor pts = points.clone().set_requires_grad(true);
  Project(pts, K).pixels.sum().backward();
  EXPECT_TRUE(torch::isfinite(pts.grad()).all().item<bool>());
}

TEST_F(CameraTest, GradcheckProjectAndBackproject) {
  using testing::Gradcheck;
  const torch::Tensor K = MakeK(PinholeIntrinsics{40, 42, 2.3, 1.9}, kF64).unsqueeze(0);
  EXPECT_TRUE(Gradcheck([&](const std::vector<torch::Tensor>& x) { return Project(x[0], K).pixels; },
                        {RandomPoints(2, 3)}));
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return Project(x[0], x[1]).pixels; },
                        {RandomPoints(1, 2), K}));
  const torch::Tensor depth = torch::rand({1, 1, 3, 4}, kF64) * 5.0 + 1.0;
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return Backproject(x[0], x[1]); },
                        {depth, InvertK(K)}));
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return Backproject(x[0], InvertK(x[1])); },
                        {depth, K}));
}

}  // namespace
}  // namespace rdvo::geometry
