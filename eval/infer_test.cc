// Streaming inference: carried state == RunSequence, --reset-every == separate runs, written depth PNG16
// read back == prediction to 1/256 m, trajectories chained from P_{t->t-1} and round-tripping KITTI/TUM.
#include "eval/infer.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "eval/depth_metrics.h"
#include "eval/npy.h"
#include "geometry/pose_io.h"
#include "geometry/se3.h"
#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

using rdvo::testing::TempDir;

model::ModelConfig TinyConfig() {
  model::ModelConfig c = model::ModelConfig::Preset("tiny");
  return c;
}

// A random checkpoint (tiny preset) saved and loaded back, in eval mode.
model::LoadedModel MakeModel(const std::filesystem::path& dir) {
  torch::manual_seed(3);
  const model::ModelConfig c = TinyConfig();
  model::DepthNet depth(c);
  model::PoseNet pose(c);
  model::SaveModel(dir.string(), c, depth, pose);
  return model::LoadModel(dir.string());
}

torch::Tensor RandomFrames(int64_t T, const model::ModelConfig& c) {
  torch::manual_seed(11);
  // Smooth-ish content so that the nets see structure, in [0, 1].
  return torch::rand({1, T, 3, c.height, c.width});
}

Eigen::Matrix4d PoseVecToEigenForTest(const torch::Tensor& pose_vec, geometry::RotationParam rotation) {
  const torch::Tensor P = geometry::PoseVecToMatrix(pose_vec.to(torch::kFloat64), rotation).reshape({4, 4});
  Eigen::Matrix4d out;
  for (int a = 0; a < 4; ++a)
    for (int b = 0; b < 4; ++b) out(a, b) = P[a][b].item<double>();
  return out;
}

class InferTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

TEST_F(InferTest, StreamEqualsSequenceWithCarriedState) {
  TempDir tmp("infer");
  auto m = MakeModel(tmp / "ckpt");
  const auto images = RandomFrames(30, m.config);
  torch::NoGradGuard ng;
  const model::SequenceOutput ref = model::RunSequence(m.depth, m.pose, images);
  StreamingInference stream(m.depth, m.pose, m.config);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  double max_depth_diff = 0, max_pose_diff = 0;
  for (int64_t t = 0; t < 30; ++t) {
    const auto r = stream.Step(images.select(1, t));
    max_depth_diff = std::max(max_depth_diff, (r.inv_depth - ref.inv_depth.select(1, t)).abs().max().item<double>());
    max_pose_diff = std::max(max_pose_diff, (r.pose_vec - ref.pose_vec.select(1, t)).abs().max().item<double>());
    // Chain T_world_t = T_world_{t-1} * T_{t-1}_t with T_{t-1}_t = PoseVecToMatrix(P_{t->t-1}).
    const torch::Tensor P = geometry::PoseVecToMatrix(ref.pose_vec.select(1, t).to(torch::kFloat64), m.config.rotation);
    Eigen::Matrix4d Pe;
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) Pe(a, b) = P[0][a][b].item<double>();
    T = T * Pe;
    EXPECT_LT((r.T_world_cam - T).norm(), 1e-5) << t;
  }
  EXPECT_LT(max_depth_diff, 1e-5);
  EXPECT_LT(max_pose_diff, 1e-6);
  // The state matters: frame 29 alone (fresh state) gives a different depth.
  StreamingInference fresh(m.depth, m.pose, m.config);
  const auto alone = fresh.Step(images.select(1, 29));
  EXPECT_GT((alone.inv_depth - ref.inv_depth.select(1, 29)).abs().max().item<double>(), 1e-4);
  EXPECT_EQ(ref.pose_vec.select(1, 0).abs().max().item<double>(), 0.0);
}

