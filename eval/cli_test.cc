// End-to-end tests of `rdvo infer`, `rdvo eval-depth` (folders and --split eigen) and `rdvo eval-odom`
// through the built binary: JSON/file outputs equal the libraries' results on the same inputs, and bad
// inputs (mismatched lengths, missing files, NaNs, empty inputs) exit non-zero with one message naming
// the file.
#include <gtest/gtest.h>

#include <Eigen/LU>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "eval/depth_metrics.h"
#include "eval/eigen_split.h"
#include "eval/infer.h"
#include "eval/npy.h"
#include "eval/odom_metrics.h"
#include "geometry/pose_io.h"
#include "model/checkpoint.h"
#include "preprocess/synth.h"
#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::CommandResult;
using rdvo::testing::RdvoBin;
using rdvo::testing::RunCommand;
using rdvo::testing::TempDir;

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

// `rdvo ARGS` with stdout to `out`, parsed.
nlohmann::json RunJson(const std::string& args, const fs::path& out) {
  return rdvo::testing::RunJsonCommand(RdvoBin() + " " + args, out);
}

// A failing run: exit != 0 and exactly one non-empty output line, "rdvo CMD: ..." containing every needle.
void ExpectCliError(const std::string& args, const std::vector<std::string>& needles) {
  const CommandResult r = RunCommand(RdvoBin() + " " + args);
  EXPECT_NE(r.exit_code, 0) << args << "\n" << r.output;
  std::istringstream ss(r.output);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(ss, line))
    if (!line.empty()) lines.push_back(line);
  ASSERT_EQ(lines.size(), 1u) << args << "\n" << r.output;
  EXPECT_EQ(lines[0].rfind("rdvo ", 0), 0u) << lines[0];
  for (const auto& n : needles) EXPECT_NE(lines[0].find(n), std::string::npos) << "'" << n << "' not in: " << lines[0];
}

// The numbers of the line after the line starting with `header` (the report's value line), or of the line
// itself from the first digit on when `same_line`.
std::vector<double> NumbersAfter(const std::string& text, const std::string& header, bool same_line = false) {
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(header, 0) != 0) continue;
    if (!same_line && !std::getline(in, line)) break;
    if (same_line) line = line.substr(header.size());
    std::istringstream nums(line);
    std::vector<double> v;
    for (double x; nums >> x;) v.push_back(x);
    return v;
  }
  ADD_FAILURE() << "no line starting with '" << header << "' in:\n" << text;
  return {};
}

void ExpectSameMetrics(const nlohmann::json& j, const DepthMetrics& m, const std::string& what) {
  const auto names = DepthMetrics::Names();
  const auto values = m.Values();
  for (size_t k = 0; k < names.size(); ++k)
    EXPECT_NEAR(j.at(names[k]).get<double>(), values[k], 1e-12 * (1 + std::abs(values[k]))) << what << " " << names[k];
}

class EvalCli : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    shared_ = rdvo::testing::SharedData();
  }
  // An untrained tiny checkpoint (random weights, fixed seed).
  fs::path MakeCheckpoint() {
    const fs::path dir = tmp_ / "ckpt";
    if (fs::exists(dir / "model.pt")) return dir;
    torch::manual_seed(7);
    const auto cfg = model::ModelConfig::Preset("tiny");
    model::SaveModel(dir.string(), cfg, model::DepthNet(cfg), model::PoseNet(cfg));
    return dir;
  }
  // The video tests' scene: 12 frames at 208x64 (seed 5).
  static preprocess::SynthScene ClipScene() {
    preprocess::SynthOptions so;
    so.frames = 12;
    so.height = 64;
    so.width = 208;
    return preprocess::SynthScene(so, 5);
  }
  fs::path Drive0023() const { return shared_ / "kitti_raw_tiny" / "2011_09_26" / "2011_09_26_drive_0023_sync"; }
  fs::path shared_;
  TempDir tmp_{"evalcli"};
};

// ---------------------------------------------------------------------------------------------- infer
TEST_F(EvalCli, InferMatchesTheStreamingLibrary) {
  RDVO_REQUIRE_PREREQUISITE(!shared_.empty(), "../shared/data (real KITTI samples)");
  const fs::path ckpt = MakeCheckpoint(), out = tmp_ / "pred";
  const fs::path images = Drive0023() / "image_02" / "data";
  const CommandResult r = RunCommand(RdvoBin() + " infer --threads 1 --npy --checkpoint " + Q(ckpt) + " --input " +
                                     Q(images) + " --out " + Q(out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("7 frames"), std::string::npos) << r.output;

  model::LoadedModel m = model::LoadModel(ckpt.string());
  StreamingInference stream(m.depth, m.pose, m.config);
  const auto kitti = geometry::ReadPoseFile((out / "poses_kitti.txt").string());
  const auto tum = geometry::ReadPoseFile((out / "poses_tum.txt").string());
  ASSERT_EQ(kitti.size(), 7u);
  ASSERT_EQ(tum.size(), 7u);
  for (int f = 0; f < 7; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "%010d", f);
    cv::Mat rgb;
    cv::cvtColor(cv::imread((images / (std::string(name) + ".png")).string()), rgb, cv::COLOR_BGR2RGB);
    const auto res = stream.Step(FrameToTensor(rgb, m.config.height, m.config.width));
    const torch::Tensor depth = 1.0 / res.inv_depth.reshape({m.config.height, m.config.width}).to(torch::kFloat64);
    const cv::Mat png = ReadDepthFile((out / "depth" / (std::string(name) + ".png")).string());
    const cv::Mat npy = ReadDepthFile((out / "npy" / (std::string(name) + ".npy")).string());
    ASSERT_EQ(png.size(), cv::Size(m.config.width, m.config.height));
    double max_png = 0, max_npy = 0;
    for (int y = 0; y < png.rows; ++y)
      for (int x = 0; x < png.cols; ++x) {
        const double d = depth[y][x].item<double>();
        if (d < 255) max_png = std::max(max_png, std::abs(png.at<float>(y, x) - d));
        max_npy = std::max(max_npy, std::abs(npy.at<float>(y, x) - d) / d);
      }
    EXPECT_LE(max_png, 0.5 / 256 + 1e-6) << name;
    EXPECT_LT(max_npy, 1e-6) << name;
    EXPECT_LT((kitti.T_world_cam[f] - res.T_world_cam).cwiseAbs().maxCoeff(), 1e-6) << name;
    EXPECT_LT((tum.T_world_cam[f] - res.T_world_cam).cwiseAbs().maxCoeff(), 1e-6) << name;
  }
  // TUM timestamps come from image_02/timestamps.txt (seconds of the day; frames 0.1 s apart).
  EXPECT_NEAR(tum.timestamps[1] - tum.timestamps[0], 0.1, 0.01);
  std::ifstream in(out / "infer.json");
  nlohmann::json info;
  in >> info;
  EXPECT_EQ(info["frames"], 7);
  EXPECT_EQ(info["timestamps_from_source"], true);
}

