// The user's own video, end to end through the CLI (issue 18), scored against ground truth: a tiny model
// trained (supervised, 300 steps) on a synthetic drive rendered at KITTI's 10 fps; the same drive rendered
// at 30 fps and written as an MJPG video with cv::VideoWriter; `rdvo infer` on the video with no
// calibration and --camera-height 1.65 (the synth camera's height). rdvo thins the video to every 3rd frame
// (10 fps again, what the model was trained on) and assumes KITTI's field of view (the synth camera's is
// 81.5 degrees). Checked here, independently of rdvo's evaluation code: the kept frames' depth against
// the rendered depth, and the metric trajectory's steps against the rendered poses.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <Eigen/Core>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/depth_metrics.h"
#include "geometry/pose_io.h"
#include "tests/test_util.h"

namespace rdvo {
namespace {

namespace fs = std::filesystem;
using testing::RdvoBin;
using testing::RunCommand;

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

// Mean |pred - gt| / gt over pixels with gt > 0 (the AbsRel of the Eigen protocol without crop or clamp).
double AbsRel(const cv::Mat& pred, const cv::Mat& gt) {
  double sum = 0;
  int64_t n = 0;
  for (int r = 0; r < gt.rows; ++r)
    for (int c = 0; c < gt.cols; ++c) {
      const float g = gt.at<float>(r, c);
      if (!(g > 0)) continue;
      sum += std::abs(pred.at<float>(r, c) - g) / g;
      ++n;
    }
  return n ? sum / static_cast<double>(n) : NAN;
}

// The steps T_{k-1}_k's translations, in the frame of k-1.
std::vector<Eigen::Vector3d> Steps(const std::vector<Eigen::Matrix4d>& T_world_cam) {
  std::vector<Eigen::Vector3d> out;
  for (size_t k = 1; k < T_world_cam.size(); ++k)
    out.push_back((T_world_cam[k - 1].inverse() * T_world_cam[k]).block<3, 1>(0, 3));
  return out;
}

TEST(OwnVideo, DepthAndMetricTrajectoryOfAVideoWithoutCalibrationAgainstGroundTruth) {
  RDVO_REQUIRE_PREREQUISITE(fs::exists(RdvoBin()), "the rdvo binary at " + RdvoBin());
  testing::TempDir tmp("rdvo-own-video");
  const std::string rdvo = RdvoBin();
  auto run = [](const std::string& cmd) {
    const auto r = RunCommand(cmd);
    EXPECT_EQ(r.exit_code, 0) << cmd << "\n" << r.output;
    return r;
  };
  // Training: 40 frames at 10 fps; the video: the same drive (seed 11) at 30 fps, 120 frames.
  run(rdvo + " synth --out " + Q(tmp / "train") + " --num-sequences 1 --frames 40 --height 32 --width 104 --seed 11");
  run(rdvo + " synth --out " + Q(tmp / "video") + " --num-sequences 1 --frames 120 --fps 30 --height 32 --width 104 "
             "--seed 11");
  run(rdvo + " preprocess --kitti-odom " + Q(tmp / "train") + " --sequences 00 --height 32 --width 104 --seq-len 3 "
             "--progress=false --out " + Q(tmp / "shards"));
  run(rdvo + " train --data " + Q(tmp / "shards") + " --out " + Q(tmp / "run") + " --config tiny --preset rdvo "
             "--mode supervised --threads 1 --max_steps 300 --log_every 0 --notensorboard");
  ASSERT_FALSE(HasFailure());
  const fs::path frames = tmp / "video" / "sequences" / "00";
  const fs::path clip = tmp / "clip.avi";
  {
    cv::VideoWriter writer;
    for (int f = 0; f < 120; ++f) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", f);
      const cv::Mat bgr = cv::imread((frames / "image_2" / name).string(), cv::IMREAD_COLOR);
      ASSERT_FALSE(bgr.empty()) << name;
      if (f == 0) ASSERT_TRUE(writer.open(clip.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30.0, bgr.size()));
      writer.write(bgr);
    }
  }
  const auto r = run(rdvo + " infer --threads 1 --npy --checkpoint " + Q(tmp / "run") + "/$(cat " +
                     Q(tmp / "run" / "latest") + ") --input " + Q(clip) + " --out " + Q(tmp / "pred") +
                     " --camera-height 1.65");
  ASSERT_FALSE(HasFailure());
  EXPECT_NE(r.output.find("keeping every 3-th frame"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("no --calib: assuming"), std::string::npos) << r.output;
  nlohmann::json info;
  std::ifstream(tmp / "pred" / "infer.json") >> info;
  EXPECT_EQ(info["frame_rate"]["frames_kept"], 40);
  EXPECT_EQ(info["camera"]["K_from"], "default_fov");

  // Depth: the kept frames 0, 3, ..., 117 against the rendered depth, metric (ground-plane scale, no GT).
  double abs_rel = 0, baseline = 0;
  int n = 0;
  for (int f = 0; f < 120; f += 3) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d", f);
    const cv::Mat pred = eval::ReadDepthFile((tmp / "pred" / "npy" / (std::string(name) + ".npy")).string());
    cv::Mat gt = eval::ReadDepthFile((frames / "depth" / (std::string(name) + ".png")).string());
    ASSERT_EQ(pred.size(), gt.size()) << name;
    abs_rel += AbsRel(pred, gt);
    // The reference a learned model must beat: every pixel at the frame's median GT depth.
    std::vector<float> valid;
    for (int y = 0; y < gt.rows; ++y)
      for (int x = 0; x < gt.cols; ++x)
        if (gt.at<float>(y, x) > 0) valid.push_back(gt.at<float>(y, x));
    std::nth_element(valid.begin(), valid.begin() + valid.size() / 2, valid.end());
    baseline += AbsRel(cv::Mat(gt.size(), CV_32F, cv::Scalar(valid[valid.size() / 2])), gt);
    ++n;
  }
  abs_rel /= n;
  baseline /= n;
  std::printf("own video: AbsRel %.4f (metric, ground-plane scale; constant-median-depth reference %.4f)\n", abs_rel,
              baseline);
  EXPECT_LT(abs_rel, 0.2);
  EXPECT_LT(abs_rel, 0.5 * baseline);

  // Trajectory: its steps against the rendered poses of the kept frames, in metres (no alignment).
  const auto gt_poses = geometry::ReadPoseFile((tmp / "video" / "poses" / "00.txt").string()).T_world_cam;
  std::vector<Eigen::Matrix4d> kept;
  for (size_t f = 0; f < gt_poses.size(); f += 3) kept.push_back(gt_poses[f]);
  const auto pred_poses = geometry::ReadPoseFile((tmp / "pred" / "poses_kitti.txt").string()).T_world_cam;
  ASSERT_EQ(pred_poses.size(), kept.size());
  const auto sg = Steps(kept), sp = Steps(pred_poses);
  double length_gt = 0, length_pred = 0, cos_min = 1;
  for (size_t k = 0; k < sg.size(); ++k) {
    length_gt += sg[k].norm();
    length_pred += sp[k].norm();
    cos_min = std::min(cos_min, sg[k].dot(sp[k]) / (sg[k].norm() * sp[k].norm() + 1e-12));
  }
  std::printf("own video: path %.2f m (ground truth %.2f m, ratio %.3f); worst step direction cos %.4f\n",
              length_pred, length_gt, length_pred / length_gt, cos_min);
  EXPECT_NEAR(length_pred / length_gt, 1.0, 0.15);  // metric without ground truth: within 15 %
  EXPECT_GT(cos_min, 0.95);                         // every step points the way the camera moved
}

}  // namespace
}  // namespace rdvo
