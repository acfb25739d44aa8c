#include "preprocess/synth.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "geometry/camera.h"
#include "preprocess/keyframes.h"
#include "geometry/warp.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::TempDir;

std::vector<Eigen::Matrix4d> ReadKittiPoses(const fs::path& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  std::vector<Eigen::Matrix4d> poses;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ss(line);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) ss >> T(r, c);
    EXPECT_FALSE(ss.fail()) << path << ": " << line;
    poses.push_back(T);
  }
  return poses;
}

Eigen::Matrix3d ReadP2(const fs::path& calib) {
  std::ifstream in(calib);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("P2:", 0) != 0) continue;
    std::istringstream ss(line.substr(3));
    double p[12];
    for (double& x : p) ss >> x;
    Eigen::Matrix3d K;
    K << p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10];
    return K;
  }
  ADD_FAILURE() << "no P2 in " << calib;
  return Eigen::Matrix3d::Identity();
}

std::string Frame(int i) {
  char b[16];
  std::snprintf(b, sizeof(b), "%06d.png", i);
  return b;
}

// [1, 3, H, W] float in [0, 1] from an RGB PNG written by synth.
torch::Tensor ReadImageTensor(const fs::path& path) {
  cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR), rgb;
  EXPECT_FALSE(bgr.empty()) << path;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8)
      .permute({2, 0, 1})
      .to(torch::kFloat32)
      .div(255.0)
      .unsqueeze(0)
      .contiguous();
}

// [1, 1, H, W] metres from a depth PNG.
torch::Tensor ReadDepthTensor(const fs::path& path) {
  cv::Mat d = cv::imread(path.string(), cv::IMREAD_UNCHANGED), f;
  EXPECT_EQ(d.type(), CV_16U) << path;
  d.convertTo(f, CV_32F, 1.0 / 256.0);
  return torch::from_blob(f.data, {1, 1, f.rows, f.cols}, torch::kFloat32).clone();
}

torch::Tensor ToTensor(const Eigen::Matrix4d& T) {
  auto t = torch::empty({1, 4, 4}, torch::kFloat64);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) t[0][r][c] = T(r, c);
  return t.to(torch::kFloat32);
}

torch::Tensor ToTensor(const Eigen::Matrix3d& K) {
  auto t = torch::empty({1, 3, 3}, torch::kFloat64);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) t[0][r][c] = K(r, c);
  return t.to(torch::kFloat32);
}

struct ReprojectionStats {
  double mean_l1 = 0;
  double valid_fraction = 0;
  torch::Tensor valid;
};

// Warps src into the target view with the target's depth and T_src_tgt; returns the mean L1 over
// pixels that are in bounds, in front, have depth, and are not occluded in the source (the source
// depth sampled at the projection agrees with the projected depth within 2 %).
ReprojectionStats Reproject(const torch::Tensor& tgt, const torch::Tensor& src, const torch::Tensor& depth_tgt,
                            const torch::Tensor& depth_src, const torch::Tensor& T_src_tgt, const torch::Tensor& K,
                            const torch::Tensor& fixed_valid = {}) {
  ReprojectionStats stats;
  const auto warp = geometry::InverseWarp(src, depth_tgt, T_src_tgt, K);
  torch::Tensor valid;
  if (fixed_valid.defined()) {
    valid = fixed_valid & (warp.mask > 0.5);
  } else {
    const auto points_src = geometry::TransformPoints(T_src_tgt, geometry::Backproject(depth_tgt, geometry::InvertK(K)));
    const auto proj = geometry::Project(points_src, K);
    const auto sampled_depth = geometry::SampleBilinear(depth_src, proj.pixels);
    const auto agree = (sampled_depth - proj.depth).abs() < 0.02 * proj.depth;
    valid = (warp.mask > 0.5) & (depth_tgt > 0) & (sampled_depth > 0) & agree;
  }
  const auto l1 = (warp.warped - tgt).abs().mean(1, /*keepdim=*/true);
  const double n = valid.sum().item<double>();
  stats.valid = valid;
  stats.valid_fraction = n / static_cast<double>(valid.numel());
  stats.mean_l1 = n > 0 ? (l1 * valid).sum().item<double>() / n : 1.0;
  return stats;
}