// --precision bf16: the CLI's depth and poses are the library's with the nets in bf16 (the same computation in
// another process: equal up to the NPY encoding), and infer.json states the precision and the ISA.
TEST_F(EvalCli, InferInBf16IsTheLibrarysBf16) {
  RDVO_REQUIRE_PREREQUISITE(!shared_.empty(), "../shared/data (real KITTI samples)");
  const fs::path ckpt = MakeCheckpoint(), out = tmp_ / "pred_bf16";
  const fs::path images = Drive0023() / "image_02" / "data";
  const CommandResult r = RunCommand(RdvoBin() + " infer --threads 1 --npy --precision bf16 --max-frames 3 --checkpoint " +
                                     Q(ckpt) + " --input " + Q(images) + " --out " + Q(out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  model::LoadedModel m = model::LoadModel(ckpt.string());
  model::SetPrecision(m.depth, m.pose, model::Precision::kBf16);
  StreamingInference bf16(m.depth, m.pose, m.config);
  model::LoadedModel m32 = model::LoadModel(ckpt.string());
  StreamingInference fp32(m32.depth, m32.pose, m32.config);
  const auto kitti = geometry::ReadPoseFile((out / "poses_kitti.txt").string());
  ASSERT_EQ(kitti.size(), 3u);
  double gap_fp32 = 0;
  for (int f = 0; f < 3; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "%010d", f);
    cv::Mat rgb;
    cv::cvtColor(cv::imread((images / (std::string(name) + ".png")).string()), rgb, cv::COLOR_BGR2RGB);
    const torch::Tensor frame = FrameToTensor(rgb, m.config.height, m.config.width);
    const auto res = bf16.Step(frame);
    const auto res32 = fp32.Step(frame);
    const torch::Tensor depth = 1.0 / res.inv_depth.reshape({m.config.height, m.config.width}).to(torch::kFloat64);
    const torch::Tensor depth32 = 1.0 / res32.inv_depth.reshape({m.config.height, m.config.width}).to(torch::kFloat64);
    gap_fp32 = std::max(gap_fp32, ((depth - depth32).abs() / depth32).max().item<double>());
    const cv::Mat npy = ReadDepthFile((out / "npy" / (std::string(name) + ".npy")).string());
    double max_npy = 0;
    for (int y = 0; y < npy.rows; ++y)
      for (int x = 0; x < npy.cols; ++x) {
        const double d = depth[y][x].item<double>();
        max_npy = std::max(max_npy, std::abs(npy.at<float>(y, x) - d) / d);
      }
    EXPECT_LT(max_npy, 1e-6) << name;
    EXPECT_LT((kitti.T_world_cam[f] - res.T_world_cam).cwiseAbs().maxCoeff(), 1e-6) << name;
  }
  EXPECT_GT(gap_fp32, 1e-4) << "bf16 gave fp32's depth";
  std::ifstream in(out / "infer.json");
  nlohmann::json info;
  in >> info;
  EXPECT_EQ(info.value("precision", ""), "bf16");
  EXPECT_EQ(info.value("bf16_isa", ""), model::ToString(model::DetectBf16Isa()));
}

TEST_F(EvalCli, InferRejectsBadInputs) {
  const fs::path ckpt = MakeCheckpoint();
  ExpectCliError("infer --checkpoint " + Q(ckpt) + " --input " + Q(tmp_ / "nope") + " --out " + Q(tmp_ / "o"),
                 {(tmp_ / "nope").string(), "does not exist"});
  fs::create_directories(tmp_ / "empty");
  ExpectCliError("infer --checkpoint " + Q(ckpt) + " --input " + Q(tmp_ / "empty") + " --out " + Q(tmp_ / "o"),
                 {(tmp_ / "empty").string(), "no .png/.jpg images"});
  fs::create_directories(tmp_ / "bad");
  std::ofstream(tmp_ / "bad" / "000.png") << "not a png";
  ExpectCliError("infer --checkpoint " + Q(ckpt) + " --input " + Q(tmp_ / "bad") + " --out " + Q(tmp_ / "o"),
                 {(tmp_ / "bad" / "000.png").string(), "cannot decode"});
  ExpectCliError("infer --checkpoint " + Q(tmp_ / "nockpt") + " --input " + Q(tmp_ / "bad") + " --out " + Q(tmp_ / "o"),
                 {(tmp_ / "nockpt").string()});
  ExpectCliError("infer --checkpoint " + Q(ckpt) + " --input " + Q(tmp_ / "bad"), {"--out is required"});
  ExpectCliError("infer --precision fp16 --checkpoint " + Q(ckpt) + " --input " + Q(tmp_ / "bad") + " --out " +
                     Q(tmp_ / "o"),
                 {"unknown precision 'fp16' (expected fp32 or bf16)"});
}

// The scene's frames as an MJPG .avi at `fps` (and, with `originals`, each frame as originals/%06d.png);
// false when this OpenCV has no such writer.
bool WriteClip(const preprocess::SynthScene& scene, const fs::path& video, double fps, const fs::path& originals = {}) {
  cv::VideoWriter writer;
  for (int f = 0; f < scene.num_frames(); ++f) {
    cv::Mat rgb, bgr;
    scene.Render(f, &rgb, nullptr);
    if (f == 0 && !writer.open(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, rgb.size()))
      return false;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    writer.write(bgr);
    if (!originals.empty()) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", f);
      cv::imwrite((originals / name).string(), bgr);
    }
  }
  return true;
}

