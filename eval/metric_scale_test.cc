// The ground-plane scale (geometry/ground_plane.h) against ground truth, before any network is involved:
//  - real KITTI: the projected LiDAR depth of the raw-drive frames in ../shared/data (both colour cameras)
//    gives the camera height KITTI states (1.65 m) to within a few centimetres;
//  - rdvo synth: the exact depth of every frame gives SynthOptions::camera_height, and the same depth
//    at an unknown scale (x 0.37) gives scale = 1 / 0.37.
// BENCHMARKS.md "Metric scale from the camera height" lists the numbers these tests print.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <vector>

#include "eval/metric_scale.h"
#include "geometry/ground_plane.h"
#include "preprocess/kitti_raw.h"
#include "preprocess/synth.h"
#include "tests/test_util.h"

namespace rdvo {
namespace {

namespace fs = std::filesystem;

TEST(MetricScaleKitti, LidarGroundPlaneGivesKittisCameraHeight) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const fs::path date = data / "kitti_raw_tiny" / "2011_09_26";
  std::vector<double> heights;
  for (int camera : {2, 3}) {
    const preprocess::KittiRawCalib calib = preprocess::ReadKittiRawCalib(date.string(), camera);
    const fs::path dir = date / "2011_09_26_drive_0023_sync" / "proj_depth" / "velodyne" /
                         (std::string("image_0") + std::to_string(camera));
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".npz") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    ASSERT_GE(files.size(), 5u) << dir;
    for (const auto& f : files) {
      const cv::Mat depth = preprocess::ReadNpzArray(f.string(), "velodyne_depth");
      ASSERT_EQ(depth.type(), CV_32F);
      ASSERT_TRUE(depth.isContinuous());
      geometry::GroundPlaneOptions o;
      o.stride = 1;  // sparse LiDAR: every pixel that has a point
      const auto fit = eval::FitGroundPlane(depth, calib.K, o);
      ASSERT_TRUE(fit.ok) << f << ": " << fit.failure;
      std::printf("ground plane %s cam %d: height %.3f m (%ld of %ld points), tilt %.2f deg\n",
                  f.filename().string().c_str(), camera, fit.height, static_cast<long>(fit.inliers),
                  static_cast<long>(fit.points), std::acos(std::min(1.0, fit.normal.y())) * 180 / 3.14159265358979);
      heights.push_back(fit.height);
      EXPECT_NEAR(fit.height, 1.65, 0.08) << f;
    }
  }
  std::sort(heights.begin(), heights.end());
  const double median = heights[heights.size() / 2];
  EXPECT_NEAR(median, 1.65, 0.08);  // measured here: 1.70 (the road of drive 0023 vs the 1.65 m of KITTI's set-up sheet)
  ::testing::Test::RecordProperty("median_lidar_height", std::to_string(median));
}

TEST(MetricScaleSynth, ExactDepthGivesTheSceneCameraHeightAtAnyScale) {
  preprocess::SynthOptions so;
  so.frames = 8;
  so.height = 64;
  so.width = 208;
  const preprocess::SynthScene scene(so, 5);
  const Eigen::Matrix3d K = scene.K();
  geometry::MetricScale scale(so.camera_height, 5);
  for (int f = 0; f < so.frames; ++f) {
    cv::Mat rgb, depth;
    scene.Render(f, &rgb, &depth);
    ASSERT_EQ(depth.type(), CV_32F);
    // The camera bobs by a few cm and pitches by < 1 degree (synth.h): the height is 1.65 m +- 4 %.
    const auto exact = eval::FitGroundPlane(depth, K);
    ASSERT_TRUE(exact.ok) << "frame " << f << ": " << exact.failure;
    EXPECT_NEAR(exact.height, so.camera_height, 0.04 * so.camera_height) << "frame " << f;
    std::printf("synth frame %d: ground plane height %.4f m (scene camera height %.2f m)\n", f, exact.height,
                so.camera_height);
    // The same depth at a self-supervised model's unknown scale: the same plane, scaled (scale-free fit).
    cv::Mat shrunk = depth * 0.37;
    const auto fit = eval::FitGroundPlane(shrunk, K);
    ASSERT_TRUE(fit.ok) << "frame " << f << ": " << fit.failure;
    EXPECT_NEAR(fit.height, 0.37 * exact.height, 1e-4 * exact.height) << "frame " << f;
    EXPECT_EQ(fit.inliers, exact.inliers);
    EXPECT_NEAR(scale.Update(fit), 1 / 0.37, 0.04 / 0.37) << "frame " << f;
  }
}

}  // namespace
}  // namespace rdvo
