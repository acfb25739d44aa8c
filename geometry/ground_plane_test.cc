#include "geometry/ground_plane.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <limits>
#include <random>

namespace rdvo::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix3d KittiLikeK(int W, int H) {
  Eigen::Matrix3d K;
  K << 0.58 * W, 0, (W - 1) / 2.0, 0, 1.92 * H, (H - 1) / 2.0, 0, 0, 1;
  return K;
}

// The depth a camera sees of the plane {X : n . X = h} (closed form: z = h / (n . K^-1 [u v 1])), with
// `wall_depth` for rays that do not hit it (above the horizon), optionally a box of outliers.
Eigen::MatrixXf PlaneDepth(int W, int H, const Eigen::Matrix3d& K, const Eigen::Vector3d& n, double h,
                           float wall_depth) {
  Eigen::MatrixXf d(H, W);
  const Eigen::Matrix3d K_inv = K.inverse();
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const Eigen::Vector3d ray = K_inv * Eigen::Vector3d(u, v, 1);
      const double denom = n.dot(ray);
      d(v, u) = denom > 1e-6 ? static_cast<float>(h / denom) : wall_depth;
    }
  return d;
}

TEST(GroundPlaneTest, RecoversTheHeightAndNormalOfAnExactPlane) {
  const int W = 208, H = 64;
  const Eigen::Matrix3d K = KittiLikeK(W, H);
  for (double pitch_deg : {0.0, 3.0, -5.0}) {
    for (double h : {1.65, 0.4, 12.0}) {  // any scale: only H / height matters
      const Eigen::Vector3d n = Eigen::AngleAxisd(pitch_deg * kPi / 180, Eigen::Vector3d::UnitX()) * Eigen::Vector3d::UnitY();
      const Eigen::MatrixXf depth = PlaneDepth(W, H, K, n, h, 0.0f);  // no depth above the horizon
      const GroundPlaneFit fit = FitGroundPlane(depth, K);
      ASSERT_TRUE(fit.ok) << fit.failure;
      EXPECT_NEAR(fit.height, h, 1e-4 * h) << pitch_deg;
      EXPECT_NEAR(fit.normal.dot(n), 1.0, 1e-8);
      EXPECT_EQ(fit.inliers, fit.points);
    }
  }
}

TEST(GroundPlaneTest, RobustToNoiseAndObjectsOnTheRoad) {
  const int W = 208, H = 64;
  const Eigen::Matrix3d K = KittiLikeK(W, H);
  Eigen::MatrixXf depth = PlaneDepth(W, H, K, Eigen::Vector3d::UnitY(), 1.65, 80.0f);
  std::mt19937 rng(4);
  std::normal_distribution<float> noise(0.0f, 0.005f);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) depth(v, u) *= 1.0f + noise(rng);
  // A car: a fronto-parallel box at 6 m covering a third of the region; some pixels without depth.
  for (int v = 40; v < 56; ++v)
    for (int u = 60; u < 110; ++u) depth(v, u) = 6.0f;
  for (int u = 0; u < W; u += 3) depth(50, u) = 0.0f;
  depth(60, 100) = std::numeric_limits<float>::quiet_NaN();
  const GroundPlaneFit fit = FitGroundPlane(depth, K);
  ASSERT_TRUE(fit.ok) << fit.failure;
  EXPECT_NEAR(fit.height, 1.65, 0.01 * 1.65);
  EXPECT_LT(fit.inliers, fit.points);  // the car is not ground
  // Deterministic: the same seed gives the same fit.
  EXPECT_EQ(FitGroundPlane(depth, K).height, fit.height);
}

TEST(GroundPlaneTest, FailsWithoutAGroundPlane) {
  const int W = 208, H = 64;
  const Eigen::Matrix3d K = KittiLikeK(W, H);
  // A wall facing the camera: its normal is the z axis, far from level.
  const Eigen::MatrixXf wall = Eigen::MatrixXf::Constant(H, W, 5.0f);
  GroundPlaneFit fit = FitGroundPlane(wall, K);
  EXPECT_FALSE(fit.ok);
  EXPECT_FALSE(fit.failure.empty());
  // No depth at all.
  fit = FitGroundPlane(Eigen::MatrixXf::Zero(H, W), K);
  EXPECT_FALSE(fit.ok);
  EXPECT_NE(fit.failure.find("valid points"), std::string::npos) << fit.failure;
  // A plane above the camera (a ceiling) is not ground.
  fit = FitGroundPlane(PlaneDepth(W, H, K, -Eigen::Vector3d::UnitY(), 1.0, 0.0f), K);
  EXPECT_FALSE(fit.ok);
  GroundPlaneOptions bad;
  bad.region_left = 0.9;
  bad.region_right = 0.5;
  EXPECT_THROW(FitGroundPlane(wall, K, bad), std::invalid_argument);
}

TEST(GroundPlaneTest, MetricScaleIsTheCausalMedianOfValidFits) {
  MetricScale s(1.65, 3);
  GroundPlaneFit failed;
  EXPECT_TRUE(std::isnan(s.Update(failed)));
  auto fit = [](double h) {
    GroundPlaneFit f;
    f.ok = true;
    f.height = h;
    return f;
  };
  EXPECT_DOUBLE_EQ(s.Update(fit(1.65)), 1.0);
  EXPECT_DOUBLE_EQ(s.Update(fit(0.825)), 1.5);             // median of {1, 2}
  EXPECT_DOUBLE_EQ(s.Update(failed), 1.5);                 // a failed fit changes nothing
  EXPECT_DOUBLE_EQ(s.Update(fit(1.65 / 10)), 2.0);         // {1, 2, 10}
  EXPECT_DOUBLE_EQ(s.Update(fit(1.65 / 3)), 3.0);          // window 3: {2, 10, 3}
  EXPECT_THROW(MetricScale(0.0, 3), std::invalid_argument);
  EXPECT_THROW(MetricScale(1.65, 0), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::geometry