// Video input: 12 rendered frames written as MJPG in .avi with cv::VideoWriter. `rdvo infer` on the video
// gives 12 frames whose outputs are identical to `rdvo infer` on the same frames decoded into a folder
// (frame k named k), timestamps k / fps; against the lossless originals the depth agrees within the codec's
// error, and each frame's output is closer to its own original than to the neighbouring frames'.
TEST_F(EvalCli, InferOnAVideoFileEqualsInferOnItsFrames) {
  const fs::path ckpt = MakeCheckpoint();
  const preprocess::SynthScene scene = ClipScene();
  const fs::path video = tmp_ / "clip.avi", decoded = tmp_ / "decoded", originals = tmp_ / "originals";
  fs::create_directories(decoded);
  fs::create_directories(originals);
  ASSERT_TRUE(WriteClip(scene, video, 10.0, originals)) << "no MJPG .avi writer in this OpenCV";
  {
    cv::VideoCapture cap(video.string());
    ASSERT_TRUE(cap.isOpened());
    int f = 0;
    for (cv::Mat bgr; cap.read(bgr); ++f) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", f);
      cv::imwrite((decoded / name).string(), bgr);
    }
    ASSERT_EQ(f, 12);
  }
  auto infer = [&](const fs::path& input, const fs::path& out) {
    const CommandResult r = RunCommand(RdvoBin() + " infer --threads 1 --npy --checkpoint " + Q(ckpt) + " --input " +
                                       Q(input) + " --out " + Q(out));
    EXPECT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("12 frames"), std::string::npos) << r.output;
  };
  infer(video, tmp_ / "from_video");
  infer(decoded, tmp_ / "from_folder");
  infer(originals, tmp_ / "from_originals");

  const auto kitti_video = geometry::ReadPoseFile((tmp_ / "from_video" / "poses_kitti.txt").string());
  const auto kitti_folder = geometry::ReadPoseFile((tmp_ / "from_folder" / "poses_kitti.txt").string());
  ASSERT_EQ(kitti_video.size(), 12u);
  ASSERT_EQ(kitti_folder.size(), 12u);
  const auto tum = geometry::ReadPoseFile((tmp_ / "from_video" / "poses_tum.txt").string());
  ASSERT_EQ(tum.size(), 12u);
  std::vector<cv::Mat> video_depth, original_depth;
  for (int f = 0; f < 12; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d", f);
    const cv::Mat a = ReadDepthFile((tmp_ / "from_video" / "npy" / (std::string(name) + ".npy")).string());
    const cv::Mat b = ReadDepthFile((tmp_ / "from_folder" / "npy" / (std::string(name) + ".npy")).string());
    ASSERT_EQ(a.size(), cv::Size(104, 32)) << name;
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << name;  // the very same pixels went in
    EXPECT_TRUE(fs::exists(tmp_ / "from_video" / "depth" / (std::string(name) + ".png"))) << name;
    EXPECT_EQ((kitti_video.T_world_cam[f] - kitti_folder.T_world_cam[f]).cwiseAbs().maxCoeff(), 0.0) << name;
    EXPECT_NEAR(tum.timestamps[f], 0.1 * f, 1e-6) << name;  // frame k is shown at k / fps
    video_depth.push_back(a);
    original_depth.push_back(
        ReadDepthFile((tmp_ / "from_originals" / "npy" / (std::string(name) + ".npy")).string()));
  }
  std::ifstream in(tmp_ / "from_video" / "infer.json");
  nlohmann::json info;
  in >> info;
  EXPECT_EQ(info["frames"], 12);
  // Against the originals: a small relative error, and frame k matches original k best.
  auto mean_rel = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat d;
    cv::absdiff(a, b, d);
    return cv::mean(d / b)[0];
  };
  for (int f = 0; f < 12; ++f) {
    const double own = mean_rel(video_depth[f], original_depth[f]);
    EXPECT_LT(own, 0.02) << f;
    for (int g : {f - 1, f + 1})
      if (g >= 0 && g < 12) {
        EXPECT_LT(own, mean_rel(video_depth[f], original_depth[g])) << f << " vs " << g;
      }
  }
}

