// KITTI raw on ../shared/data/kitti_raw_tiny: OXTS poses vs integrated speed, npz depth, LiDAR
// projection through the drive's real calibration chain, a --seq-len 5 shard (keyframes against the OXTS
// positions by hand, depth against a gather-style resize), and parser errors.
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

// IMU positions of the 7 frames straight from the OXTS lat/lon/alt, by the KITTI devkit's Mercator
// formula (convertOxtsToPose.m: scale = cos(lat0), earth radius 6378137 m), and the keyframe rule applied
// to them by hand. rdvo's chain adds the IMU-to-camera lever arm, which changes a frame-to-frame step
// by millimetres on this straight drive.
std::vector<Eigen::Vector3d> MercatorImuPositions(const fs::path& drive) {
  constexpr double kEarthRadius = 6378137.0, kDeg = M_PI / 180.0;
  std::vector<Eigen::Vector3d> p;
  double scale = 0;
  for (int i = 0; i < 7; ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "oxts/data/%010d.txt", i);
    std::ifstream in(drive / name);
    double lat = 0, lon = 0, alt = 0;
    in >> lat >> lon >> alt;
    if (i == 0) scale = std::cos(lat * kDeg);
    p.emplace_back(scale * kEarthRadius * lon * kDeg, scale * kEarthRadius * std::log(std::tan((90.0 + lat) * kDeg / 2)),
                   alt);
  }
  return p;
}

std::vector<int64_t> KeptByHand(const std::vector<Eigen::Vector3d>& c, double min_baseline) {
  std::vector<int64_t> kept = {0};
  for (size_t j = 1; j < c.size(); ++j)
    if ((c[j] - c[kept.back()]).norm() >= min_baseline) kept.push_back(static_cast<int64_t>(j));
  return kept;
}

// Sparse resize written as a gather, unlike the scatter under test: output pixel (i, j) takes the
// nearest of the source samples whose pixel centres map into it. Source row r maps to output row i when
// i - 1/2 <= (r + 1/2) h / H - 1/2 < i + 1/2, i.e. 2 H i <= (2r + 1) h < 2 H (i + 1), in integers.
cv::Mat GatherSparseDepth(const cv::Mat& z, int w, int h) {
  auto first = [](int i, int out, int in) {  // smallest r with (2r + 1) out >= 2 in i
    int r = 0;
    while ((2 * r + 1) * out < 2 * in * i) ++r;
    return r;
  };
  cv::Mat out(h, w, CV_32F, cv::Scalar(0));
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      float best = 0;
      for (int r = first(i, h, z.rows); r < z.rows && (2 * r + 1) * h < 2 * z.rows * (i + 1); ++r)
        for (int c = first(j, w, z.cols); c < z.cols && (2 * c + 1) * w < 2 * z.cols * (j + 1); ++c) {
          const float v = z.at<float>(r, c);
          if (v > 0 && (best == 0 || v < best)) best = v;
        }
      out.at<float>(i, j) = best;
    }
  return out;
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
    // The 0.3 m rule by hand on the OXTS positions; the stored frame-to-frame steps agree to 1 cm.
    const auto imu = MercatorImuPositions(data / kDrive);
    const std::vector<int64_t> expect_kept = KeptByHand(imu, 0.3);
    EXPECT_EQ(m.source_index, expect_kept);
    for (size_t f = 1; f < m.source_index.size(); ++f) {
      const double step = (m.T_world_cam[f].block<3, 1>(0, 3) - m.T_world_cam[f - 1].block<3, 1>(0, 3)).norm();
      EXPECT_NEAR(step, (imu[m.source_index[f]] - imu[m.source_index[f - 1]]).norm(), 0.01) << f;
    }
    const int64_t n = static_cast<int64_t>(expect_kept.size());
    ASSERT_GE(n, 5);
    ASSERT_EQ(static_cast<int64_t>(m.windows.size()), n - 5 + 1);
    EXPECT_EQ(m.windows.back(), (std::vector<int32_t>{int32_t(n - 5), int32_t(n - 4), int32_t(n - 3),
                                                      int32_t(n - 2), int32_t(n - 1)}));
    EXPECT_TRUE(m.has_depth);
    const cv::Mat depth = reader.ReadDepth(d, 0);
    const double coverage = cv::countNonZero(depth > 0) / static_cast<double>(depth.total());
    EXPECT_GT(coverage, 0.02);
    EXPECT_LT(coverage, 0.3);
    const std::string cam = d == 0 ? "image_02" : "image_03";
    // Depth equals the gather-style resize of the npz, quantised to 1/256 m.
    const cv::Mat expect = GatherSparseDepth(
        ReadNpzArray((data / kDrive / "proj_depth/velodyne" / cam / "0000000000.npz").string(), "velodyne_depth"), 416, 128);
    EXPECT_EQ(cv::countNonZero(depth > 0), cv::countNonZero(expect > 0));
    EXPECT_LE(cv::norm(depth, expect, cv::NORM_INF), 0.5 / 256 + 1e-6);
  }
  EXPECT_EQ(reader.drives()[1].name, "2011_09_26_drive_0023_sync/image_03");
  // Right camera centre sits ~0.53 m from the left one at the same frame.
  const Eigen::Vector3d dl = reader.drives()[0].T_world_cam[4].block<3, 1>(0, 3);
  const Eigen::Vector3d dr = reader.drives()[1].T_world_cam[4].block<3, 1>(0, 3);
  EXPECT_NEAR((dl - dr).norm(), 0.532, 0.005);
  EXPECT_EQ(r.manifest.total_windows(), 6);
  // The car moves 0.9-1.0 m per frame, so 0.3 m keeps every frame; a 1.5 m baseline keeps every other
  // one (the nearest decision is 1.5 m against ~1.0 m or ~1.9 m).
  const std::vector<int64_t> kept_15 = KeptByHand(MercatorImuPositions(data / kDrive), 1.5);
  ASSERT_EQ(kept_15, (std::vector<int64_t>{0, 2, 4, 6}));  // the data, not rdvo
  o.out_dir = (tmp / "out_15").string();
  o.raw_cameras = {2};
  o.seq_len = 3;
  o.min_baseline = 1.5;
  const PreprocessResult r15 = RunPreprocess(o);
  ASSERT_EQ(r15.manifest.shards.size(), 1u);
  ShardReader reader15(r15.manifest.shards[0].path);
  ASSERT_EQ(reader15.drives().size(), 1u);
  EXPECT_EQ(reader15.drives()[0].source_index, kept_15);
  EXPECT_EQ(reader15.drives()[0].windows.size(), 2u);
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