// A model whose config refines poses: with K the streamed T_{t-1}_t comes from direct alignment (here:
// an untrained net whose depth is exactly 10 m everywhere — depth_init with a zeroed output conv — and
// frames of a textured wall 10 m away sliding 0.5 m to the right per frame, so the refined x translation
// is 0.5 m while the net's own is ~0); without K the net's pose is used unchanged.
TEST_F(InferTest, PoseRefinementNeedsKAndRecoversASlidingWall) {
  TempDir tmp("infer");
  torch::manual_seed(3);
  model::ModelConfig c = TinyConfig();
  c.depth_init = 10.0;
  c.pose_refine_iterations = 6;
  model::DepthNet depth(c);
  model::PoseNet pose(c);
  {
    torch::NoGradGuard no_grad;
    depth->named_parameters()["out_conv.weight"].zero_();
  }
  model::SaveModel((tmp / "ckpt").string(), c, depth, pose);
  auto m = model::LoadModel((tmp / "ckpt").string());
  const double fx = 0.58 * c.width, fy = 1.92 * c.height, cx = (c.width - 1) / 2.0, cy = (c.height - 1) / 2.0;
  Eigen::Matrix3d K;
  K << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  const int T = 4;
  auto frames = torch::zeros({T, 1, 3, c.height, c.width});
  auto acc = frames.accessor<float, 5>();
  for (int k = 0; k < T; ++k)
    for (int v = 0; v < c.height; ++v)
      for (int u = 0; u < c.width; ++u) {
        // Camera k sits at x = 0.5 k; the wall point seen by pixel (u, v) is at x = 0.5 k + 10 (u - cx) / fx.
        const double X = 0.5 * k + 10.0 * (u - cx) / fx, Y = 10.0 * (v - cy) / fy;
        for (int ch = 0; ch < 3; ++ch)
          acc[k][0][ch][v][u] = static_cast<float>(0.5 + 0.2 * std::sin(1.7 * X + 0.9 * ch) + 0.15 * std::sin(1.1 * Y - 0.6 * X));
      }
  torch::NoGradGuard ng;
  StreamingInference with_k(m.depth, m.pose, m.config, 0, K);
  StreamingInference without_k(m.depth, m.pose, m.config);
  for (int k = 0; k < T; ++k) {
    const auto a = with_k.Step(frames[k]);
    const auto b = without_k.Step(frames[k]);
    EXPECT_FALSE(b.refined);
    EXPECT_LT((b.T_prev_cur - PoseVecToEigenForTest(b.pose_vec, c.rotation)).norm(), 1e-6);
    // The refined stream still reports the pose net's own pose (the same net, the same states).
    EXPECT_LT((a.T_prev_cur_net - PoseVecToEigenForTest(a.pose_vec, c.rotation)).norm(), 1e-6);
    EXPECT_LT((a.T_prev_cur_net - b.T_prev_cur).norm(), 1e-6);
    if (k == 0) {
      EXPECT_FALSE(a.refined);
      EXPECT_LT((a.T_prev_cur - Eigen::Matrix4d::Identity()).norm(), 1e-9);
      continue;
    }
    EXPECT_TRUE(a.refined);
    // T_{k-1}_k maps points of camera k into camera k-1: x + 0.5.
    EXPECT_NEAR(a.T_prev_cur(0, 3), 0.5, 0.02) << k;
    EXPECT_LT(std::abs(a.T_prev_cur(2, 3)), 0.05) << k;
    EXPECT_LT(std::abs(b.T_prev_cur(0, 3)), 0.05) << "the untrained net's own translation is ~0";
  }
}

TEST_F(InferTest, ResetEveryEqualsSeparateRuns) {
  TempDir tmp("infer");
  auto m = MakeModel(tmp / "ckpt");
  const auto images = RandomFrames(30, m.config);
  torch::NoGradGuard ng;
  StreamingInference stream(m.depth, m.pose, m.config, /*reset_every=*/10);
  std::vector<torch::Tensor> depth, pose;
  for (int64_t t = 0; t < 30; ++t) {
    const auto r = stream.Step(images.select(1, t));
    depth.push_back(r.inv_depth);
    pose.push_back(r.pose_vec);
  }
  for (int k = 0; k < 3; ++k) {
    const auto ref = model::RunSequence(m.depth, m.pose, images.slice(1, 10 * k, 10 * k + 10));
    for (int t = 0; t < 10; ++t) {
      EXPECT_LT((depth[10 * k + t] - ref.inv_depth.select(1, t)).abs().max().item<double>(), 1e-5) << k << " " << t;
      EXPECT_LT((pose[10 * k + t] - ref.pose_vec.select(1, t)).abs().max().item<double>(), 1e-6) << k << " " << t;
    }
  }
  EXPECT_EQ(pose[10].abs().max().item<double>(), 0.0);  // first frame after a reset: identity
  EXPECT_GT(pose[9].abs().max().item<double>(), 0.0);
}