// The user's own video (issue 18): 30 fps, no calibration. `rdvo infer` keeps every 3rd frame (about
// KITTI's 10 fps: the same frames, decoded identically, as --every 3 on a 10 fps copy of the clip), assumes
// KITTI's field of view with a warning, and states both in infer.json; --fov sets K from the given field
// of view. --camera-height writes metric depth = the network's depth x the scale in scale.txt, and the
// trajectory's steps scaled by the same per-frame factors.
TEST_F(EvalCli, InferOnAHighFrameRateVideoWithoutCalibration) {
  const fs::path ckpt = MakeCheckpoint();
  const preprocess::SynthScene scene = ClipScene();
  const fs::path fast = tmp_ / "fast.avi", slow = tmp_ / "slow.avi";
  for (const auto& [path, fps] : {std::pair<fs::path, double>{fast, 30.0}, {slow, 10.0}})
    ASSERT_TRUE(WriteClip(scene, path, fps)) << "no MJPG .avi writer in this OpenCV";
  auto infer = [&](const fs::path& input, const fs::path& out, const std::string& extra) {
    const CommandResult r = RunCommand(RdvoBin() + " infer --threads 1 --npy --checkpoint " + Q(ckpt) + " --input " +
                                       Q(input) + " --out " + Q(out) + " " + extra);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return r.output;
  };
  auto info_of = [](const fs::path& out) {
    std::ifstream in(out / "infer.json");
    nlohmann::json j;
    in >> j;
    return j;
  };
  const std::string log = infer(fast, tmp_ / "auto", "");
  EXPECT_NE(log.find("runs at 30 fps; keeping every 3-th frame"), std::string::npos) << log;
  EXPECT_NE(log.find("no --calib: assuming a horizontal field of view of 81.4 degrees"), std::string::npos) << log;
  EXPECT_NE(log.find("4 frames"), std::string::npos) << log;
  infer(slow, tmp_ / "every3", "--every 3");
  const nlohmann::json a = info_of(tmp_ / "auto"), b = info_of(tmp_ / "every3");
  EXPECT_EQ(a["frame_rate"]["every"], 3);
  EXPECT_EQ(a["frame_rate"]["rule"], "auto: round(fps / 10)");
  EXPECT_DOUBLE_EQ(a["frame_rate"]["source_fps"].get<double>(), 30.0);
  EXPECT_EQ(a["frame_rate"]["source_frames_read"], 12);
  EXPECT_EQ(a["frame_rate"]["frames_kept"], 4);
  EXPECT_EQ(b["frame_rate"]["rule"], "--every");
  EXPECT_EQ(a["camera"]["K_from"], "default_fov");
  EXPECT_EQ(a["camera"]["assumed"], true);
  // K at the network resolution (104 x 32) of an 81.4 degree camera at 208 x 64: fx = fy = 104 / tan(40.7 deg) / 2.
  const double f_src = 104.0 / std::tan(40.7 * M_PI / 180.0);
  ASSERT_EQ(a["K"].size(), 4u);
  EXPECT_NEAR(a["K"][0].get<double>(), f_src * 0.5, 1e-6);
  EXPECT_NEAR(a["K"][1].get<double>(), f_src * 0.5, 1e-6);
  // Kept frames 0, 3, 6, 9 keep their source numbers; the same pixels as --every 3 on the 10 fps clip.
  for (int f : {0, 3, 6, 9}) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d", f);
    const cv::Mat x = ReadDepthFile((tmp_ / "auto" / "npy" / (std::string(name) + ".npy")).string());
    const cv::Mat y = ReadDepthFile((tmp_ / "every3" / "npy" / (std::string(name) + ".npy")).string());
    EXPECT_EQ(cv::norm(x, y, cv::NORM_INF), 0.0) << name;
  }
  for (int f : {1, 2, 4})
    EXPECT_FALSE(fs::exists(tmp_ / "auto" / "depth" / ("00000" + std::to_string(f) + ".png"))) << f;
  EXPECT_EQ(geometry::ReadPoseFile((tmp_ / "auto" / "poses_kitti.txt").string()).T_world_cam.size(), 4u);

  // --fov: K from the stated field of view; --every 1 keeps all.
  infer(fast, tmp_ / "fov", "--fov 60 --every 1");
  const nlohmann::json c = info_of(tmp_ / "fov");
  EXPECT_EQ(c["camera"]["K_from"], "fov");
  EXPECT_EQ(c["camera"]["fov_deg"], 60.0);
  EXPECT_EQ(c["frame_rate"]["frames_kept"], 12);
  EXPECT_NEAR(c["K"][0].get<double>(), 0.5 * 104.0 / std::tan(30.0 * M_PI / 180.0), 1e-6);

  // --camera-height: depth x scale.txt's applied scale, the trajectory's steps likewise.
  // (The untrained test net's "ground" holds ~24 % of the region: accept such fits so the scale is not 1.)
  infer(fast, tmp_ / "metric", "--every 1 --camera-height 1.65 --scale-window 3 --ground-min-inlier-ratio 0.15");
  const nlohmann::json m = info_of(tmp_ / "metric");
  ASSERT_TRUE(m.contains("metric_scale"));
  EXPECT_EQ(m["metric_scale"]["camera_height"], 1.65);
  std::ifstream scales(tmp_ / "metric" / "scale.txt");
  std::string line;
  std::getline(scales, line);  // header
  const auto plain = geometry::ReadPoseFile((tmp_ / "fov" / "poses_kitti.txt").string()).T_world_cam;
  const auto metric = geometry::ReadPoseFile((tmp_ / "metric" / "poses_kitti.txt").string()).T_world_cam;
  ASSERT_EQ(plain.size(), 12u);
  ASSERT_EQ(metric.size(), 12u);
  int frames = 0, scaled_frames = 0;
  for (std::string row; std::getline(scales, row);) {
    std::istringstream fields(row);
    std::string name, per_frame, applied_text;
    fields >> name >> per_frame >> applied_text;  // per_frame may be "nan" (no fit)
    const double applied = std::strtod(applied_text.c_str(), nullptr);
    ASSERT_GT(applied, 0) << row;
    scaled_frames += applied != 1.0;
    // The network's depth is that of the --fov 60 run at 81.4 degrees too (K does not enter the nets).
    const cv::Mat unscaled = ReadDepthFile((tmp_ / "fov" / "npy" / (name + ".npy")).string());
    const cv::Mat scaled = ReadDepthFile((tmp_ / "metric" / "npy" / (name + ".npy")).string());
    EXPECT_LT(cv::norm(scaled, unscaled * applied, cv::NORM_INF), 1e-4 * cv::norm(scaled, cv::NORM_INF)) << name;
    const int f = std::stoi(name);
    if (f > 0) {
      const Eigen::Matrix4d step_plain = plain[f - 1].inverse() * plain[f];
      const Eigen::Matrix4d step_metric = metric[f - 1].inverse() * metric[f];
      EXPECT_LT((step_metric.block<3, 1>(0, 3) - applied * step_plain.block<3, 1>(0, 3)).norm(),
                1e-5 * (1 + step_metric.block<3, 1>(0, 3).norm()))
          << name;
      EXPECT_LT((step_metric.block<3, 3>(0, 0) - step_plain.block<3, 3>(0, 0)).cwiseAbs().maxCoeff(), 1e-6) << name;
    }
    ++frames;
  }
  EXPECT_EQ(frames, 12);
  EXPECT_GT(scaled_frames, 6) << "the scaling path was not exercised";
  // eval-odom --camera-height re-scales the unscaled run's trajectory from its depth maps: infer's metric
  // trajectory again (from the float .npy depth), scored against it with no alignment.
  const CommandResult odom = RunCommand(
      RdvoBin() + " eval-odom --json --align none --gt " + Q(tmp_ / "metric" / "poses_kitti.txt") + " --pred " +
      Q(tmp_ / "fov" / "poses_kitti.txt") + " --camera-height 1.65 --scale-window 3 --ground-min-inlier-ratio 0.15 " +
      "--pred-depth " + Q(tmp_ / "fov" / "npy") + " --calib " + Q(tmp_ / "metric" / "calib.txt"));  // the metric run's K (81.4 deg; the nets ignore K)
  ASSERT_EQ(odom.exit_code, 0) << odom.output;
  EXPECT_NE(odom.output.find("ground-plane scale from"), std::string::npos) << odom.output;
  const nlohmann::json oj = nlohmann::json::parse(odom.output.substr(odom.output.find('{')));
  double path = 0;
  for (size_t f = 1; f < metric.size(); ++f) path += (metric[f].block<3, 1>(0, 3) - metric[f - 1].block<3, 1>(0, 3)).norm();
  EXPECT_LT(oj["sequences"][0]["ate_m"].get<double>(), 0.01 * path) << odom.output;
  // Bad combinations are refused with one message.
  const CommandResult both = RunCommand(RdvoBin() + " infer --checkpoint " + Q(ckpt) + " --input " + Q(fast) +
                                        " --out " + Q(tmp_ / "bad") + " --fov 60 --calib " + Q(tmp_ / "none.txt"));
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.output.find("--fov and --calib exclude each other"), std::string::npos) << both.output;
}

