// KITTI raw on ../shared/data/kitti_raw_tiny: OXTS poses vs integrated speed, npz depth, LiDAR
// projection through the drive's real calibration chain, a --seq-len 5 shard, and parser errors.
#include "preprocess/kitti_raw.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>

#include "geometry/se3_eigen.h"
#include "preprocess/calib.h"
#include "preprocess/preprocess.h"
#include "preprocess/source.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

const char* kDate = "kitti_raw_tiny/2011_09_26";
const char* kDrive = "kitti_raw_tiny/2011_09_26/2011_09_26_drive_0023_sync";

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(KittiRaw, OxtsPathLengthMatchesIntegratedSpeed) {
  RDVO_REQUIRE_SHARED_DATA(data);
  KittiRawReaderOptions o;
  o.root = (data / "kitti_raw_tiny").string();
  const auto drives = ListKittiRaw(o);
  ASSERT_EQ(drives.size(), 1u);
  const DriveSource& d = drives[0];
  ASSERT_EQ(d.frames.size(), 7u);
  EXPECT_EQ(d.name, "2011_09_26_drive_0023_sync/image_02");
  EXPECT_EQ(d.width, 1242);
  EXPECT_EQ(d.height, 375);
  EXPECT_EQ(d.depth_kind, DepthKind::kNpz);
  double path = 0, integral = 0;
  std::vector<double> speed;
  for (int i = 0; i < 7; ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/oxts/data/%010d.txt", i);
    const OxtsPacket p = ReadOxtsFile((data / kDrive).string() + name);
    speed.push_back(std::hypot(p.vf, p.vl));
  }
  for (int i = 1; i < 7; ++i) {
    path += (d.frames[i].T_world_cam.block<3, 1>(0, 3) - d.frames[i - 1].T_world_cam.block<3, 1>(0, 3)).norm();
    const double dt = d.frames[i].timestamp - d.frames[i - 1].timestamp;
    EXPECT_GT(dt, 0.05);
    EXPECT_LT(dt, 0.15);
    integral += 0.5 * (speed[i] + speed[i - 1]) * dt;
  }
  EXPECT_GT(integral, 1.0);  // the car moves
  EXPECT_NEAR(path / integral, 1.0, 0.05) << "path " << path << " m vs integral " << integral << " m";
  std::printf("path %.4f m, integral of speed %.4f m\n", path, integral);
  // Camera poses are rigid transforms and frame 0's IMU is the world origin.
  EXPECT_LT(geometry::OrthonormalityError(d.frames[3].T_world_cam.topLeftCorner<3, 3>()), 1e-5);  // the calibration R has 7 digits
}