Eigen::Matrix4d Inverse(const Eigen::Matrix4d& T) {
  Eigen::Matrix4d inv = Eigen::Matrix4d::Identity();
  inv.topLeftCorner<3, 3>() = T.topLeftCorner<3, 3>().transpose();
  inv.topRightCorner<3, 1>() = -inv.topLeftCorner<3, 3>() * T.topRightCorner<3, 1>();
  return inv;
}

class SynthTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

TEST_F(SynthTest, ExactDepthReprojectsNextFrameOntoItself) {
  TempDir dir("rdvo-synth");
  SynthOptions options;
  options.frames = 24;
  options.turns = true;
  options.seed = 3;
  SynthesiseScene(options, dir.path().string());
  const fs::path seq = dir / "sequences/00";
  const auto poses = ReadKittiPoses(dir / "poses/00.txt");
  ASSERT_EQ(poses.size(), 24u);
  const torch::Tensor K = ToTensor(ReadP2(seq / "calib.txt"));
  for (int t : {0, 7, 15, 22}) {
    const int s = t + 1;
    const auto tgt = ReadImageTensor(seq / "image_2" / Frame(t));
    const auto src = ReadImageTensor(seq / "image_2" / Frame(s));
    const auto depth_tgt = ReadDepthTensor(seq / "depth" / Frame(t));
    const auto depth_src = ReadDepthTensor(seq / "depth" / Frame(s));
    const Eigen::Matrix4d T_src_tgt = Inverse(poses[s]) * poses[t];
    ASSERT_GT((T_src_tgt.topRightCorner<3, 1>()).norm(), 0.5) << "the camera should move ~1 m per frame";
    const auto exact = Reproject(tgt, src, depth_tgt, depth_src, ToTensor(T_src_tgt), K);
    EXPECT_GT(exact.valid_fraction, 0.5) << "frame " << t;
    EXPECT_LT(exact.mean_l1, 0.02) << "frame " << t;
    // A perturbed relative pose (20 cm sideways, 1 degree of yaw) reprojects clearly worse.
    Eigen::Matrix4d perturb = Eigen::Matrix4d::Identity();
    perturb.topLeftCorner<3, 3>() = Eigen::AngleAxisd(M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
    perturb(0, 3) = 0.2;
    const auto wrong = Reproject(tgt, src, depth_tgt, depth_src, ToTensor(Eigen::Matrix4d(perturb * T_src_tgt)), K, exact.valid);
    EXPECT_GT(wrong.mean_l1, 3 * exact.mean_l1 + 0.01) << "frame " << t;
    // So does a depth scaled by 1.3 (the depth is metric, consistent with the poses).
    const auto scaled = Reproject(tgt, src, depth_tgt * 1.3, depth_src, ToTensor(T_src_tgt), K, exact.valid);
    EXPECT_GT(scaled.mean_l1, 2 * exact.mean_l1 + 0.005) << "frame " << t;
    std::printf("frame %d -> %d: mean L1 exact %.4f (valid %.2f), perturbed pose %.4f, depth x1.3 %.4f\n", t, s,
                exact.mean_l1, exact.valid_fraction, wrong.mean_l1, scaled.mean_l1);
  }
}

TEST_F(SynthTest, FilesMatchTheRenderAndTheLayout) {
  TempDir dir("rdvo-synth");
  SynthOptions options;
  options.frames = 5;
  options.height = 64;
  options.width = 160;
  options.seed = 11;
  SynthesiseScene(options, dir.path().string());
  const SynthScene scene(options, 11);
  const fs::path seq = dir / "sequences/00";
  for (int i = 0; i < 5; ++i) {
    cv::Mat rgb, depth;
    scene.Render(i, &rgb, &depth);
    cv::Mat png = cv::imread((seq / "image_2" / Frame(i)).string(), cv::IMREAD_COLOR), png_rgb;
    cv::cvtColor(png, png_rgb, cv::COLOR_BGR2RGB);
    ASSERT_EQ(png_rgb.size(), cv::Size(160, 64));
    EXPECT_EQ(cv::norm(png_rgb, rgb, cv::NORM_INF), 0.0) << "frame " << i;
    cv::Mat dpng = cv::imread((seq / "depth" / Frame(i)).string(), cv::IMREAD_UNCHANGED), dm;
    ASSERT_EQ(dpng.type(), CV_16U);
    dpng.convertTo(dm, CV_32F, 1.0 / 256.0);
    EXPECT_LE(cv::norm(dm, depth, cv::NORM_INF), 0.5 / 256.0 + 1e-6) << "frame " << i;
    // Sky (no hit) and depth 0 coincide; the bottom row sees the ground at a few metres.
    const float bottom = depth.at<float>(63, 80);
    EXPECT_GT(bottom, 1.0f);
    EXPECT_LT(bottom, 10.0f);
  }
  // Last-row centre pixel hits the ground plane 1.65 m below the camera (pitch < 1 deg): Z = h fy / (v - cy).
  cv::Mat d0;
  scene.Render(0, nullptr, &d0);
  const double fy = scene.K()(1, 1), cy = scene.K()(1, 2);
  EXPECT_NEAR(d0.at<float>(63, 80), 1.65 * fy / (63 - cy), 0.15 * 1.65 * fy / (63 - cy));
  // calib.txt: P2 = [K | 0] with fx = 0.58 W; times.txt: i / fps; poses: frame 0 identity.
  const Eigen::Matrix3d K = ReadP2(seq / "calib.txt");
  EXPECT_NEAR(K(0, 0), 0.58 * 160, 1e-9);
  EXPECT_NEAR(K(1, 1), 1.92 * 64, 1e-9);
  EXPECT_NEAR(K(0, 2), 79.5, 1e-9);
  std::ifstream times(seq / "times.txt");
  double t;
  int n = 0;
  while (times >> t) {
    EXPECT_NEAR(t, n * 0.1, 1e-9);
    ++n;
  }
  EXPECT_EQ(n, 5);
  const auto poses = ReadKittiPoses(dir / "poses/00.txt");
  ASSERT_EQ(poses.size(), 5u);
  EXPECT_TRUE(poses[0].isApprox(Eigen::Matrix4d::Identity(), 1e-12));
  for (const auto& T : poses) {
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-9);
  }
  EXPECT_TRUE(fs::exists(dir / "synth.json"));
}