// ------------------------------------------------------------------------------------ eval-depth folders
TEST_F(EvalCli, EvalDepthFoldersMatchTheLibrary) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  const fs::path pred = tmp_ / "pred", gt = tmp_ / "gt";
  fs::create_directories(pred);
  fs::create_directories(gt);
  for (int i = 0; i < 3; ++i) {
    cv::Mat g(60, 180, CV_32F), p(30, 90, CV_32F);
    for (int k = 0; k < g.rows * g.cols; ++k) g.at<float>(k) = u(rng) < 0.3f ? 0.f : 2.f + 90.f * u(rng);
    for (int k = 0; k < p.rows * p.cols; ++k) p.at<float>(k) = 1.f + 60.f * u(rng);
    const std::string name = "im" + std::to_string(i);
    WriteDepthPng((gt / (name + ".png")).string(), g);
    if (i == 1)
      WriteNpyImage((pred / (name + ".npy")).string(), p);
    else
      WriteDepthPng((pred / (name + ".png")).string(), p);
  }
  for (bool median : {false, true}) {
    DepthEvalOptions o;
    o.median_scaling = median;
    o.crop = DepthCrop::kEigen;
    o.max_depth = 70;
    const DepthSummary ref = EvaluateDepthFolders(pred.string(), gt.string(), o);
    const nlohmann::json j = RunJson("eval-depth --json --per-image --crop eigen --max-depth 70 --pred " + Q(pred) +
                                         " --gt " + Q(gt) + (median ? " --median-scaling" : ""),
                                     tmp_ / "out.json");
    ExpectSameMetrics(j["metrics"], ref.mean, median ? "median" : "plain");
    EXPECT_EQ(j["num_images"], 3);
    EXPECT_EQ(j["num_pixels"], ref.num_pixels);
    EXPECT_NEAR(j["ratio"]["mean"].get<double>(), ref.ratio_mean, 1e-12);
    ASSERT_EQ(j["images"].size(), 3u);
    for (size_t i = 0; i < 3; ++i) ExpectSameMetrics(j["images"][i]["metrics"], ref.images[i].metrics, "image");
  }
}

TEST_F(EvalCli, EvalDepthFoldersRejectBadInputs) {
  const fs::path pred = tmp_ / "pred", gt = tmp_ / "gt";
  fs::create_directories(pred);
  fs::create_directories(gt);
  const cv::Mat d(20, 40, CV_32F, cv::Scalar(5.f));
  WriteDepthPng((gt / "a.png").string(), d);
  const std::string args = "eval-depth --pred " + Q(pred) + " --gt " + Q(gt);
  ExpectCliError(args, {pred.string(), "no .png or .npy depth files"});  // empty
  WriteDepthPng((pred / "a.png").string(), d);
  WriteDepthPng((pred / "b.png").string(), d);
  ExpectCliError(args, {"mismatched depth folders", "b"});  // b has no ground truth
  fs::remove(pred / "b.png");
  cv::Mat nan = d.clone();
  nan.at<float>(3, 3) = NAN;
  fs::remove(pred / "a.png");
  WriteNpyImage((pred / "a.npy").string(), nan);
  ExpectCliError(args, {(pred / "a.npy").string(), "NaN"});
  ExpectCliError("eval-depth --pred " + Q(pred) + " --gt " + Q(tmp_ / "nogt"), {(tmp_ / "nogt").string(), "does not exist"});
  ExpectCliError("eval-depth --pred " + Q(pred), {"--pred and --gt are required"});
  ExpectCliError(args + " --windows 1,10", {"need --split eigen"});
}

