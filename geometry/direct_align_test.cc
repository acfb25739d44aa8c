// RefinePoseDirect on an analytically rendered scene (a textured wall and ground plane, each view ray-cast
// on its own, so the images do not come from the warp under test): it recovers known poses from
// perturbed starts, leaves a still camera still, treats the pairs of a batch independently and leaves
// pairs without depth untouched.
#include "geometry/direct_align.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <Eigen/Dense>

#include <cmath>
#include <cstdio>

#include "geometry/camera.h"
#include "geometry/se3.h"

namespace rdvo::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Smooth colour texture of a world point (values in about [0.15, 0.85]).
double Texture(int c, double x, double y, double z) {
  const double ph = 1.7 * c;
  return 0.5 + 0.14 * std::sin(1.3 * x + 0.9 * y + ph) + 0.12 * std::sin(2.3 * x - 1.1 * z + 0.5 * ph) +
         0.09 * std::sin(0.7 * y + 3.1 * z + 1.0 + ph) + 0.05 * std::sin(4.1 * x + 3.7 * y - 2.9 * z);
}

struct View {
  torch::Tensor image;  // [3, H, W]
  torch::Tensor depth;  // [1, H, W]
};

// World: camera 0 at the origin looking along +z (x right, y down); a wall z = 12 and the ground y = 1.6.
View Render(const Eigen::Matrix4d& T_world_cam, const Eigen::Matrix3d& K, int H, int W) {
  View v;
  v.image = torch::zeros({3, H, W}, torch::kFloat32);
  v.depth = torch::zeros({1, H, W}, torch::kFloat32);
  auto img = v.image.accessor<float, 3>();
  auto dep = v.depth.accessor<float, 3>();
  const Eigen::Matrix3d R = T_world_cam.topLeftCorner<3, 3>();
  const Eigen::Vector3d o = T_world_cam.topRightCorner<3, 1>();
  const Eigen::Matrix3d Ki = K.inverse();
  for (int r = 0; r < H; ++r) {
    for (int c = 0; c < W; ++c) {
      const Eigen::Vector3d ray_cam = Ki * Eigen::Vector3d(c, r, 1);  // z = 1
      const Eigen::Vector3d d = R * ray_cam;
      double t = 1e30;
      if (d.z() > 1e-9) t = std::min(t, (12.0 - o.z()) / d.z());
      if (d.y() > 1e-9) t = std::min(t, (1.6 - o.y()) / d.y());
      const Eigen::Vector3d p = o + t * d;
      for (int ch = 0; ch < 3; ++ch) img[ch][r][c] = static_cast<float>(Texture(ch, p.x(), p.y(), p.z()));
      dep[0][r][c] = static_cast<float>(t);  // ray_cam has z = 1, so t is the depth
    }
  }
  return v;
}

Eigen::Matrix4d Pose(double tx, double ty, double tz, double yaw_deg, double pitch_deg) {
  const double a = yaw_deg * kPi / 180, b = pitch_deg * kPi / 180;
  Eigen::Matrix3d Ry, Rx;
  Ry << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
  Rx << 1, 0, 0, 0, std::cos(b), -std::sin(b), 0, std::sin(b), std::cos(b);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Ry * Rx;
  T.topRightCorner<3, 1>() = Eigen::Vector3d(tx, ty, tz);
  return T;
}

torch::Tensor ToTensor(const Eigen::Matrix4d& T) {
  torch::Tensor out = torch::empty({4, 4}, torch::kFloat32);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r][c] = static_cast<float>(T(r, c));
  return out;
}

struct PairData {
  torch::Tensor I_src, I_tgt, Z_tgt, T_true, K;  // batched [1, ...]
};

PairData MakePair(const Eigen::Matrix4d& T_world_src, const Eigen::Matrix4d& T_world_tgt, int H, int W) {
  Eigen::Matrix3d K;
  K << 0.58 * W, 0, (W - 1) / 2.0, 0, 1.92 * H, (H - 1) / 2.0, 0, 0, 1;
  const View src = Render(T_world_src, K, H, W), tgt = Render(T_world_tgt, K, H, W);
  PairData p;
  p.I_src = src.image.unsqueeze(0);
  p.I_tgt = tgt.image.unsqueeze(0);
  p.Z_tgt = tgt.depth.unsqueeze(0);
  p.T_true = ToTensor(T_world_src.inverse() * T_world_tgt).unsqueeze(0);  // T_src_tgt
  p.K = MakeK(PinholeIntrinsics::FromK(K)).unsqueeze(0);
  return p;
}

// Translation error (m) and rotation error (deg) of T against the truth, per pair.
std::pair<double, double> Errors(const torch::Tensor& T, const torch::Tensor& T_true) {
  const torch::Tensor E = torch::matmul(SE3Inverse(T_true.to(torch::kFloat64)), T.to(torch::kFloat64));
  const double t = SE3Translation(E).norm().item<double>();
  const double r = SO3Log(SE3Rotation(E)).norm().item<double>() * 180 / kPi;
  return {t, r};
}