TEST_F(SynthTest, SpeedAndStops) {
  SynthOptions options;
  options.frames = 100;
  options.stops = true;
  options.height = 16;
  options.width = 32;
  const SynthScene scene(options, 5);
  std::vector<double> steps;
  for (int i = 1; i < scene.num_frames(); ++i)
    steps.push_back((scene.T_world_cam()[i].topRightCorner<3, 1>() - scene.T_world_cam()[i - 1].topRightCorner<3, 1>()).norm());
  int below_baseline = 0, standing = 0;
  double max_step = 0;
  for (double s : steps) {
    below_baseline += s < 0.3;
    standing += s == 0.0;
    max_step = std::max(max_step, s);
  }
  // 1 s standing at 10 Hz -> ~10 identical poses; 1.5 s ramps on each side add slow steps.
  EXPECT_GE(standing, 9);
  EXPECT_LE(standing, 11);
  EXPECT_GE(below_baseline, 15);
  EXPECT_LE(below_baseline, 30);
  // Driving at 10 m/s and 10 Hz: 1 m per frame (the path is ~straight without --turns).
  EXPECT_NEAR(max_step, 1.0, 0.01);
  EXPECT_NEAR(steps.front(), 1.0, 0.01);
  EXPECT_NEAR(steps.back(), 1.0, 0.01);
  // The stop is centred in the sequence: frame 50 stands still.
  EXPECT_EQ(steps[49], 0.0);

  // The 0.3 m keyframe rule (first frame kept; keep j when >= 0.3 m from the last kept) drops frames.
  int kept = 1;
  Eigen::Vector3d last = scene.T_world_cam()[0].topRightCorner<3, 1>();
  for (int i = 1; i < scene.num_frames(); ++i) {
    const Eigen::Vector3d c = scene.T_world_cam()[i].topRightCorner<3, 1>();
    if ((c - last).norm() >= 0.3) {
      ++kept;
      last = c;
    }
  }
  EXPECT_LT(kept, 100 - 12);
  EXPECT_GT(kept, 100 - 30);
  // preprocess's keyframe selection agrees.
  std::vector<Eigen::Vector3d> centres;
  for (const auto& T : scene.T_world_cam()) centres.push_back(T.topRightCorner<3, 1>());
  EXPECT_EQ(static_cast<int>(SelectKeyframesByBaseline(centres, 0.3).size()), kept);

  // Without stops every step is 1 m.
  options.stops = false;
  const SynthScene moving(options, 5);
  for (int i = 1; i < moving.num_frames(); ++i)
    EXPECT_NEAR((moving.T_world_cam()[i].topRightCorner<3, 1>() - moving.T_world_cam()[i - 1].topRightCorner<3, 1>()).norm(), 1.0, 0.01);
}

