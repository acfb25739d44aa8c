// Metric scale without ground truth from a known camera height (geometry/ground_plane.h), shared by
// `rdvo infer --camera-height` (while streaming) and `rdvo eval-odom --camera-height` (after the fact,
// from infer's depth maps).
#pragma once

#include <opencv2/core/mat.hpp>

#include <Eigen/Core>

#include <string>
#include <vector>

#include "geometry/ground_plane.h"

namespace rdvo::eval {

// FitGroundPlane on an OpenCV depth map (CV_32F, any scale, 0 = none), K at its resolution.
geometry::GroundPlaneFit FitGroundPlane(const cv::Mat& depth, const Eigen::Matrix3d& K,
                                        const geometry::GroundPlaneOptions& options = {});

struct FrameScale {
  geometry::GroundPlaneFit fit;
  double per_frame = 0;  // camera_height / fitted height; NaN when the fit failed
  double applied = 1;    // the smoothed scale (MetricScale), 1 until the first fit succeeds
  bool unscaled = true;  // no fit has succeeded yet
};

// One frame: the fit on `depth` (CV_32F, any scale, 0 = none) with K at its resolution, then `smoother`.
FrameScale NextFrameScale(const cv::Mat& depth, const Eigen::Matrix3d& K, const geometry::GroundPlaneOptions& options,
                          geometry::MetricScale* smoother);

// T_world_t = T_world_{t-1} * [R, scale * t] of the step T_{t-1}_t: the trajectory with every step scaled.
Eigen::Matrix4d ScaledStep(const Eigen::Matrix4d& T_world_prev, const Eigen::Matrix4d& T_prev_cur, double scale);

// A trajectory (T_world_cam per frame) re-chained with each step scaled by its frame's ground-plane scale
// from `depth_files` (one per pose, in order: rdvo infer's depth/*.png at the network resolution, K =
// its calib.txt). Throws naming the folder when the counts differ.
struct ScaledTrajectory {
  std::vector<Eigen::Matrix4d> T_world_cam;
  std::vector<FrameScale> scales;
  int64_t fits_ok = 0;
};
ScaledTrajectory ScaleTrajectoryByGroundPlane(const std::vector<Eigen::Matrix4d>& T_world_cam,
                                              const std::string& depth_dir, const Eigen::Matrix3d& K,
                                              double camera_height, int window,
                                              const geometry::GroundPlaneOptions& options = {});

}  // namespace rdvo::eval