TEST(KittiRaw, CalibrationChainGivesTheStereoBaselineAndProjectsKnownPoints) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const KittiRawCalib c2 = ReadKittiRawCalib((data / kDate).string(), 2);
  const KittiRawCalib c3 = ReadKittiRawCalib((data / kDate).string(), 3);
  // P_rect_02 / P_rect_03 of this date: b = K^-1 P[:,3]; the 02 -> 03 offset is the 0.53 m baseline.
  const Eigen::Vector3d d = (c3.T_cam_velo * geometry::SE3InverseEigen(c2.T_cam_velo)).block<3, 1>(0, 3);
  EXPECT_NEAR(d.x(), -3.395242e+02 / 7.215377e+02 - 4.485728e+01 / 7.215377e+02, 1e-3);
  EXPECT_NEAR(d.norm(), 0.532, 0.005);
  EXPECT_DOUBLE_EQ(c2.K(0, 0), 7.215377e+02);
  EXPECT_DOUBLE_EQ(c2.K(0, 2), 6.095593e+02);
  // Known answers: points placed in the rectified camera at known pixels/depths, moved into the
  // Velodyne frame with the real chain, must project back to those pixels at a resized resolution.
  const int W = 416, H = 128;
  Eigen::Matrix3d K = c2.K;
  K.row(0) *= static_cast<double>(W) / 1242;
  K.row(1) *= static_cast<double>(H) / 375;
  const Eigen::Matrix4d T_velo_cam = geometry::SE3InverseEigen(c2.T_cam_velo);
  auto velo_point = [&](double u, double v, double z) {
    const Eigen::Vector3d p_cam = z * (K.inverse() * Eigen::Vector3d(u, v, 1));
    return Eigen::Vector3d((T_velo_cam * p_cam.homogeneous()).head<3>());
  };
  std::vector<Eigen::Vector3d> pts = {velo_point(100, 50, 12.5), velo_point(100.3, 49.8, 20.0),  // same pixel
                                      velo_point(7, 120, 3.25), velo_point(500, 60, 8),          // outside
                                      velo_point(30, 30, -5)};                                   // behind
  const cv::Mat depth = ProjectLidarToDepth(pts, c2.T_cam_velo, K, W, H);
  EXPECT_NEAR(depth.at<float>(50, 100), 12.5f, 1e-4);  // nearest wins
  EXPECT_NEAR(depth.at<float>(120, 7), 3.25f, 1e-4);
  EXPECT_EQ(cv::countNonZero(depth), 2);
  // The Velodyne sits ~0.27 m behind and ~0.08 m above camera 0: the camera-frame origin of the
  // Velodyne is at about (0, -0.08, -0.27) (+ the 02 offset of 0.06 m in x).
  const Eigen::Vector3d t = c2.T_cam_velo.block<3, 1>(0, 3);
  EXPECT_NEAR(t.z(), -0.27, 0.02);
  EXPECT_NEAR(t.y(), -0.08, 0.02);
}

TEST(KittiRaw, NpzDepthIsReadableAndSparseResizeInventsNothing) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const cv::Mat z = ReadNpzArray((data / kDrive / "proj_depth/velodyne/image_02/0000000000.npz").string(),
                                 "velodyne_depth");
  ASSERT_EQ(z.rows, 375);
  ASSERT_EQ(z.cols, 1242);
  const int valid = cv::countNonZero(z > 0);
  EXPECT_GT(valid, 10000);
  EXPECT_LT(valid, 40000);
  double mn, mx;
  cv::minMaxLoc(z, &mn, &mx);
  EXPECT_GE(mn, 0);
  EXPECT_LT(mx, 120);
  EXPECT_GT(mx, 10);
  const cv::Mat small = ResizeSparseDepth(z, 416, 128);
  // Every stored value is one of the source values (nothing interpolated).
  std::set<float> source_values;
  for (int r = 0; r < z.rows; ++r)
    for (int c = 0; c < z.cols; ++c)
      if (z.at<float>(r, c) > 0) source_values.insert(z.at<float>(r, c));
  int checked = 0;
  for (int r = 0; r < small.rows; ++r)
    for (int c = 0; c < small.cols; ++c)
      if (small.at<float>(r, c) > 0) {
        EXPECT_TRUE(source_values.count(small.at<float>(r, c)));
        ++checked;
      }
  EXPECT_GT(checked, 3000);
  EXPECT_LE(checked, valid);
  // A single sample lands at the pixel-centre-mapped location.
  cv::Mat one(375, 1242, CV_32F, cv::Scalar(0));
  one.at<float>(200, 600) = 7.5f;
  const cv::Mat moved = ResizeSparseDepth(one, 416, 128);
  const long col = std::lround((600 + 0.5) * 416.0 / 1242 - 0.5), row = std::lround((200 + 0.5) * 128.0 / 375 - 0.5);
  EXPECT_EQ(moved.at<float>(row, col), 7.5f);
  EXPECT_EQ(cv::countNonZero(moved), 1);
}

