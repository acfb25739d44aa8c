// libFuzzer target: geometry/pose_io.h's ReadPoseFile (KITTI 12, KITTI-13 with frame index, TUM).
// A parsed file must hold finite poses with orthonormal rotations; otherwise the reader must throw.
#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>

#include "fuzz/fuzz_util.h"
#include "geometry/pose_io.h"

using namespace rdvo::geometry;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rdvo::fuzz::WriteInput(data, size, "poses.txt");
  for (const PoseFormat format : {PoseFormat::kAuto, PoseFormat::kKittiIndexed, PoseFormat::kTum}) {
    try {
      const PoseFile poses = ReadPoseFile(path, format);
      if (poses.frame_index.size() != poses.size()) std::abort();
      for (const Eigen::Matrix4d& T_world_cam : poses.T_world_cam) {
        if (!T_world_cam.allFinite()) std::abort();  // the reader promises finite poses
        const Eigen::Matrix3d R = T_world_cam.topLeftCorner<3, 3>();
        if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() <= 1e-2)) std::abort();
      }
    } catch (const std::exception&) {
    }
  }
  return 0;
}
