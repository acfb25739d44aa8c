// Calibration and small text-format readers for KITTI raw / KITTI odometry / plain folders.
// Every parser throws std::runtime_error naming file:line and the cause for malformed input.
#pragma once

#include <Eigen/Core>

#include <map>
#include <string>
#include <vector>

namespace rdvo::preprocess {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// Splits `text` into doubles; throws "<file>:<line>: ..." for non-numbers or non-finite values.
std::vector<double> ParseNumbers(const std::string& text, const std::string& file, int line);

// `key: v1 v2 ...` files (KITTI calib_*.txt and odometry calib.txt).
struct CalibEntry {
  std::vector<double> values;
  int line = 0;
  bool numeric = true;  // false for text values such as calib_time
};
class KeyValueCalib {
 public:
  static KeyValueCalib Read(const std::string& path);
  bool Has(const std::string& key) const { return entries_.count(key) > 0; }
  // Values of `key`, which must have exactly `count` numbers.
  std::vector<double> Get(const std::string& key, size_t count) const;
  Eigen::Matrix3d GetMatrix3(const std::string& key) const;
  Matrix34d GetMatrix34(const std::string& key) const;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::map<std::string, CalibEntry> entries_;
};

// A plain-folder calibration file: lines of 12 numbers (3x4 P, optionally keyed "P0:", "P_rect_02:"),
// 9 numbers (3x3 K) or 4 numbers (fx fy cx cy). Keyed "Tr*:" lines are ignored.
struct FolderCalib {
  std::vector<Matrix34d> P;         // projection matrices in file order (K lines give [K | 0])
  std::vector<std::string> keys;    // key of each (empty when key-less)
  std::vector<int> lines;
};
FolderCalib ReadFolderCalib(const std::string& path);

// P = K [I | b]: K and the translation b = K^-1 P[:, 3] (points of the reference rectified camera
// expressed in this camera: p_this = p_ref + b).
Eigen::Matrix3d IntrinsicsOfP(const Matrix34d& P);
Eigen::Vector3d BaselineOfP(const Matrix34d& P);
// T_ref_this for a rectified camera with projection P (pure translation by -b).
Eigen::Matrix4d RefFromRectifiedCam(const Matrix34d& P);

// KITTI timestamps ("YYYY-MM-DD HH:MM:SS.fffffffff", one per line) -> seconds since the Unix epoch.
std::vector<double> ReadKittiTimestamps(const std::string& path);
double ParseKittiTimestamp(const std::string& text, const std::string& file, int line);
// KITTI odometry times.txt: one number (seconds) per line.
std::vector<double> ReadTimesTxt(const std::string& path);

}  // namespace rdvo::preprocess