// The text report of folder mode on inputs whose metrics have closed forms. Image a (10x20): GT 10 m with
// its first row missing; prediction 12 m in the left half, 15 m in the right (ratios 1.2 and 1.5 on 90
// pixels each). Image b: GT 20 m, prediction 18 m (ratio 0.9) on all 200 pixels.
TEST_F(EvalCli, EvalDepthTextReportHasTheClosedFormMetrics) {
  const fs::path pred = tmp_ / "pred", gt = tmp_ / "gt";
  fs::create_directories(pred);
  fs::create_directories(gt);
  cv::Mat ga(10, 20, CV_32F, cv::Scalar(10.f)), pa(10, 20, CV_32F, cv::Scalar(12.f));
  ga.row(0).setTo(0.f);
  pa.colRange(10, 20).setTo(15.f);
  WriteDepthPng((gt / "a.png").string(), ga);
  WriteDepthPng((pred / "a.png").string(), pa);
  WriteDepthPng((gt / "b.png").string(), cv::Mat(10, 20, CV_32F, cv::Scalar(20.f)));
  WriteDepthPng((pred / "b.png").string(), cv::Mat(10, 20, CV_32F, cv::Scalar(18.f)));
  const std::string args = "eval-depth --crop none --max-depth 80 --pred " + Q(pred) + " --gt " + Q(gt);
  // Per image a: abs_rel (0.2 + 0.5) / 2, sq_rel (4 + 25) / 10 / 2, rmse sqrt((4 + 25) / 2),
  // rmse_log sqrt((ln² 1.2 + ln² 1.5) / 2), a1 = half the pixels (1.5 > 1.25), a2 = a3 = 1.
  // Image b: 0.1, 4 / 20, 2, |ln 0.9|, 1, 1, 1. The report averages the images.
  const double la = std::sqrt((std::pow(std::log(1.2), 2) + std::pow(std::log(1.5), 2)) / 2);
  const std::vector<double> plain = {(0.35 + 0.1) / 2, (1.45 + 0.2) / 2,       (std::sqrt(14.5) + 2) / 2,
                                     (la - std::log(0.9)) / 2, 0.75, 1.0, 1.0};
  const CommandResult r = RunCommand(RdvoBin() + " " + args);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.rfind("crop none, 0.001 < gt < 80 m\n", 0), 0u) << r.output;
  std::vector<double> v = NumbersAfter(r.output, "   abs_rel");
  ASSERT_EQ(v.size(), 7u) << r.output;
  for (size_t k = 0; k < 7; ++k) EXPECT_NEAR(v[k], plain[k], 0.6e-4) << k << "\n" << r.output;
  EXPECT_NE(r.output.find("(2 images, 380 valid pixels)"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("median scaling"), std::string::npos) << r.output;

  // Median scaling: ratio median(gt) / median(pred) = 10 / 13.5 for a (numpy's median of an even count:
  // the mean of 12 and 15), 20 / 18 for b, which then is exact. a's scaled predictions are 10 (1 -+ 1/9).
  const double s = 10 / 13.5, lb = std::sqrt((std::pow(std::log(8.0 / 9), 2) + std::pow(std::log(10.0 / 9), 2)) / 2);
  const std::vector<double> scaled = {1.0 / 9 / 2, 100.0 / 81 / 10 / 2, 10.0 / 9 / 2, lb / 2, 1.0, 1.0, 1.0};
  const CommandResult m = RunCommand(RdvoBin() + " " + args + " --median-scaling");
  ASSERT_EQ(m.exit_code, 0) << m.output;
  EXPECT_EQ(m.output.rfind("crop none, 0.001 < gt < 80 m, median scaling\n", 0), 0u) << m.output;
  v = NumbersAfter(m.output, "   abs_rel");
  ASSERT_EQ(v.size(), 7u) << m.output;
  for (size_t k = 0; k < 7; ++k) EXPECT_NEAR(v[k], scaled[k], 0.6e-4) << k << "\n" << m.output;
  const std::string ratios = "median scaling ratios: mean ";
  const size_t at = m.output.find(ratios);
  ASSERT_NE(at, std::string::npos) << m.output;
  double mean = 0, std_dev = 0, median = 0;
  ASSERT_EQ(std::sscanf(m.output.c_str() + at, "median scaling ratios: mean %lf std %lf median %lf", &mean, &std_dev,
                        &median),
            3)
      << m.output;
  const double rb = 20.0 / 18;
  EXPECT_NEAR(mean, (s + rb) / 2, 0.6e-4);
  EXPECT_NEAR(std_dev, (rb - s) / 2, 0.6e-4);  // population std of two values
  EXPECT_NEAR(median, (s + rb) / 2, 0.6e-4);
}

// ------------------------------------------------------------------------------------------- eval-odom
// The text report on a trajectory with closed-form errors: GT drives 1000 m straight along z in 1 m
// frames, the prediction says 0.9 m per frame. Devkit segments start every 10 frames and end at the first
// frame *beyond* first + length, i.e. length + 1 m later: (999 - L) / 10 + 1 segments of each length L,
// each off by 0.1 (L + 1) m, so t_err(L) = 10 (1 + 1 / L) %. No rotation: r_err 0. ATE (no alignment) =
// 0.1 sqrt(mean i²), RPE 0.1 m per frame pair. 7-DoF alignment recovers scale 1/0.9 and no error.
TEST_F(EvalCli, EvalOdomTextReportHasTheClosedFormErrors) {
  std::vector<Eigen::Matrix4d> gt(1001, Eigen::Matrix4d::Identity()), pred = gt;
  for (int i = 0; i <= 1000; ++i) {
    gt[i](2, 3) = i;
    pred[i](2, 3) = 0.9 * i;
  }
  const fs::path gt_path = tmp_ / "straight.txt", pred_path = tmp_ / "pred.txt";
  geometry::WritePosesKitti(gt_path.string(), gt);
  geometry::WritePosesKitti(pred_path.string(), pred);
  int64_t segments = 0;
  double t_err_sum = 0, sum_i2 = 0;
  std::vector<int64_t> per_length;
  for (int L = 100; L <= 800; L += 100) {
    const int64_t n = (999 - L) / 10 + 1;
    per_length.push_back(n);
    segments += n;
    t_err_sum += n * 10.0 * (1.0 + 1.0 / L);
  }
  for (int i = 0; i <= 1000; ++i) sum_i2 += 1.0 * i * i;
  const double ate = 0.1 * std::sqrt(sum_i2 / 1001);

  const CommandResult r = RunCommand(RdvoBin() + " eval-odom --align none --gt " + Q(gt_path) + " --pred " + Q(pred_path));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // seq align t_err% r_deg/100m r_deg/m ATE_m RPE_m RPE_deg segments frames
  std::vector<double> v = NumbersAfter(r.output, "straight     none", /*same_line=*/true);
  ASSERT_EQ(v.size(), 8u) << r.output;
  EXPECT_NEAR(v[0], t_err_sum / segments, 0.6e-4) << r.output;
  EXPECT_NEAR(v[1], 0.0, 0.6e-4);
  EXPECT_NEAR(v[2], 0.0, 0.6e-6);
  EXPECT_NEAR(v[3], ate, 0.6e-4);
  EXPECT_NEAR(v[4], 0.1, 0.6e-4);
  EXPECT_NEAR(v[5], 0.0, 0.6e-4);
  EXPECT_EQ(v[6], segments);
  EXPECT_EQ(v[7], 1001);
  EXPECT_EQ(segments, 440);
  for (int k = 0; k < 8; ++k) {
    const int L = 100 * (k + 1);
    char head[32];
    std::snprintf(head, sizeof(head), "  %6d m", L);
    const std::vector<double> row = NumbersAfter(r.output, head, /*same_line=*/true);
    ASSERT_EQ(row.size(), 3u) << head << "\n" << r.output;
    EXPECT_NEAR(row[0], 10.0 * (1.0 + 1.0 / L), 0.6e-4) << L;
    EXPECT_NEAR(row[1], 0.0, 0.6e-4) << L;
    EXPECT_EQ(row[2], per_length[k]) << L;
  }
  EXPECT_EQ(r.output.find("alignment scale"), std::string::npos) << r.output;

  const CommandResult a = RunCommand(RdvoBin() + " eval-odom --align 7dof --gt " + Q(gt_path) + " --pred " + Q(pred_path));
  ASSERT_EQ(a.exit_code, 0) << a.output;
  v = NumbersAfter(a.output, "straight     7dof", /*same_line=*/true);
  ASSERT_EQ(v.size(), 8u) << a.output;
  for (int k : {0, 1, 3, 4, 5}) EXPECT_NEAR(v[k], 0.0, 0.6e-4) << k << "\n" << a.output;
  EXPECT_EQ(v[6], 440);
  EXPECT_NEAR(NumbersAfter(a.output, "  alignment scale", true).at(0), 1 / 0.9, 0.6e-6) << a.output;

  // Shorter than 100 m: no segments, and the report says so.
  gt.resize(50);
  pred.resize(50);
  geometry::WritePosesKitti(gt_path.string(), gt);
  geometry::WritePosesKitti(pred_path.string(), pred);
  const CommandResult s = RunCommand(RdvoBin() + " eval-odom --gt " + Q(gt_path) + " --pred " + Q(pred_path));
  ASSERT_EQ(s.exit_code, 0) << s.output;
  EXPECT_NE(s.output.find("no devkit segments"), std::string::npos) << s.output;
  v = NumbersAfter(s.output, "straight     none", true);
  ASSERT_EQ(v.size(), 8u) << s.output;
  EXPECT_NEAR(v[3], 0.1 * std::sqrt(49.0 * 50 * 99 / 6 / 50), 0.6e-4);
  EXPECT_EQ(v[6], 0);
  EXPECT_EQ(v[7], 50);
}

