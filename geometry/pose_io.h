// Trajectory files: KITTI odometry (12 numbers per line), KITTI with a leading frame index (13 numbers
// per line, the index may skip frames) and TUM (`timestamp tx ty tz qx qy qz qw`). Eigen only.
//
// Every pose is T_world_cam (camera-to-world, as KITTI's ground truth). Readers refuse, with a message
// naming file:line: a wrong count of numbers, non-numbers, NaN/Inf, a rotation with
// ||R^T R - I||_F > kPoseOrthonormalityTolerance (1e-3) or det(R) <= 0, a TUM quaternion whose norm is
// off 1 by more than 1e-3, a decreasing KITTI-13 index, and files without any pose. Writers are atomic
// (temp file in the same folder, then rename) and print 17 significant digits (exact round trip).
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

namespace rdvo::geometry {

enum class PoseFormat {
  kAuto,          // detect from the first data line: 12 -> kKitti, 13 -> kKittiIndexed, 8 -> kTum
  kKitti,         // r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz
  kKittiIndexed,  // frame_index r11 ... tz
  kTum,           // timestamp tx ty tz qx qy qz qw
};
PoseFormat ParsePoseFormat(const std::string& name);  // "auto" | "kitti" | "kitti13" | "tum"
std::string ToString(PoseFormat format);

constexpr double kPoseOrthonormalityTolerance = 1e-3;
constexpr double kQuaternionNormTolerance = 1e-3;

struct PoseFile {
  std::vector<Eigen::Matrix4d> T_world_cam;
  std::vector<double> timestamps;      // TUM only (empty for KITTI files)
  std::vector<int64_t> frame_index;    // KITTI-13: the leading index; otherwise 0, 1, 2, ...
  PoseFormat format = PoseFormat::kAuto;  // the format actually read

  size_t size() const { return T_world_cam.size(); }
};

// Lines that are empty or start with '#' are skipped (TUM comments).
PoseFile ReadPoseFile(const std::string& path, PoseFormat format = PoseFormat::kAuto);

void WritePosesKitti(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam);
void WritePosesKittiIndexed(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam,
                            const std::vector<int64_t>& frame_index);
// timestamps.size() must equal T_world_cam.size().
void WritePosesTum(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam,
                   const std::vector<double>& timestamps);

}  // namespace rdvo::geometry
