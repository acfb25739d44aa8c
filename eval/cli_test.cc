// End-to-end tests of `rdvo infer`, `rdvo eval-depth` (folders and --split eigen) and `rdvo eval-odom`
// through the built binary: JSON/file outputs equal the libraries' results on the same inputs, and bad
// inputs (mismatched lengths, missing files, NaNs, empty inputs) exit non-zero with one message naming
// the file.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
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

// ------------------------------------------------------------------------------------------- eval-odom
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
