#include "eval/metric_scale.h"

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <stdexcept>

#include "eval/depth_metrics.h"

namespace rdvo::eval {

namespace fs = std::filesystem;

geometry::GroundPlaneFit FitGroundPlane(const cv::Mat& depth, const Eigen::Matrix3d& K,
                                        const geometry::GroundPlaneOptions& options) {
  if (depth.type() != CV_32F) throw std::invalid_argument("FitGroundPlane: depth must be CV_32F");
  const cv::Mat d = depth.isContinuous() ? depth : depth.clone();
  return geometry::FitGroundPlane(
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(d.ptr<float>(), d.rows,
                                                                                             d.cols),
      K, options);
}

FrameScale NextFrameScale(const cv::Mat& depth, const Eigen::Matrix3d& K, const geometry::GroundPlaneOptions& options,
                          geometry::MetricScale* smoother) {
  FrameScale s;
  s.fit = FitGroundPlane(depth, K, options);
  s.per_frame = s.fit.ok ? smoother->camera_height() / s.fit.height : std::numeric_limits<double>::quiet_NaN();
  const double smoothed = smoother->Update(s.fit);
  s.unscaled = !std::isfinite(smoothed);
  s.applied = s.unscaled ? 1.0 : smoothed;
  return s;
}

Eigen::Matrix4d ScaledStep(const Eigen::Matrix4d& T_world_prev, const Eigen::Matrix4d& T_prev_cur, double scale) {
  Eigen::Matrix4d step = T_prev_cur;
  step.block<3, 1>(0, 3) *= scale;
  return T_world_prev * step;
}

ScaledTrajectory ScaleTrajectoryByGroundPlane(const std::vector<Eigen::Matrix4d>& T_world_cam,
                                              const std::string& depth_dir, const Eigen::Matrix3d& K,
                                              double camera_height, int window,
                                              const geometry::GroundPlaneOptions& options) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(depth_dir, ec))
    if (e.path().extension() == ".png" || e.path().extension() == ".npy") files.push_back(e.path());
  if (ec) throw std::runtime_error(depth_dir + ": cannot list the depth folder: " + ec.message());
  std::sort(files.begin(), files.end());
  if (files.size() != T_world_cam.size())
    throw std::runtime_error(depth_dir + ": " + std::to_string(files.size()) + " depth maps for " +
                             std::to_string(T_world_cam.size()) + " poses (give infer's depth/ folder of the same run)");
  geometry::MetricScale smoother(camera_height, window);
  ScaledTrajectory out;
  for (size_t i = 0; i < files.size(); ++i) {
    const FrameScale s = NextFrameScale(ReadDepthFile(files[i].string()), K, options, &smoother);
    out.fits_ok += s.fit.ok;
    if (i == 0) {
      out.T_world_cam.push_back(T_world_cam[0]);
    } else {
      const Eigen::Matrix4d step = T_world_cam[i - 1].inverse() * T_world_cam[i];
      out.T_world_cam.push_back(ScaledStep(out.T_world_cam.back(), step, s.applied));
    }
    out.scales.push_back(s);
  }
  return out;
}

}  // namespace rdvo::eval