TEST_F(SynthTest, TurnsChangeTheHeading) {
  SynthOptions options;
  options.frames = 100;
  options.height = 16;
  options.width = 32;
  options.turns = false;
  const SynthScene straight(options, 2);
  options.turns = true;
  const SynthScene turning(options, 2);
  auto max_yaw = [](const SynthScene& s) {
    double m = 0;
    for (const auto& T : s.T_world_cam()) {
      const Eigen::Vector3d forward = T.block<3, 1>(0, 2);
      m = std::max(m, std::abs(std::atan2(forward.x(), forward.z())));
    }
    return m;
  };
  EXPECT_LT(max_yaw(straight), 0.05);                 // only the < 1 deg wobble
  EXPECT_GT(max_yaw(turning), 30.0 * M_PI / 180.0);   // at least one 40..90 deg turn in 100 m
}

TEST_F(SynthTest, DeterministicPerSeed) {
  TempDir a("rdvo-synth"), b("rdvo-synth"), c("rdvo-synth");
  SynthOptions options;
  options.frames = 4;
  options.height = 32;
  options.width = 96;
  options.sequences = 2;
  options.stops = true;
  options.turns = true;
  SynthesiseScene(options, a.path().string());
  options.jobs = 3;  // the thread count must not change a byte
  SynthesiseScene(options, b.path().string());
  options.jobs = 1;
  options.seed = 1;
  SynthesiseScene(options, c.path().string());
  auto bytes = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  int files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(a.path())) {
    if (!entry.is_regular_file()) continue;
    const fs::path rel = fs::relative(entry.path(), a.path());
    EXPECT_EQ(bytes(entry.path()), bytes(b / rel.string())) << rel;
    ++files;
  }
  // 2 sequences x (4 images + 4 depths + calib + times) + 2 pose files + synth.json.
  EXPECT_EQ(files, 2 * 10 + 2 + 1);
  // Sequence 01 of seed 0 is sequence 00 of seed 1; sequence 00 differs between seeds.
  EXPECT_EQ(bytes(a / "sequences/01/image_2/000002.png"), bytes(c / "sequences/00/image_2/000002.png"));
  EXPECT_NE(bytes(a / "sequences/00/image_2/000002.png"), bytes(c / "sequences/00/image_2/000002.png"));
  EXPECT_NE(bytes(a / "sequences/00/image_2/000002.png"), bytes(a / "sequences/01/image_2/000002.png"));
  // No temporary files left behind.
  for (const auto& entry : fs::recursive_directory_iterator(a.path()))
    EXPECT_EQ(entry.path().string().find(".tmp"), std::string::npos) << entry.path();
}

// Speed variety: each seed cruises at its own speed inside speed * [1 - spread, 1 + spread], and within
// a sequence the per-frame distance varies by about +-jitter; without either option the paths are the
// ones rendered before the options existed (the same generator draws).
TEST_F(SynthTest, SpeedSpreadAndJitter) {
  SynthOptions o;
  o.frames = 200;
  o.height = 16;
  o.width = 48;
  auto steps = [](const SynthScene& s) {
    std::vector<double> d;
    for (int i = 1; i < s.num_frames(); ++i)
      d.push_back((s.T_world_cam()[i].topRightCorner<3, 1>() - s.T_world_cam()[i - 1].topRightCorner<3, 1>()).norm());
    return d;
  };
  auto mean = [](const std::vector<double>& v) {
    double m = 0;
    for (double x : v) m += x;
    return m / v.size();
  };
  const SynthScene plain(o, 5);
  // 10 m/s at 10 Hz: 1 m of arc length per frame (the camera's few-cm bob makes the chord differ by < 1e-3).
  for (double d : steps(plain)) EXPECT_NEAR(d, 1.0, 1e-3);
  o.speed_spread = 0.5;
  std::vector<double> means;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    const auto d = steps(SynthScene(o, seed));
    means.push_back(mean(d));
    EXPECT_GE(means.back(), 0.5 - 1e-9);
    EXPECT_LE(means.back(), 1.5 + 1e-9);
    for (double x : d) EXPECT_NEAR(x, means.back(), 2e-3) << "no jitter: constant within a sequence";
  }
  const double lo = *std::min_element(means.begin(), means.end());
  const double hi = *std::max_element(means.begin(), means.end());
  EXPECT_GT(hi - lo, 0.4) << "12 seeds should cover much of [0.5, 1.5]";
  o.speed_spread = 0;
  o.speed_jitter = 0.3;
  const auto d = steps(SynthScene(o, 5));
  const double dmin = *std::min_element(d.begin(), d.end()), dmax = *std::max_element(d.begin(), d.end());
  EXPECT_GT(dmax - dmin, 0.2);
  EXPECT_GE(dmin, 0.7 - 2e-3);
  EXPECT_LE(dmax, 1.3 + 2e-3);
  // The path (turns, scene) is the same: only the arc-length sampling changed.
  EXPECT_EQ(SynthScene(o, 5).boxes().size(), plain.boxes().size());
  o.speed_jitter = 1.0;
  EXPECT_THROW(o.Check(), std::invalid_argument);
}