TEST_F(EvalCli, EvalOdomMatchesTheLibraryAndRejectsBadInputs) {
  RDVO_REQUIRE_PREREQUISITE(!shared_.empty(), "../shared/data (real KITTI samples)");
  const fs::path gt_path = shared_ / "kitti_odom_poses" / "04.txt";
  const auto gt = geometry::ReadPoseFile(gt_path.string());
  std::vector<Eigen::Matrix4d> pred = gt.T_world_cam;
  for (size_t i = 0; i < pred.size(); ++i) {
    pred[i].topRightCorner<3, 1>() *= 0.8;
    pred[i](0, 3) += 0.01 * std::sin(0.1 * i);
  }
  const fs::path pred_path = tmp_ / "pred.txt";
  geometry::WritePosesKitti(pred_path.string(), pred);
  for (const std::string align : {"none", "7dof"}) {
    OdomEvalOptions o;
    o.align = ParseAlignment(align);
    const OdomResult ref = EvaluateOdometry(gt, geometry::ReadPoseFile(pred_path.string()), o, "04");
    const nlohmann::json j = RunJson("eval-odom --json --align " + align + " --gt " + Q(gt_path) + " --pred " +
                                         Q(pred_path),
                                     tmp_ / "out.json");
    const auto& s = j["sequences"][0];
    EXPECT_EQ(s["seq"], "04");
    EXPECT_EQ(s["num_segments"], ref.num_segments);
    for (const auto& [key, v] : std::vector<std::pair<std::string, double>>{{"t_err_percent", ref.t_err_percent},
                                                                          {"r_err_deg_per_100m", ref.r_err_deg_per_100m},
                                                                          {"ate_m", ref.ate_m},
                                                                          {"rpe_trans_m", ref.rpe_trans_m},
                                                                          {"rpe_rot_deg", ref.rpe_rot_deg}})
      EXPECT_NEAR(s[key].get<double>(), v, 1e-12 * (1 + std::abs(v))) << align << " " << key;
    if (align == "none") {
      EXPECT_GT(ref.t_err_percent, 10.0);
    }
  }
  // Bad inputs.
  const fs::path short_path = tmp_ / "short.txt";
  geometry::WritePosesKitti(short_path.string(), std::vector<Eigen::Matrix4d>(pred.begin(), pred.begin() + 100));
  ExpectCliError("eval-odom --gt " + Q(gt_path) + " --pred " + Q(short_path),
                 {"mismatched lengths", "271", "100"});
  ExpectCliError("eval-odom --gt " + Q(gt_path) + " --pred " + Q(tmp_ / "missing.txt"),
                 {(tmp_ / "missing.txt").string()});
  std::ifstream in(pred_path);
  std::stringstream text;
  text << in.rdbuf();
  std::string s = text.str();
  const size_t line3 = s.find('\n', s.find('\n') + 1) + 1;
  s.replace(line3, s.find(' ', line3) - line3, "nan");
  std::ofstream(tmp_ / "nan.txt") << s;
  ExpectCliError("eval-odom --gt " + Q(gt_path) + " --pred " + Q(tmp_ / "nan.txt"), {(tmp_ / "nan.txt").string() + ":3"});
  std::ofstream(tmp_ / "empty.txt") << "";
  ExpectCliError("eval-odom --gt " + Q(gt_path) + " --pred " + Q(tmp_ / "empty.txt"), {(tmp_ / "empty.txt").string()});
  ExpectCliError("eval-odom --gt " + Q(gt_path) + "," + Q(gt_path) + " --pred " + Q(pred_path),
                 {"mismatched lengths: 2 --gt files but 1 --pred files"});
}

// ------------------------------------------------------------------------------- eval-depth --split eigen
class EigenCli : public EvalCli {
 protected:
  void SetUp() override {
    EvalCli::SetUp();
    RDVO_REQUIRE_PREREQUISITE(!shared_.empty(), "../shared/data (real KITTI samples)");
    ckpt_ = MakeCheckpoint();
    list_ = tmp_ / "list.txt";
    std::ofstream out(list_);
    for (int f = 0; f < 7; ++f) out << "2011_09_26/2011_09_26_drive_0023_sync " << f << " l\n";
  }
  std::string Args() const {
    return "eval-depth --threads 1 --split eigen --kitti-raw " + Q(shared_ / "kitti_raw_tiny") + " --checkpoint " +
           Q(ckpt_) + " --split-file " + Q(list_);
  }
  fs::path ckpt_, list_;
};

