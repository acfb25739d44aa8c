// Metric scale from the ground plane: a monocular, self-supervised model knows depth only up to scale;
// a camera mounted at a known height H above a flat road gives it back. The lower part of the image is
// back-projected with the predicted depth, a plane is fitted robustly (RANSAC on 3-point samples whose
// normal is within max_tilt of the camera's down axis, then least squares on the inliers), and
// scale = H / (the camera centre's distance to that plane). Everything is scale-free: the inlier
// threshold is a fraction of the region's median depth, so the fit does not depend on the unknown scale.
//
// Camera frame: x right, y down, z forward (DESIGN.md); the ground is below the camera, so the fitted
// normal is oriented towards +y and the height is positive. MetricScale smooths the per-frame scales
// over a causal window (the median of the last N valid fits), so a streaming run can use it.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <deque>
#include <string>

namespace rdvo::geometry {

struct GroundPlaneOptions {
  // The region searched for the road, as fractions of the image: rows [top, 1), columns [left, right).
  double region_top = 0.6;
  double region_left = 0.2;
  double region_right = 0.8;
  int stride = 2;                  // every stride-th pixel in both directions
  int iterations = 200;            // RANSAC samples
  double inlier_threshold = 0.02;  // point-to-plane distance, as a fraction of the region's median depth
  double max_tilt_deg = 25;        // the plane normal's angle to the camera's y axis
  double min_inlier_ratio = 0.3;   // of the region's valid points; below it the fit fails
  int min_points = 50;             // valid back-projected points needed in the region
  uint64_t seed = 1;               // RANSAC samples come from std::mt19937_64(seed): deterministic

  void Check() const;  // throws std::invalid_argument naming the field
};

struct GroundPlaneFit {
  bool ok = false;
  std::string failure;                           // why not ok
  Eigen::Vector3d normal = Eigen::Vector3d::UnitY();  // unit, towards the ground (+y side)
  double height = 0;                             // camera centre to plane, in the depth map's units
  int64_t points = 0, inliers = 0;
};

// depth: rows x cols = image height x width, any scale, <= 0 or non-finite = no depth. K: intrinsics at
// that resolution (pixel centres at integers).
GroundPlaneFit FitGroundPlane(const Eigen::Ref<const Eigen::MatrixXf>& depth, const Eigen::Matrix3d& K,
                              const GroundPlaneOptions& options = {});

// The causal smoother: scale_t = median of H / height over the last `window` successful fits (failed fits
// are skipped; before the first success the scale is unknown).
class MetricScale {
 public:
  MetricScale(double camera_height, int window);
  // Adds a frame's fit; returns the smoothed scale after it (NaN while no fit has succeeded).
  double Update(const GroundPlaneFit& fit);
  double camera_height() const { return camera_height_; }

 private:
  double camera_height_;
  int window_;
  std::deque<double> recent_;
};

}  // namespace rdvo::geometry