TEST(DirectAlign, RecoversForwardMotionAndTurnFromAPerturbedStart) {
  const PairData p = MakePair(Pose(0, 0, 0, 0, 0), Pose(0.1, 0.02, 1.0, 2.0, 0.5), 64, 208);
  // Start: 25 cm and ~1.2 deg away from the truth.
  const torch::Tensor T0 =
      torch::matmul(SE3Exp(torch::tensor({{0.15, -0.05, 0.2, 0.01, -0.015, 0.005}}, torch::kFloat32)), p.T_true);
  const auto [t0, r0] = Errors(T0, p.T_true);
  ASSERT_GT(t0, 0.2);
  ASSERT_GT(r0, 1.0);
  DirectAlignOptions o;
  o.iterations = 10;
  const DirectAlignResult res = RefinePoseDirect(p.I_src, p.I_tgt, p.Z_tgt, T0, p.K, o);
  const auto [t, r] = Errors(res.T_src_tgt, p.T_true);
  EXPECT_LT(t, 0.01) << "translation error " << t << " m";
  EXPECT_LT(r, 0.05) << "rotation error " << r << " deg";
  EXPECT_LT(res.cost.item<double>(), 1e-4);
  EXPECT_GT(res.valid.item<double>(), 0.7);
}

TEST(DirectAlign, StillCameraStaysStillAndZeroIterationsChangeNothing) {
  const PairData p = MakePair(Pose(0, 0, 0, 0, 0), Pose(0, 0, 0, 0, 0), 32, 104);
  const torch::Tensor I = torch::eye(4).unsqueeze(0);
  DirectAlignOptions o;
  const DirectAlignResult res = RefinePoseDirect(p.I_src, p.I_tgt, p.Z_tgt, I, p.K, o);
  const auto [t, r] = Errors(res.T_src_tgt, I);
  EXPECT_LT(t, 1e-4);
  EXPECT_LT(r, 1e-3);
  o.iterations = 0;
  const torch::Tensor T0 = SE3Exp(torch::tensor({{0.3, 0.0, 0.5, 0.0, 0.02, 0.0}}, torch::kFloat32));
  EXPECT_TRUE(torch::equal(RefinePoseDirect(p.I_src, p.I_tgt, p.Z_tgt, T0, p.K, o).T_src_tgt, T0));
}

TEST(DirectAlign, PairsOfABatchAreIndependentAndPairsWithoutDepthKeepTheirStart) {
  const PairData a = MakePair(Pose(0, 0, 0, 0, 0), Pose(0.0, 0.0, 0.8, -1.5, 0.0), 32, 104);
  const PairData b = MakePair(Pose(0.2, 0, 1, 3, 0), Pose(0.3, 0.0, 1.6, 4.0, 0.3), 32, 104);
  const torch::Tensor start = torch::eye(4).unsqueeze(0);
  DirectAlignOptions o;
  const torch::Tensor Ta = RefinePoseDirect(a.I_src, a.I_tgt, a.Z_tgt, start, a.K, o).T_src_tgt;
  const torch::Tensor Tb = RefinePoseDirect(b.I_src, b.I_tgt, b.Z_tgt, start, b.K, o).T_src_tgt;
  // Third pair: a's images without any depth.
  const torch::Tensor T_ab =
      RefinePoseDirect(torch::cat({a.I_src, b.I_src, a.I_src}), torch::cat({a.I_tgt, b.I_tgt, a.I_tgt}),
                       torch::cat({a.Z_tgt, b.Z_tgt, torch::zeros_like(a.Z_tgt)}), start.repeat({3, 1, 1}),
                       torch::cat({a.K, b.K, a.K}), o)
          .T_src_tgt;
  EXPECT_LT((T_ab[0] - Ta[0]).abs().max().item<double>(), 1e-5);
  EXPECT_LT((T_ab[1] - Tb[0]).abs().max().item<double>(), 1e-5);
  EXPECT_TRUE(torch::equal(T_ab[2], start[0]));
  // And both are right. 32x104 is coarse (1 px ~ 1 deg) and the point-sampled texture aliases there, so the
  // bound is looser than at 64x208 (measured: 2-3 cm, 0.15-0.19 deg; 20 iterations per level change nothing).
  const auto [ta, ra] = Errors(Ta, a.T_true);
  const auto [tb, rb] = Errors(Tb, b.T_true);
  std::printf("pair a: %.4f m %.4f deg; pair b: %.4f m %.4f deg\n", ta, ra, tb, rb);
  EXPECT_LT(ta, 0.05);
  EXPECT_LT(ra, 0.3);
  EXPECT_LT(tb, 0.05);
  EXPECT_LT(rb, 0.3);
}

TEST(DirectAlign, PyramidLevelsAndOptionChecks) {
  DirectAlignOptions o;
  EXPECT_EQ(PyramidLevels(o, 104), (std::vector<int>{4, 2, 1}));
  EXPECT_EQ(PyramidLevels(o, 208), (std::vector<int>{8, 4, 2, 1}));
  EXPECT_EQ(PyramidLevels(o, 30), (std::vector<int>{1}));
  o.levels = {2, 1};
  EXPECT_EQ(PyramidLevels(o, 416), (std::vector<int>{2, 1}));
  o.levels = {1, 2};
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o.levels = {3};
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o = DirectAlignOptions{};
  o.huber = 0;
  EXPECT_THROW(o.Check(), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::geometry