TEST_F(EigenCli, SingleAndMultiViewMatchTheLibrary) {
  const nlohmann::json j = RunJson(Args() + " --json --per-image", tmp_ / "out.json");
  EigenEvalOptions o;
  o.kitti_raw = (shared_ / "kitti_raw_tiny").string();
  o.split_file = list_.string();
  const EigenEvalResult ref = EvaluateEigenSplit(o, CheckpointPredictorFactory(ckpt_.string()));
  EXPECT_EQ(j["num_evaluated"], 7);
  EXPECT_EQ(j["gt_sources"]["npz"], 7);
  EXPECT_EQ(j["median_scaling"], false);  // an untrained checkpoint records no training mode
  EXPECT_NE(j["median_scaling_from"].get<std::string>().find("unrecorded"), std::string::npos);
  EXPECT_EQ(j["single_view"]["truncated"], 0);
  EXPECT_EQ(j["multi_view"]["truncated"], 7);  // frames 0..6 only: every 10-frame window is cut at the drive's start
  EXPECT_EQ(j["multi_view"]["frames"]["mean"], 4.0);
  ExpectSameMetrics(j["single_view"]["metrics"], ref.windows[0].summary.mean, "single");
  ExpectSameMetrics(j["multi_view"]["metrics"], ref.windows[1].summary.mean, "multi");
  // Text: the paper's two sections.
  const CommandResult t = RunCommand(RdvoBin() + " " + Args());
  ASSERT_EQ(t.exit_code, 0) << t.output;
  EXPECT_NE(t.output.find("single-view (window 1"), std::string::npos) << t.output;
  EXPECT_NE(t.output.find("7 of 7 windows truncated"), std::string::npos) << t.output;
}

// --camera-height: every prediction scaled by its own ground plane instead of median scaling with the GT;
// beside it, what median scaling would have applied (the same ratios a --median-scaling run reports) and the
// scale error between the two.
TEST_F(EigenCli, CameraHeightScalesByTheGroundPlane) {
  const nlohmann::json g = RunJson(Args() + " --json --camera-height 1.65 --windows 1", tmp_ / "g.json");
  const nlohmann::json m = RunJson(Args() + " --json --per-image --median-scaling --windows 1", tmp_ / "m.json");
  EXPECT_EQ(g["median_scaling"], false);
  EXPECT_EQ(g["median_scaling_from"], "--camera-height");
  EXPECT_EQ(g["camera_height"], 1.65);
  const auto& gp = g["windows"][0]["ground_plane_scale"];
  ASSERT_EQ(gp["scales"].size(), 7u);
  ASSERT_EQ(gp["gt_median_scales"].size(), 7u);
  const auto& images = m["windows"][0]["images"];
  ASSERT_EQ(images.size(), 7u);
  std::vector<double> err;
  for (size_t i = 0; i < 7; ++i) {
    EXPECT_NEAR(gp["gt_median_scales"][i].get<double>(), images[i]["scale_ratio"].get<double>(),
                1e-9 * images[i]["scale_ratio"].get<double>())
        << i;
    EXPECT_GT(gp["scales"][i].get<double>(), 0) << i;
    err.push_back(std::abs(gp["scales"][i].get<double>() / gp["gt_median_scales"][i].get<double>() - 1));
  }
  double mean = 0;
  for (double e : err) mean += e / 7;
  EXPECT_NEAR(gp["scale_error_mean"].get<double>(), mean, 1e-9 * (1 + mean));
  const CommandResult both = RunCommand(RdvoBin() + " " + Args() + " --camera-height 1.65 --median-scaling");
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.output.find("exclude each other"), std::string::npos) << both.output;
}

TEST_F(EigenCli, WindowAblation) {
  const nlohmann::json j = RunJson(Args() + " --json --windows 1,3,5,10,20,all --median-scaling", tmp_ / "out.json");
  ASSERT_EQ(j["windows"].size(), 6u);
  const std::vector<int> truncated = {0, 2, 4, 7, 7, 0};
  for (size_t k = 0; k < 6; ++k) EXPECT_EQ(j["windows"][k]["truncated"], truncated[k]) << k;
  EXPECT_EQ(j["median_scaling"], true);
  // On frames 0..6 windows 10, 20 and all are the same streams: identical numbers.
  EXPECT_EQ(j["windows"][3]["metrics"], j["windows"][5]["metrics"]);
  EXPECT_EQ(j["windows"][4]["metrics"], j["windows"][5]["metrics"]);
  EXPECT_NE(j["windows"][0]["metrics"], j["windows"][3]["metrics"]);
  const CommandResult t = RunCommand(RdvoBin() + " " + Args() + " --windows 1,3,5,10,20,all");
  ASSERT_EQ(t.exit_code, 0) << t.output;
  EXPECT_NE(t.output.find("window-size ablation"), std::string::npos) << t.output;
  EXPECT_NE(t.output.find("\n    all "), std::string::npos) << t.output;
}

TEST_F(EigenCli, MissingLinesFailOrAreSkipped) {
  std::ofstream(list_, std::ios::app) << "2011_09_26/2011_09_26_drive_0023_sync 0000000100 l\n";
  ExpectCliError(Args(), {list_.string() + ":8", "0000000100.png does not exist", "--skip-missing"});
  const nlohmann::json j = RunJson(Args() + " --json --skip-missing", tmp_ / "out.json");
  EXPECT_EQ(j["num_lines"], 8);
  EXPECT_EQ(j["num_evaluated"], 7);
  EXPECT_EQ(j["num_skipped"], 1);
  ExpectCliError("eval-depth --split eigen --kitti-raw " + Q(shared_ / "kitti_raw_tiny") + " --split-file " + Q(list_),
                 {"--split eigen needs --checkpoint"});
  ExpectCliError(Args() + " --split kitti", {"unknown --split 'kitti'"});
  ExpectCliError(Args() + " --windows 0", {"--windows", "not a positive window size"});
  ExpectCliError("eval-depth --split eigen --kitti-raw " + Q(shared_ / "kitti_raw_tiny") + " --checkpoint " + Q(ckpt_) +
                     " --split-file " + Q(tmp_ / "nolist.txt"),
                 {(tmp_ / "nolist.txt").string(), "does not exist"});
}

}  // namespace
}  // namespace rdvo::eval
