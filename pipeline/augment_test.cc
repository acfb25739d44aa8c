#include "pipeline/augment.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "geometry/camera.h"
#include "geometry/warp.h"
#include "preprocess/synth.h"

#include <Eigen/Core>
#include <cmath>

namespace rdvo::pipeline {
namespace {

class AugmentTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

torch::Tensor Luma(const torch::Tensor& x) {
  return x.select(-3, 0) * 0.299 + x.select(-3, 1) * 0.587 + x.select(-3, 2) * 0.114;
}

TEST_F(AugmentTest, ColorJitterFormulas) {
  torch::manual_seed(0);
  const auto x = torch::rand({2, 3, 8, 10}) * 0.4 + 0.3;  // away from the clamp
  AugmentParams p;
  p.brightness = 1.2;
  EXPECT_TRUE(torch::allclose(ColorJitter(x, p), x * 1.2, 1e-6, 1e-6));
  p = AugmentParams();
  p.saturation = 0;
  const auto grey = ColorJitter(x, p);
  EXPECT_TRUE(torch::allclose(grey.select(1, 0), grey.select(1, 1), 1e-6, 1e-6));
  EXPECT_TRUE(torch::allclose(grey.select(1, 0), Luma(x), 1e-5, 1e-5));
  p = AugmentParams();
  p.contrast = 0.5;  // halves the spread around the window's mean grey level, keeps the mean
  const auto low = ColorJitter(x, p);
  EXPECT_NEAR(Luma(low).mean().item<double>(), Luma(x).mean().item<double>(), 1e-5);
  EXPECT_NEAR(low.std().item<double>(), 0.5 * x.std().item<double>(), 1e-4);
  p = AugmentParams();
  p.hue = 0.1;  // rotates chroma, keeps luma
  const auto hued = ColorJitter(x, p);
  EXPECT_GT((hued - x).abs().max().item<double>(), 0.01);
  EXPECT_TRUE(torch::allclose(Luma(hued), Luma(x), 1e-4, 1e-4));
  AugmentParams half = p;
  half.hue = 0.05;
  EXPECT_TRUE(torch::allclose(ColorJitter(ColorJitter(x, half), half), hued, 1e-4, 1e-4));
  // Clamped to [0, 1].
  p = AugmentParams();
  p.brightness = 1.9;
  EXPECT_LE(ColorJitter(torch::ones({3, 2, 2}), p).max().item<double>(), 1.0);
}

TEST_F(AugmentTest, ParamsAreSeededAndWithinRanges) {
  AugmentOptions options;
  options.color_jitter = true;
  options.flip_probability = 0.5;
  int flips = 0;
  for (int64_t i = 0; i < 1000; ++i) {
    const AugmentParams p = SampleAugmentParams(options, AugmentSeed(5, 2, i));
    EXPECT_GE(p.brightness, 0.8);
    EXPECT_LE(p.brightness, 1.2);
    EXPECT_GE(p.contrast, 0.8);
    EXPECT_LE(p.saturation, 1.2);
    EXPECT_LE(std::abs(p.hue), 0.02);
    flips += p.flip;
  }
  EXPECT_GT(flips, 420);
  EXPECT_LT(flips, 580);
  const AugmentParams a = SampleAugmentParams(options, AugmentSeed(5, 2, 17));
  const AugmentParams b = SampleAugmentParams(options, AugmentSeed(5, 2, 17));
  const AugmentParams c = SampleAugmentParams(options, AugmentSeed(5, 3, 17));
  EXPECT_EQ(a.brightness, b.brightness);
  EXPECT_EQ(a.hue, b.hue);
  EXPECT_NE(a.brightness, c.brightness);
  options.color_jitter = false;
  options.flip_probability = 0;
  EXPECT_TRUE(SampleAugmentParams(options, 123).identity());
  options.brightness = 1.5;
  EXPECT_THROW(options.Check(), std::invalid_argument);
}

TEST_F(AugmentTest, FlippedIntrinsicsMirrorProjections) {
  const auto K = torch::tensor({300.0, 0.0, 120.25, 0.0, 310.0, 50.5, 0.0, 0.0, 1.0}, torch::kFloat64).view({3, 3});
  const int64_t W = 200;
  const auto Kf = FlipIntrinsics(K, W);
  EXPECT_DOUBLE_EQ(Kf[0][2].item<double>(), 199 - 120.25);
  const auto p = torch::tensor({1.3, -0.4, 7.0}, torch::kFloat64);
  const auto Sp = torch::tensor({-1.3, -0.4, 7.0}, torch::kFloat64);
  const auto uv = K.matmul(p), uvf = Kf.matmul(Sp);
  EXPECT_NEAR((uvf[0] / uvf[2]).item<double>(), W - 1 - (uv[0] / uv[2]).item<double>(), 1e-9);
  EXPECT_NEAR((uvf[1] / uvf[2]).item<double>(), (uv[1] / uv[2]).item<double>(), 1e-9);
  // S T S keeps a rotation a rotation and composes: (S A S)(S B S) = S (A B) S.
  const auto A = torch::tensor({0.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0, 0.0, 0.0, 0.0, 1.0},
                               torch::kFloat64).view({4, 4});
  const auto B = torch::tensor({1.0, 0.0, 0.0, 0.5, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0},
                               torch::kFloat64).view({4, 4});
  EXPECT_TRUE(torch::allclose(FlipPoses(A).matmul(FlipPoses(B)), FlipPoses(A.matmul(B))));
  EXPECT_DOUBLE_EQ(FlipPoses(A)[0][3].item<double>(), -1.0);
  EXPECT_DOUBLE_EQ(FlipPoses(A)[0][1].item<double>(), 1.0);
  EXPECT_DOUBLE_EQ(FlipPoses(A)[1][0].item<double>(), -1.0);
  EXPECT_DOUBLE_EQ(FlipPoses(A)[1][3].item<double>(), 2.0);
}

// Renders two consecutive synthetic frames, cropped so that cx is off-centre.
WindowSample SyntheticPair() {
  preprocess::SynthOptions options;
  options.frames = 60;
  options.height = 64;
  options.width = 192;
  options.turns = true;
  const preprocess::SynthScene scene(options, 4);
  // The pair with the largest yaw change (inside a turn), so that mirroring matters for the poses.
  int best = 0;
  double best_yaw = -1;
  for (int f = 0; f + 1 < scene.num_frames(); ++f) {
    const Eigen::Matrix3d R = scene.T_world_cam()[f].topLeftCorner<3, 3>().transpose() *
                              scene.T_world_cam()[f + 1].topLeftCorner<3, 3>();
    const double yaw = std::abs(std::atan2(R(0, 2), R(2, 2)));
    if (yaw > best_yaw) best_yaw = yaw, best = f;
  }
  EXPECT_GT(best_yaw, 0.02);
  const int64_t crop_w = 150;  // cx = 95.5 stays, W - 1 - cx = 53.5
  WindowSample s;
  std::vector<torch::Tensor> images, depths, poses;
  for (int f : {best, best + 1}) {
    cv::Mat rgb, depth;
    scene.Render(f, &rgb, &depth);
    images.push_back(torch::from_blob(rgb.data, {64, 192, 3}, torch::kUInt8)
                         .permute({2, 0, 1})
                         .slice(2, 0, crop_w)
                         .to(torch::kFloat32)
                         .div(255.0));
    depths.push_back(torch::from_blob(depth.data, {1, 64, 192}, torch::kFloat32).slice(2, 0, crop_w).clone());
    auto T = torch::empty({4, 4}, torch::kFloat64);
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) T[r][c] = scene.T_world_cam()[f](r, c);
    poses.push_back(T);
  }
  s.images = torch::stack(images).contiguous();
  s.depth = torch::stack(depths).contiguous();
  s.T_world_cam = torch::stack(poses);
  s.has_depth = true;
  auto K = torch::empty({3, 3}, torch::kFloat64);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K[r][c] = scene.K()(r, c);
  s.K = K.to(torch::kFloat32);
  return s;
}

struct ErrorMap {
  torch::Tensor l1, mask;
  double mean = 0;
};

// Photometric error of warping frame 1 into frame 0 with frame 0's depth.
ErrorMap PairError(const WindowSample& s, const torch::Tensor& K_override = {}) {
  const auto T_src_tgt = torch::linalg_inv(s.T_world_cam[1]).matmul(s.T_world_cam[0]).to(torch::kFloat32).unsqueeze(0);
  const auto K = (K_override.defined() ? K_override : s.K).unsqueeze(0);
  const auto warp = geometry::InverseWarp(s.images[1].unsqueeze(0), s.depth[0].unsqueeze(0), T_src_tgt, K);
  ErrorMap e;
  e.mask = (warp.mask > 0.5) & (s.depth[0].unsqueeze(0) > 0);
  e.l1 = (warp.warped - s.images[0].unsqueeze(0)).abs().mean(1, true) * e.mask;
  e.mean = e.l1.sum().item<double>() / e.mask.sum().item<double>();
  return e;
}

TEST_F(AugmentTest, FlipKeepsTheGeometryConsistent) {
  const WindowSample original = SyntheticPair();
  const ErrorMap plain = PairError(original);
  ASSERT_LT(plain.mean, 0.05) << "the synthetic pair should reproject well before flipping";
  ASSERT_GT(plain.mask.to(torch::kFloat32).mean().item<double>(), 0.5);

  WindowSample flipped = original;
  AugmentParams p;
  p.flip = true;
  ApplyAugment(&flipped, p);
  EXPECT_NEAR(flipped.K[0][2].item<double>(), 149 - 95.5, 1e-5);
  EXPECT_TRUE(torch::equal(flipped.images.flip({-1}), original.images));
  const ErrorMap mirrored = PairError(flipped);
  // Same error, pixel for pixel mirrored.
  EXPECT_NEAR(mirrored.mean, plain.mean, 1e-4);
  const auto mask_diff = (mirrored.mask.flip({-1}) != plain.mask).to(torch::kFloat32).mean().item<double>();
  EXPECT_LT(mask_diff, 0.002);
  const auto both = mirrored.mask.flip({-1}) & plain.mask;
  EXPECT_LT(((mirrored.l1.flip({-1}) - plain.l1).abs() * both).max().item<double>(), 0.02);

  // Mirroring the images without the poses, or without K, breaks the reprojection.
  WindowSample images_only = flipped;
  images_only.T_world_cam = original.T_world_cam;
  EXPECT_GT(PairError(images_only).mean, 2 * plain.mean + 0.01);
  const ErrorMap wrong_k = PairError(flipped, original.K);
  EXPECT_GT(wrong_k.mean, 2 * plain.mean + 0.01);
  std::printf("mean L1: unflipped %.4f, flipped %.4f, flipped images only %.4f, flipped without K %.4f\n", plain.mean,
              mirrored.mean, PairError(images_only).mean, wrong_k.mean);
}

}  // namespace
}  // namespace rdvo::pipeline