TEST_F(SynthTest, TextureHasDetail) {
  // Photometric losses need gradients: the mean absolute horizontal gradient on the ground and
  // façades is well above the 8-bit quantisation step.
  SynthOptions options;
  options.frames = 1;
  const SynthScene scene(options, 0);
  cv::Mat rgb, depth, grey, gx;
  scene.Render(0, &rgb, &depth);
  cv::cvtColor(rgb, grey, cv::COLOR_RGB2GRAY);
  cv::Sobel(grey, gx, CV_32F, 1, 0, 3);
  const double mean_grad = cv::mean(cv::abs(gx), depth > 0)[0] / 8.0;  // per-pixel difference
  std::printf("mean |dI/du| %.2f grey levels\n", mean_grad);
  EXPECT_GT(mean_grad, 2.0);
  EXPECT_GT(cv::countNonZero(depth > 0), 0.6 * depth.total());
}

TEST_F(SynthTest, OptionsAreChecked) {
  SynthOptions options;
  options.frames = 0;
  EXPECT_THROW(options.Check(), std::invalid_argument);
  options = SynthOptions();
  options.speed = -1;
  EXPECT_THROW(options.Check(), std::invalid_argument);
  options = SynthOptions();
  options.png_compression = 12;
  EXPECT_THROW(SynthesiseScene(options, "/nonexistent"), std::invalid_argument);
  options = SynthOptions();
  options.frames = 1;
  EXPECT_THROW(SynthesiseScene(options, "/proc/rdvo-cannot-write-here"), std::runtime_error);
}

TEST_F(SynthTest, CommandLine) {
  const std::string bin = rdvo::testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(fs::exists(bin), "the rdvo binary at '" + bin + "' (set RDVO_BIN)");
  TempDir dir("rdvo-synth");
  const auto ok = rdvo::testing::RunCommand(bin + " synth --out " + (dir / "out").string() +
                                            " --frames 3 --height 24 --width 64 --num-sequences 2 --stops --turns --seed 9");
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_TRUE(fs::exists(dir / "out/sequences/01/image_2/000002.png"));
  EXPECT_TRUE(fs::exists(dir / "out/sequences/01/depth/000002.png"));
  EXPECT_EQ(ReadKittiPoses(dir / "out/poses/01.txt").size(), 3u);
  const cv::Mat img = cv::imread((dir / "out/sequences/00/image_2/000000.png").string());
  EXPECT_EQ(img.cols, 64);
  EXPECT_EQ(img.rows, 24);
  // Same seed through the library gives the same pixels.
  SynthOptions options;
  options.frames = 3;
  options.height = 24;
  options.width = 64;
  options.stops = true;
  options.turns = true;
  cv::Mat rgb, bgr;
  SynthScene(options, 9).Render(0, &rgb, nullptr);
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  EXPECT_EQ(cv::norm(img, bgr, cv::NORM_INF), 0.0);
  // Bad input: one clear message, non-zero exit.
  const auto bad = rdvo::testing::RunCommand(bin + " synth --out " + (dir / "bad").string() + " --frames 0");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("frames must be >= 1"), std::string::npos) << bad.output;
  const auto missing = rdvo::testing::RunCommand(bin + " synth");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.output.find("--out"), std::string::npos) << missing.output;
}

}  // namespace
}  // namespace rdvo::preprocess