// --context N: every frame's depth and pose are the last of a window of N frames from fresh states (here
// rebuilt independently with RunSequence per window), and the trajectory chains those poses.
TEST_F(InferTest, ContextGivesEveryFrameTheLastOfAFreshWindow) {
  TempDir tmp("infer");
  auto m = MakeModel(tmp / "ckpt");
  const int64_t T = 12, N = 3;
  const auto images = RandomFrames(T, m.config);
  torch::NoGradGuard ng;
  StreamingInference stream(m.depth, m.pose, m.config, 0, std::nullopt, N);
  Eigen::Matrix4d T_world = Eigen::Matrix4d::Identity();
  for (int64_t t = 0; t < T; ++t) {
    const auto r = stream.Step(images.select(1, t));
    const int64_t begin = std::max<int64_t>(0, t - N + 1);
    const auto ref = model::RunSequence(m.depth, m.pose, images.slice(1, begin, t + 1));
    const auto xi = ref.inv_depth.select(1, t - begin), p = ref.pose_vec.select(1, t - begin);
    EXPECT_LT(((r.inv_depth - xi).abs() / xi).max().item<double>(), 1e-5) << t;
    EXPECT_LT((r.pose_vec - p).abs().max().item<double>(), 1e-6) << t;
    T_world = T_world * PoseVecToEigenForTest(p, m.config.rotation);
    EXPECT_LT((r.T_world_cam - T_world).norm(), 1e-5) << t;
    if (t > 0) EXPECT_GT(r.pose_vec.abs().max().item<double>(), 0.0) << "only frame 0 has no previous view";
  }
  // A one-frame context has no pose, and a context does not combine with --reset-every.
  EXPECT_THROW(StreamingInference(m.depth, m.pose, m.config, 0, std::nullopt, 1), std::invalid_argument);
  EXPECT_THROW(StreamingInference(m.depth, m.pose, m.config, 0, std::nullopt, -2), std::invalid_argument);
  EXPECT_THROW(StreamingInference(m.depth, m.pose, m.config, 10, std::nullopt, 3), std::invalid_argument);
  InferOptions o;
  o.checkpoint = "c";
  o.input = "i";
  o.out = "o";
  o.context = 1;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o.context = 2;
  o.reset_every = 5;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o.reset_every = 0;
  EXPECT_NO_THROW(o.Check());
}

