// Trajectory alignment: Umeyama (1991) least-squares similarity / rigid transform between point sets, and
// the least-squares scale used by kitti-odom-eval's "scale" alignment.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace rdvo::eval {

struct Sim3Transform {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double scale = 1.0;

  Eigen::Vector3d Apply(const Eigen::Vector3d& p) const { return scale * (R * p) + t; }
};

// Finds (s, R, t) minimising sum ||dst_i - (s R src_i + t)||^2 (s = 1 unless with_scale). Needs >= 3 points
// (>= 2 for translation-only degenerate sets is not supported) of equal count; throws std::invalid_argument.
Sim3Transform UmeyamaAlignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                               bool with_scale);

// s minimising sum ||dst_i - s src_i||^2: sum(src . dst) / sum(src . src).
double LeastSquaresScale(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst);

}  // namespace rdvo::eval
