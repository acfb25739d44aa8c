// Input sequences ("drives") of the three readers: KITTI raw, KITTI odometry and a plain folder.
// A DriveSource lists frames (sorted by index, counts cross-checked) with poses and depth sources;
// images and depth are loaded later, frame by frame (LoadFrameImage / LoadFrameDepth).
#pragma once

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <string>
#include <vector>

namespace rdvo::preprocess {

enum class DepthKind { kNone, kPng16, kNpz, kVelodyne };

struct SourceFrame {
  int64_t index = 0;
  std::string image_path;  // absolute
  std::string name;        // image path relative to the input root (stored in the shard)
  double timestamp = 0;    // seconds; NaN when unknown
  Eigen::Matrix4d T_world_cam = Eigen::Matrix4d::Identity();
  std::string depth_path;  // per DepthKind
};

struct DriveSource {
  std::string name;               // unique, e.g. 2011_09_26_drive_0023_sync/image_02
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // at the source resolution
  int width = 0, height = 0;      // source resolution
  bool gray = false;              // the first frame is an 8-bit one-channel PNG (stored as one channel)
  bool has_poses = true;
  DepthKind depth_kind = DepthKind::kNone;
  Eigen::Matrix4d T_cam_velo = Eigen::Matrix4d::Identity();  // kVelodyne only
  std::vector<SourceFrame> frames;
};

struct KittiRawReaderOptions {
  std::string root;                // holds <date>/<date>_drive_XXXX_sync
  std::vector<std::string> drives; // drive folder names (or "<date>/<drive>"); empty = all
  std::vector<int> cameras = {2};  // 2, 3 or both
  std::string depth = "auto";      // auto | none | velodyne | npz
};
std::vector<DriveSource> ListKittiRaw(const KittiRawReaderOptions& options);

struct KittiOdomReaderOptions {
  std::string root;                    // holds sequences/NN and poses/NN.txt
  std::vector<std::string> sequences;  // empty = all under sequences/
  std::vector<int> cameras = {2};      // 0..3 (2 = left colour)
};
std::vector<DriveSource> ListKittiOdom(const KittiOdomReaderOptions& options);

struct FolderReaderOptions {
  std::string images;  // folder of PNG/JPG images
  std::string calib;   // calib file (see ReadFolderCalib)
  int calib_row = 0;   // which camera line of the calib file the images belong to
  std::string poses;   // optional: KITTI or TUM pose file (poses of calib row 0's camera, KITTI style)
  std::string pose_format = "auto";
  std::string depth;   // optional folder of uint16 PNG depth (metres*256), same file stems
  std::string name;    // drive name (default: <parent>/<images folder>)
};
DriveSource ReadFolder(const FolderReaderOptions& options);

// Decoded image as CV_8UC3 RGB (grayscale is replicated into 3 channels), checked against the
// drive's resolution.
cv::Mat LoadFrameImage(const DriveSource& drive, const SourceFrame& frame);
// The same image resized to width x height with INTER_AREA: pixel for pixel what resizing
// LoadFrameImage's result gives, but resized before the conversion to RGB (a gray PNG is resized as one
// channel, then replicated). keep_gray: a one-channel PNG is returned as one channel (CV_8UC1, as a gray
// drive's frames are stored); any other image is still RGB.
cv::Mat LoadFrameImageResized(const DriveSource& drive, const SourceFrame& frame, int width, int height,
                              bool keep_gray = false);
// Only the decode LoadFrameImageResized starts with (its pixels as stored; for `rdvo bench preprocess`).
cv::Mat DecodeFrameOnly(const DriveSource& drive, const SourceFrame& frame);
// Depth at (width x height) with intrinsics K_out at that resolution (for LiDAR), CV_32F metres,
// 0 = missing, never interpolated.
cv::Mat LoadFrameDepth(const DriveSource& drive, const SourceFrame& frame, int width, int height,
                       const Eigen::Matrix3d& K_out);

// Image files of a folder sorted by the integer in their stem (all stems must be integers, unique).
std::vector<std::pair<int64_t, std::string>> ListIndexedImages(const std::string& dir);

}  // namespace rdvo::preprocess