TEST_F(InferTest, RunInferenceWritesDepthAndTrajectories) {
  TempDir tmp("infer");
  MakeModel(tmp / "ckpt");
  const auto c = TinyConfig();
  std::filesystem::create_directories(tmp / "images");
  std::mt19937 rng(5);
  for (int i = 0; i < 12; ++i) {
    cv::Mat bgr(75, 248, CV_8UC3);  // not the network size: resized
    cv::randu(bgr, 0, 255);
    char name[32];
    std::snprintf(name, sizeof(name), "%010d.png", i);
    cv::imwrite((tmp / "images" / name).string(), bgr);
  }
  {
    std::ofstream(tmp / "calib.txt") << "P0: 500 0 123.5 0 0 500 37 0 0 0 1 0\n";
  }
  InferOptions o;
  o.checkpoint = (tmp / "ckpt").string();
  o.input = (tmp / "images").string();
  o.out = (tmp / "out").string();
  o.calib = (tmp / "calib.txt").string();
  o.write_npy = true;
  const auto wall_start = std::chrono::steady_clock::now();
  const InferSummary s = RunInference(o);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  ASSERT_EQ(s.frames, 12);
  // fps counts the network steps only: a part of this call's wall time, and 12 frames over it.
  EXPECT_GT(s.seconds, 0.0);
  EXPECT_LE(s.seconds, wall);
  EXPECT_DOUBLE_EQ(s.frames_per_second, 12 / s.seconds);
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(std::ifstream(tmp / "out" / "infer.json")).at("frames_per_second").get<double>(),
                   s.frames_per_second);
  for (const auto& name : s.names) {
    const cv::Mat png = ReadDepthFile((tmp / "out" / "depth" / (name + ".png")).string());
    const cv::Mat npy = ReadNpyImage((tmp / "out" / "npy" / (name + ".npy")).string());
    ASSERT_EQ(png.rows, c.height);
    ASSERT_EQ(png.cols, c.width);
    EXPECT_LE(cv::norm(png, npy, cv::NORM_INF), 0.5 / 256 + 1e-4) << name;  // PNG16 quantisation
    EXPECT_TRUE(std::filesystem::exists(tmp / "out" / "preview" / (name + ".png")));
  }
  EXPECT_EQ(s.names.front(), "0000000000");
  const auto kitti = geometry::ReadPoseFile((tmp / "out" / "poses_kitti.txt").string());
  const auto tum = geometry::ReadPoseFile((tmp / "out" / "poses_tum.txt").string());
  EXPECT_EQ(kitti.format, geometry::PoseFormat::kKitti);
  EXPECT_EQ(tum.format, geometry::PoseFormat::kTum);
  ASSERT_EQ(kitti.size(), 12u);
  ASSERT_EQ(tum.size(), 12u);
  for (size_t i = 0; i < 12; ++i) {
    EXPECT_EQ((kitti.T_world_cam[i] - s.T_world_cam[i]).norm(), 0.0) << i;
    EXPECT_LT((tum.T_world_cam[i] - s.T_world_cam[i]).norm(), 1e-9) << i;
    EXPECT_EQ(tum.timestamps[i], static_cast<double>(i));  // no source timestamps: frame index
  }
  EXPECT_EQ((kitti.T_world_cam[0] - Eigen::Matrix4d::Identity()).norm(), 0.0);
  // K scaled from 248 x 75 to the network size: fx * 104/248, cx' = (cx + 0.5) * sx - 0.5.
  std::ifstream calib(tmp / "out" / "calib.txt");
  double K[9];
  for (double& k : K) calib >> k;
  EXPECT_NEAR(K[0], 500.0 * c.width / 248, 1e-9);
  EXPECT_NEAR(K[2], (123.5 + 0.5) * c.width / 248 - 0.5, 1e-9);
  EXPECT_NEAR(K[5], (37 + 0.5) * c.height / 75.0 - 0.5, 1e-9);
  EXPECT_EQ(nlohmann::json::parse(std::ifstream(tmp / "out" / "infer.json")).at("context").get<int>(), 0);

  // With a 2-frame context: recorded, and the depth of a late frame differs from the carried stream's.
  o.context = 2;
  o.out = (tmp / "out2").string();
  RunInference(o);
  EXPECT_EQ(nlohmann::json::parse(std::ifstream(tmp / "out2" / "infer.json")).at("context").get<int>(), 2);
  const cv::Mat late = ReadNpyImage((tmp / "out" / "npy" / (s.names[11] + ".npy")).string());
  const cv::Mat late2 = ReadNpyImage((tmp / "out2" / "npy" / (s.names[11] + ".npy")).string());
  EXPECT_GT(cv::norm(late, late2, cv::NORM_INF), 1e-3);
  o.context = 0;

  // Bad input: one clear error.
  o.input = (tmp / "nothing").string();
  try {
    RunInference(o);
    ADD_FAILURE();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("input does not exist"), std::string::npos) << e.what();
  }
}

TEST_F(InferTest, ReadCalibrationFormats) {
  TempDir tmp("infer");
  std::ofstream(tmp / "k.txt") << "718.856 0 607.1928 0 718.856 185.2157 0 0 1\n";
  EXPECT_DOUBLE_EQ(ReadCalibration((tmp / "k.txt").string())(0, 2), 607.1928);
  std::ofstream(tmp / "cam.txt") << "calib_time: 09-Jan-2012 13:57:47\nP_rect_02: 7.215377e+02 0 6.095593e+02 "
                                    "4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 0 0 1 2.745884e-03\n";
  EXPECT_DOUBLE_EQ(ReadCalibration((tmp / "cam.txt").string())(1, 2), 1.728540e+02);
  std::ofstream(tmp / "bad.txt") << "1 2 3\n";
  EXPECT_THROW(ReadCalibration((tmp / "bad.txt").string()), std::runtime_error);
}

}  // namespace
}  // namespace rdvo::eval
