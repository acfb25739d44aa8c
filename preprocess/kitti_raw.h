// KITTI raw specifics: OXTS packets -> IMU poses (as the KITTI devkit's convertOxtsToPose), the
// calibration chain imu -> velo -> cam0 -> rectified cam0 -> camera 02/03, and LiDAR projection.
#pragma once

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <string>
#include <vector>

namespace rdvo::preprocess {

struct OxtsPacket {
  double lat = 0, lon = 0, alt = 0;     // degrees, degrees, metres
  double roll = 0, pitch = 0, yaw = 0;  // radians
  double vn = 0, ve = 0, vf = 0, vl = 0, vu = 0;  // m/s
  std::vector<double> values;           // all 30 fields
};
// One oxts/data/*.txt file (one line of 30 numbers); errors name file:line.
OxtsPacket ReadOxtsFile(const std::string& path);

// T_w_imu of each packet relative to the first (devkit convertOxtsToPose): Mercator scale from the
// first latitude, t = (s·lon·π·er/180, s·er·log(tan((90+lat)·π/360)), alt), R = Rz(yaw)Ry(pitch)Rx(roll).
std::vector<Eigen::Matrix4d> OxtsToPoses(const std::vector<OxtsPacket>& packets);

struct KittiRawCalib {
  int camera = 2;                 // 0..3
  Eigen::Matrix3d K;              // of the rectified camera at the source resolution
  int width = 0, height = 0;      // S_rect_0X
  Eigen::Matrix4d T_cam_imu;      // rectified camera <- IMU
  Eigen::Matrix4d T_cam_velo;     // rectified camera <- Velodyne
};
// date_dir holds calib_cam_to_cam.txt, calib_imu_to_velo.txt, calib_velo_to_cam.txt.
KittiRawCalib ReadKittiRawCalib(const std::string& date_dir, int camera);

// velodyne_points/data/*.bin: float32 x y z reflectance -> points [N] in the Velodyne frame.
std::vector<Eigen::Vector3d> ReadVelodyneBin(const std::string& path);

// Projects Velodyne points into a (width x height) image with intrinsics K (at that resolution):
// pixel = round(K p_cam / z), only z > min_depth and inside the image; nearest point wins.
// Returns CV_32F depth (metres), 0 = no point.
cv::Mat ProjectLidarToDepth(const std::vector<Eigen::Vector3d>& points_velo, const Eigen::Matrix4d& T_cam_velo,
                            const Eigen::Matrix3d& K, int width, int height, double min_depth = 1e-3);

// Sparse depth resize that invents nothing: every valid (> 0, finite) source pixel (c, r) goes to the
// target pixel round((c + 0.5)·W'/W − 0.5), round((r + 0.5)·H'/H − 0.5); the nearest depth wins.
cv::Mat ResizeSparseDepth(const cv::Mat& depth, int width, int height);

// An array from a NumPy .npz (zip, stored or deflated) read through libzip: 2-D float32/float64/
// uint16 little-endian C-order -> CV_32F.
cv::Mat ReadNpzArray(const std::string& path, const std::string& array_name);

}  // namespace rdvo::preprocess