TEST(KittiRaw, SeqLen5ShardFromTheSevenFrames) {
  RDVO_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp("raw");
  PreprocessOptions o;
  o.kitti_raw = (data / "kitti_raw_tiny").string();
  o.raw_cameras = {2, 3};
  o.out_dir = (tmp / "out").string();
  o.seq_len = 5;
  o.progress = false;
  o.jobs = 2;
  const PreprocessResult r = RunPreprocess(o);
  ASSERT_EQ(r.manifest.shards.size(), 1u);
  ShardReader reader(r.manifest.shards[0].path);
  ASSERT_EQ(reader.drives().size(), 2u);
  for (size_t d = 0; d < 2; ++d) {
    const DriveMeta& m = reader.drives()[d];
    // Independent 0.3 m rule over the stored poses of all 7 frames: the car moves > 0.3 m per frame.
    EXPECT_EQ(m.num_frames(), 7);
    EXPECT_EQ(m.windows.size(), 3u);  // 7 - 5 + 1
    EXPECT_EQ(m.windows[2], (std::vector<int32_t>{2, 3, 4, 5, 6}));
    EXPECT_TRUE(m.has_depth);
    const cv::Mat depth = reader.ReadDepth(d, 0);
    const double coverage = cv::countNonZero(depth > 0) / static_cast<double>(depth.total());
    EXPECT_GT(coverage, 0.02);
    EXPECT_LT(coverage, 0.3);
    // Depth equals the sparse resize of the npz, quantised to 1/256 m.
    const std::string cam = d == 0 ? "image_02" : "image_03";
    const cv::Mat expect = ResizeSparseDepth(
        ReadNpzArray((data / kDrive / "proj_depth/velodyne" / cam / "0000000000.npz").string(), "velodyne_depth"), 416, 128);
    EXPECT_LE(cv::norm(depth, expect, cv::NORM_INF), 0.5 / 256 + 1e-6);
  }
  EXPECT_EQ(reader.drives()[1].name, "2011_09_26_drive_0023_sync/image_03");
  // Right camera centre sits ~0.53 m from the left one at the same frame.
  const Eigen::Vector3d dl = reader.drives()[0].T_world_cam[4].block<3, 1>(0, 3);
  const Eigen::Vector3d dr = reader.drives()[1].T_world_cam[4].block<3, 1>(0, 3);
  EXPECT_NEAR((dl - dr).norm(), 0.532, 0.005);
  EXPECT_EQ(r.manifest.total_windows(), 6);
}

TEST(KittiRaw, MalformedInputsNameFileAndLine) {
  testing::TempDir tmp("bad");
  {
    std::ofstream(tmp / "oxts.txt") << "49.0 8.4 112.0 0.1 0.2 0.3 1 2 3\n";
    const std::string e = ErrorOf([&] { ReadOxtsFile((tmp / "oxts.txt").string()); });
    EXPECT_NE(e.find((tmp / "oxts.txt").string() + ":1:"), std::string::npos) << e;
    EXPECT_NE(e.find("30"), std::string::npos) << e;
  }
  {
    std::ofstream(tmp / "calib_cam_to_cam.txt") << "calib_time: 09-Jan-2012 13:57:47\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
                                                   "P_rect_02: 7.2e+02 0.0 6.0e+02 4.4e+01 0.0 7.2e+02 1.7e+02 x 0 0 1 0\n";
    const std::string e = ErrorOf([&] { KeyValueCalib::Read((tmp / "calib_cam_to_cam.txt").string()); });
    EXPECT_NE(e.find("calib_cam_to_cam.txt:3:"), std::string::npos) << e;
    EXPECT_NE(e.find("'x'"), std::string::npos) << e;
  }
  {
    std::ofstream(tmp / "calib.txt") << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP1: 1 2 3\n";
    const std::string e = ErrorOf([&] { ReadFolderCalib((tmp / "calib.txt").string()); });
    EXPECT_NE(e.find("calib.txt:2:"), std::string::npos) << e;
  }
  {
    std::ofstream(tmp / "timestamps.txt") << "2011-09-26 13:17:59.293761040\n2011-09-26 13:17:xx\n";
    const std::string e = ErrorOf([&] { ReadKittiTimestamps((tmp / "timestamps.txt").string()); });
    EXPECT_NE(e.find("timestamps.txt:2:"), std::string::npos) << e;
  }
  EXPECT_NEAR(ParseKittiTimestamp("1970-01-02 00:00:01.5", "x", 1), 86401.5, 1e-9);
}

}  // namespace
}  // namespace rdvo::preprocess
