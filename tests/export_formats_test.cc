// `rdvo export --format onnx|torchscript`, checked outside rdvo on real KITTI frames (../shared/data,
// kitti_raw_tiny drive 0023, 7 colour frames resized as rdvo infer does):
//  - the ONNX graphs run by OpenCV's dnn module (not PyTorch), one step per frame with the states fed back,
//    against rdvo's streaming model::SequenceRunner;
//  - the TorchScript modules loaded by plain LibTorch (torch::jit::load) and by Python's torch.jit.load in an
//    isolated interpreter (no rdvo code on its path), against the same.
// Every comparison has a negative control: the same loop with zero states at every frame must miss the
// tolerance by far (the states carry information and the comparison can fail).
#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/dnn.hpp>
#include <string>
#include <vector>

#include "eval/infer.h"
#include "model/checkpoint.h"
#include "model/interop.h"
#include "model/sequence.h"
#include "tests/test_util.h"

namespace {

namespace fs = std::filesystem;
using rdvo::model::ModelConfig;

const char* kPython = "/usr/bin/python3";

bool PythonHas(const std::string& modules) {
  return rdvo::testing::RunCommand(std::string(kPython) + " -c 'import " + modules + "' >/dev/null").exit_code == 0;
}

// Tolerances (max absolute difference over all frames and pixels; inv_depth lies in (0.01, 10.01)).
// OpenCV runs bench/model_ref.py's graph with its own kernels; TorchScript runs rdvo's own ops.
constexpr double kOnnxInvDepthTol = 1e-3;
constexpr double kOnnxPoseTol = 1e-5;
// rdvo's first frame skips the zero state's half of the gate convolutions (conv_lstm.cc), the exported
// steps take explicit zero states: equal up to float rounding, ~6e-6 here. From explicit zero states the
// TorchScript modules reproduce rdvo's nets bit for bit (checked below).
constexpr double kTorchScriptTol = 1e-4;

// The presets cover both norms (GroupNorm; BatchNorm without gamma with running statistics), both depth
// heads, TF "SAME" padding (asymmetric) and the official pose net's 7x7 / 5x5 kernels.
ModelConfig Config(const std::string& preset) {
  ModelConfig c = ModelConfig::Preset(preset);
  if (preset == "official") c.width_mult = 0.125;
  c.pose_translation_scale = 1.0;  // distinct translation / rotation output scales
  return c;
}

// A checkpoint whose norm layers are not the identity: random running statistics and affine parameters.
void MakeCheckpoint(const fs::path& dir, const ModelConfig& c) {
  torch::manual_seed(7);
  rdvo::model::DepthNet depth(c);
  rdvo::model::PoseNet pose(c);
  torch::NoGradGuard no_grad;
  for (torch::nn::Module* net :
       {static_cast<torch::nn::Module*>(depth.get()), static_cast<torch::nn::Module*>(pose.get())}) {
    for (auto& b : net->named_buffers(true)) {
      if (b.key().find("running_mean") != std::string::npos) b.value().uniform_(-0.3, 0.3);
      if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 2.0);
    }
    for (auto& p : net->named_parameters(true)) {
      if (p.key().find("norm.weight") != std::string::npos) p.value().uniform_(0.7, 1.3);
      if (p.key().find("norm.bias") != std::string::npos) p.value().uniform_(-0.2, 0.2);
    }
  }
  rdvo::model::SaveModel(dir.string(), c, depth, pose);
}

// [T, 1, 3, H, W]: the 7 frames of kitti_raw_tiny's drive 0023 left colour camera, resized as rdvo infer does.
torch::Tensor KittiFrames(const fs::path& data, const ModelConfig& c) {
  const fs::path folder = data / "kitti_raw_tiny" / "2011_09_26" / "2011_09_26_drive_0023_sync" / "image_02" / "data";
  std::vector<torch::Tensor> frames;
  for (int i = 0; i < 7; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "%010d.png", i);
    frames.push_back(rdvo::eval::FrameToTensor(rdvo::eval::ReadRgbImage((folder / name).string()), c.height, c.width));
  }
  return torch::stack(frames);
}

struct Streamed {
  std::vector<torch::Tensor> inv_depth;                          // [1,1,H,W] per frame
  std::vector<torch::Tensor> pose_vec;                           // [1,6] per frame: the net's output (also at frame 0)
  std::vector<torch::Tensor> last_depth_state, last_pose_state;  // flat h0, c0, ... after the last frame
};

// rdvo's own streaming (what rdvo infer computes with --context 0, before pose refinement).
Streamed RunRdvo(const fs::path& ckpt, const torch::Tensor& frames) {
  rdvo::model::LoadedModel m = rdvo::model::LoadModel(ckpt.string());
  rdvo::model::SequenceRunner runner(m.depth, m.pose);
  torch::NoGradGuard no_grad;
  Streamed s;
  for (int64_t t = 0; t < frames.size(0); ++t) {
    const auto out = runner.Step(frames[t]);
    s.inv_depth.push_back(out.inv_depth);
    s.pose_vec.push_back(t == 0 ? out.raw_first_pose_vec : out.pose_vec);
  }
  for (const auto& l : runner.depth_state().levels) s.last_depth_state.insert(s.last_depth_state.end(), {l.h, l.c});
  for (const auto& l : runner.pose_state().levels) s.last_pose_state.insert(s.last_pose_state.end(), {l.h, l.c});
  return s;
}

// rdvo's nets stepped as the exported modules are: explicit zero states at the first frame.
Streamed RunRdvoFromExplicitZeroStates(const fs::path& ckpt, const torch::Tensor& frames) {
  rdvo::model::LoadedModel m = rdvo::model::LoadModel(ckpt.string());
  const rdvo::model::StepInterface iface = rdvo::model::DescribeStepInterface(m.depth, m.pose);
  auto zeros = [](const rdvo::model::StepSpec& spec) {
    std::vector<torch::Tensor> flat;
    for (size_t i = spec.first_state_input; i < spec.inputs.size(); ++i)
      flat.push_back(torch::zeros(spec.inputs[i].shape));
    return rdvo::model::UnflattenState(flat);
  };
  rdvo::model::DepthState ds = zeros(iface.depth);
  rdvo::model::PoseState ps = zeros(iface.pose);
  torch::NoGradGuard no_grad;
  Streamed s;
  for (int64_t t = 0; t < frames.size(0); ++t) {
    auto [xi, ds_next] = m.depth->forward(frames[t], ds);
    auto [pv, ps_next] = m.pose->forward(frames[t], xi, ps);
    s.inv_depth.push_back(xi);
    s.pose_vec.push_back(pv);
    ds = std::move(ds_next);
    ps = std::move(ps_next);
  }
  s.last_depth_state = rdvo::model::FlattenState(ds);
  s.last_pose_state = rdvo::model::FlattenState(ps);
  return s;
}

struct Diffs {
  double inv_depth = 0, pose = 0;
  double state = -1;  // -1: no states compared
};

Diffs Compare(const Streamed& a, const Streamed& b) {
  Diffs d;
  auto maxabs = [](const torch::Tensor& x, const torch::Tensor& y) {
    EXPECT_EQ(x.sizes(), y.sizes());
    return (x - y).abs().max().item<double>();
  };
  for (size_t t = 0; t < a.inv_depth.size(); ++t) {
    d.inv_depth = std::max(d.inv_depth, maxabs(a.inv_depth[t], b.inv_depth[t]));
    d.pose = std::max(d.pose, maxabs(a.pose_vec[t], b.pose_vec[t]));
  }
  if (!a.last_depth_state.empty() && !b.last_depth_state.empty()) {
    EXPECT_EQ(a.last_depth_state.size(), b.last_depth_state.size());
    EXPECT_EQ(a.last_pose_state.size(), b.last_pose_state.size());
    d.state = 0;
  }
  for (size_t i = 0; i < a.last_depth_state.size() && i < b.last_depth_state.size(); ++i)
    d.state = std::max(d.state, maxabs(a.last_depth_state[i], b.last_depth_state[i]));
  for (size_t i = 0; i < a.last_pose_state.size() && i < b.last_pose_state.size(); ++i)
    d.state = std::max(d.state, maxabs(a.last_pose_state[i], b.last_pose_state[i]));
  return d;
}

nlohmann::json ReadJson(const fs::path& p) {
  std::ifstream in(p);
  EXPECT_TRUE(in.good()) << p;
  return nlohmann::json::parse(in);
}

// Zero tensors for the state inputs model.json lists for `net`.
std::vector<std::pair<std::string, torch::Tensor>> ZeroStates(const nlohmann::json& spec) {
  std::vector<std::pair<std::string, torch::Tensor>> s;
  const auto& inputs = spec.at("inputs");
  for (size_t i = spec.at("first_state_input").get<size_t>(); i < inputs.size(); ++i)
    s.emplace_back(inputs[i].at("name").get<std::string>(),
                   torch::zeros(inputs[i].at("shape").get<std::vector<int64_t>>()));
  return s;
}

std::vector<std::string> OutputNames(const nlohmann::json& spec) {
  std::vector<std::string> names;
  for (const auto& o : spec.at("outputs")) names.push_back(o.at("name").get<std::string>());
  return names;
}

cv::Mat ToMat(const torch::Tensor& t) {
  const torch::Tensor c = t.contiguous();
  std::vector<int> sizes(c.sizes().begin(), c.sizes().end());
  return cv::Mat(static_cast<int>(sizes.size()), sizes.data(), CV_32F, const_cast<float*>(c.data_ptr<float>())).clone();
}

torch::Tensor ToTensor(const cv::Mat& m) {
  std::vector<int64_t> sizes(m.size.p, m.size.p + m.dims);
  return torch::from_blob(const_cast<uchar*>(m.data), sizes, torch::kFloat32).clone();
}

// OpenCV's dnn module streaming the exported graphs (states fed back unless feed_states is false).
Streamed RunOpenCv(const fs::path& dir, const torch::Tensor& frames, bool feed_states) {
  const nlohmann::json j = ReadJson(dir / "model.json");
  cv::dnn::Net nets[2] = {cv::dnn::readNetFromONNX((dir / j.at("depth").at("file").get<std::string>()).string()),
                          cv::dnn::readNetFromONNX((dir / j.at("pose").at("file").get<std::string>()).string())};
  const nlohmann::json specs[2] = {j.at("depth"), j.at("pose")};
  std::vector<std::pair<std::string, torch::Tensor>> states[2];
  Streamed s;
  for (int64_t t = 0; t < frames.size(0); ++t) {
    torch::Tensor result[2];
    for (int k = 0; k < 2; ++k) {
      if (t == 0 || !feed_states) states[k] = ZeroStates(specs[k]);
      nets[k].setInput(ToMat(frames[t]), "image");
      if (k == 1) nets[k].setInput(ToMat(result[0]), "inv_depth");
      for (const auto& [name, value] : states[k]) nets[k].setInput(ToMat(value), name);
      std::vector<cv::Mat> outs;
      nets[k].forward(outs, OutputNames(specs[k]));
      result[k] = ToTensor(outs[0]);
      for (size_t i = 0; i < states[k].size(); ++i) states[k][i].second = ToTensor(outs[i + 1]);
    }
    s.inv_depth.push_back(result[0]);
    s.pose_vec.push_back(result[1]);
  }
  for (const auto& [name, value] : states[0]) s.last_depth_state.push_back(value);
  for (const auto& [name, value] : states[1]) s.last_pose_state.push_back(value);
  return s;
}

// Plain LibTorch: torch::jit::load and positional forward(image, [inv_depth,] h0, c0, ...).
Streamed RunTorchScript(const fs::path& dir, const torch::Tensor& frames, bool feed_states) {
  const nlohmann::json j = ReadJson(dir / "model.json");
  torch::jit::Module nets[2] = {torch::jit::load((dir / "depth.pt").string()),
                                torch::jit::load((dir / "pose.pt").string())};
  const nlohmann::json specs[2] = {j.at("depth"), j.at("pose")};
  std::vector<std::pair<std::string, torch::Tensor>> states[2];
  torch::NoGradGuard no_grad;
  Streamed s;
  for (int64_t t = 0; t < frames.size(0); ++t) {
    torch::Tensor result[2];
    for (int k = 0; k < 2; ++k) {
      if (t == 0 || !feed_states) states[k] = ZeroStates(specs[k]);
      std::vector<torch::jit::IValue> in{frames[t]};
      if (k == 1) in.emplace_back(result[0]);
      for (const auto& [name, value] : states[k]) in.emplace_back(value);
      const auto out = nets[k].forward(in).toTuple()->elements();
      EXPECT_EQ(out.size(), states[k].size() + 1);
      result[k] = out[0].toTensor();
      for (size_t i = 0; i < states[k].size(); ++i) states[k][i].second = out[i + 1].toTensor();
    }
    s.inv_depth.push_back(result[0]);
    s.pose_vec.push_back(result[1]);
  }
  for (const auto& [name, value] : states[0]) s.last_depth_state.push_back(value);
  for (const auto& [name, value] : states[1]) s.last_pose_state.push_back(value);
  return s;
}

void SavePickle(const fs::path& path, const std::string& key, const torch::Tensor& t) {
  c10::Dict<std::string, torch::Tensor> d;
  d.insert(key, t);
  const auto bytes = torch::pickle_save(c10::IValue(d));
  std::ofstream(path, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

c10::Dict<std::string, torch::Tensor> LoadPickle(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  c10::Dict<std::string, torch::Tensor> out;
  for (const auto& item : torch::pickle_load(bytes).toGenericDict())
    out.insert(item.key().toStringRef(), item.value().toTensor());
  return out;
}

// model.json describes exactly what rdvo's nets carry: every state's name and shape.
void ExpectInterfaceMatches(const nlohmann::json& j, const Streamed& ref, const ModelConfig& c) {
  EXPECT_EQ(j.at("resolution").at("height"), c.height);
  EXPECT_EQ(j.at("resolution").at("width"), c.width);
  EXPECT_EQ(j.at("model").at("name"), c.name);
  const std::vector<torch::Tensor>* states[2] = {&ref.last_depth_state, &ref.last_pose_state};
  const char* nets[2] = {"depth", "pose"};
  for (int k = 0; k < 2; ++k) {
    const auto zeros = ZeroStates(j.at(nets[k]));
    ASSERT_EQ(zeros.size(), 14u) << nets[k];
    ASSERT_EQ(zeros.size(), states[k]->size()) << nets[k];
    for (size_t i = 0; i < zeros.size(); ++i) {
      EXPECT_EQ(zeros[i].first, std::string(i % 2 ? "c" : "h") + std::to_string(i / 2)) << nets[k];
      EXPECT_EQ(zeros[i].second.sizes(), (*states[k])[i].sizes()) << nets[k] << " " << zeros[i].first;
    }
    const auto outs = OutputNames(j.at(nets[k]));
    ASSERT_EQ(outs.size(), 15u);
    EXPECT_EQ(outs[0], k == 0 ? "inv_depth" : "pose_vec");
    EXPECT_EQ(outs[1], "h0_next");
  }
}

void PrintDiffs(const std::string& what, const Diffs& d) {
  char states[32] = "not compared";
  if (d.state >= 0) std::snprintf(states, sizeof(states), "%.3g", d.state);
  std::printf("%s: max |diff| inv_depth %.3g, pose_vec %.3g, last states %s\n", what.c_str(), d.inv_depth, d.pose,
              states);
}

class ExportFormatsTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
  // tmp/ckpt for the preset, the KITTI frames at its size and rdvo's streaming output on them.
  void Prepare(const fs::path& data, const fs::path& tmp) {
    c_ = Config(GetParam());
    MakeCheckpoint(tmp / "ckpt", c_);
    frames_ = KittiFrames(data, c_);
    ref_ = RunRdvo(tmp / "ckpt", frames_);
  }
  ModelConfig c_;
  torch::Tensor frames_;
  Streamed ref_;
};

TEST_P(ExportFormatsTest, OnnxGraphsStreamedByOpenCvMatchRdvoOnKittiFrames) {
  RDVO_REQUIRE_SHARED_DATA(data);
  RDVO_REQUIRE_PREREQUISITE(PythonHas("torch, onnx"), "/usr/bin/python3 with python3-torch and python3-onnx");
  const std::string bin = rdvo::testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(fs::exists(bin), "the rdvo binary at " + bin);
  rdvo::testing::TempDir tmp("rdvo-onnx");
  Prepare(data, tmp.path());

  // The lowest and highest opset rdvo export accepts and the default (all of 9..17 were checked once).
  for (const int opset : {9, 13, 17}) {
    const fs::path out = tmp / ("onnx" + std::to_string(opset));
    const auto r = rdvo::testing::RunCommand(bin + " export --format onnx --checkpoint " + (tmp / "ckpt").string() +
                                             " --out " + out.string() + " --opset " + std::to_string(opset));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("wrote " + out.string() + "/{depth.onnx,pose.onnx,model.json}: onnx, " +
                            std::to_string(c_.height) + "x" + std::to_string(c_.width) +
                            ", 14 + 14 state tensors, opset " + std::to_string(opset)),
              std::string::npos)
        << r.output;
    const nlohmann::json j = ReadJson(out / "model.json");
    EXPECT_EQ(j.at("format"), "onnx");
    EXPECT_EQ(j.at("opset"), opset);
    ExpectInterfaceMatches(j, ref_, c_);
    for (const char* net : {"depth", "pose"}) {
      EXPECT_EQ(j.at(net).at("pad_rewrite_max_diff"), 0.0) << net;
      const auto ops = j.at(net).at("ops").get<std::vector<std::string>>();
      EXPECT_EQ(std::count(ops.begin(), ops.end(), "Pad"), 0) << net;  // rewritten as Concat for OpenCV
      EXPECT_EQ(std::count(ops.begin(), ops.end(), "Identity"), 0) << net;
    }
    const Diffs d = Compare(RunOpenCv(out, frames_, /*feed_states=*/true), ref_);
    PrintDiffs(GetParam() + " opset " + std::to_string(opset) + " OpenCV dnn vs rdvo", d);
    EXPECT_LT(d.inv_depth, kOnnxInvDepthTol) << opset;
    EXPECT_LT(d.pose, kOnnxPoseTol) << opset;
    EXPECT_LT(d.state, kOnnxInvDepthTol) << opset;
    EXPECT_GE(d.state, 0.0) << opset;
    if (opset == 13) {
      // Negative control: without the fed-back states the same comparison fails by far.
      const Diffs z = Compare(RunOpenCv(out, frames_, /*feed_states=*/false), ref_);
      PrintDiffs(GetParam() + " OpenCV dnn with zero states at every frame vs rdvo", z);
      EXPECT_GT(z.inv_depth, 10 * kOnnxInvDepthTol);
      EXPECT_GT(z.pose, 10 * kOnnxPoseTol);
    }
  }
  // The outputs are not degenerate: depth varies over the image and the pose over time.
  EXPECT_GT(ref_.inv_depth[3].std().item<double>(), 1e-3);
  EXPECT_GT((ref_.pose_vec[3] - ref_.pose_vec[1]).abs().max().item<double>(), 10 * kOnnxPoseTol);
}

TEST_P(ExportFormatsTest, TorchScriptLoadsInPlainLibTorchAndPythonAndMatchesRdvo) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const std::string bin = rdvo::testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(fs::exists(bin), "the rdvo binary at " + bin);
  rdvo::testing::TempDir tmp("rdvo-torchscript");
  Prepare(data, tmp.path());
  const fs::path out = tmp / "ts";
  const auto r = rdvo::testing::RunCommand(bin + " export --format torchscript --checkpoint " +
                                           (tmp / "ckpt").string() + " --out " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = ReadJson(out / "model.json");
  EXPECT_EQ(j.at("format"), "torchscript");
  EXPECT_EQ(j.at("depth").at("file"), "depth.pt");
  ExpectInterfaceMatches(j, ref_, c_);

  const Diffs d = Compare(RunTorchScript(out, frames_, /*feed_states=*/true), ref_);
  PrintDiffs(GetParam() + " torch::jit::load vs rdvo", d);
  EXPECT_LT(d.inv_depth, kTorchScriptTol);
  EXPECT_LT(d.pose, kTorchScriptTol);
  EXPECT_LT(d.state, kTorchScriptTol);
  EXPECT_GE(d.state, 0.0);
  const Diffs exact =
      Compare(RunTorchScript(out, frames_, /*feed_states=*/true), RunRdvoFromExplicitZeroStates(tmp / "ckpt", frames_));
  PrintDiffs(GetParam() + " torch::jit::load vs rdvo's nets from explicit zero states", exact);
  EXPECT_EQ(exact.inv_depth, 0.0);
  EXPECT_EQ(exact.pose, 0.0);
  EXPECT_EQ(exact.state, 0.0);
  const Diffs z = Compare(RunTorchScript(out, frames_, /*feed_states=*/false), ref_);
  PrintDiffs(GetParam() + " torch::jit::load with zero states at every frame vs rdvo", z);
  EXPECT_GT(z.inv_depth, 100 * kTorchScriptTol);
  EXPECT_GT(z.pose, 100 * kTorchScriptTol);

  // Python: torch.jit.load in an isolated interpreter (-I: no PYTHONPATH, no script folder on sys.path) run
  // from the temp folder; the loop is the one in README "Use the model elsewhere".
  RDVO_REQUIRE_PREREQUISITE(PythonHas("torch"), "/usr/bin/python3 with python3-torch");
  SavePickle(tmp / "frames.pt", "images", frames_);
  {
    std::ofstream py(tmp / "stream.py");
    py << "import json, sys, torch\n"
          "d = sys.argv[1]\n"
          "spec = json.load(open(d + '/model.json'))\n"
          "depth, pose = torch.jit.load(d + '/depth.pt'), torch.jit.load(d + '/pose.pt')\n"
          "def zeros(net):\n"
          "    return [torch.zeros(t['shape']) for t in spec[net]['inputs'][spec[net]['first_state_input']:]]\n"
          "ds, ps = zeros('depth'), zeros('pose')\n"
          "xis, pvs = [], []\n"
          "with torch.no_grad():\n"
          "    for image in torch.load(sys.argv[2])['images']:\n"
          "        xi, *ds = depth(image, *ds)\n"
          "        pv, *ps = pose(image, xi, *ps)\n"
          "        xis.append(xi)\n"
          "        pvs.append(pv)\n"
          "assert not [m for m in sys.modules if 'rdvo' in m or 'model_ref' in m]\n"
          "torch.save({'inv_depth': torch.stack(xis), 'pose_vec': torch.stack(pvs)}, sys.argv[3])\n";
  }
  const auto p = rdvo::testing::RunCommand("cd " + tmp.path().string() + " && " + kPython + " -I stream.py " +
                                           out.string() + " frames.pt py_out.pt");
  ASSERT_EQ(p.exit_code, 0) << p.output;
  const auto py = LoadPickle(tmp / "py_out.pt");
  Streamed s;
  for (int64_t t = 0; t < frames_.size(0); ++t) {
    s.inv_depth.push_back(py.at("inv_depth")[t]);
    s.pose_vec.push_back(py.at("pose_vec")[t]);
  }
  const Diffs dp = Compare(s, ref_);
  PrintDiffs(GetParam() + " Python torch.jit.load vs rdvo", dp);
  EXPECT_LT(dp.inv_depth, kTorchScriptTol);
  EXPECT_LT(dp.pose, kTorchScriptTol);
}

INSTANTIATE_TEST_SUITE_P(Presets, ExportFormatsTest, ::testing::Values("tiny", "official"));

// Refusals: one message naming the cause, exit status 1.
TEST(ExportFormatsCli, RefusesMissingPythonModulesAndBadFlags) {
  const std::string bin = rdvo::testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(fs::exists(bin), "the rdvo binary at " + bin);
  rdvo::testing::TempDir tmp("rdvo-export-refuse");
  MakeCheckpoint(tmp / "ckpt", Config("tiny"));
  const std::string ckpt = " --checkpoint " + (tmp / "ckpt").string();
  auto expect_error = [&](const std::string& args, const std::string& needle) {
    const auto r = rdvo::testing::RunCommand(bin + " export" + ckpt + " " + args);
    EXPECT_EQ(r.exit_code, 1) << args << "\n" << r.output;
    EXPECT_EQ(r.output.rfind("rdvo export: ", 0), 0u) << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << args << "\n" << r.output;
  };
  const std::string out = " --out " + (tmp / "x").string();
  expect_error("--format onnx --python-bin /nonexistent/python3" + out,
               "--python-bin /nonexistent/python3: cannot run it");
  // A python3 without onnx: a stand-in module that fails to import shadows the real one (torch imports first).
  RDVO_REQUIRE_PREREQUISITE(PythonHas("torch"), "/usr/bin/python3 with python3-torch");
  fs::create_directories(tmp / "fake");
  std::ofstream(tmp / "fake" / "onnx.py") << "raise ImportError('stand-in: no onnx here')\n";
  {
    const auto r = rdvo::testing::RunCommand("PYTHONPATH=" + (tmp / "fake").string() + " " + bin + " export" + ckpt +
                                             " --format onnx" + out);
    EXPECT_EQ(r.exit_code, 1) << r.output;
    EXPECT_NE(r.output.find("/usr/bin/python3 cannot import onnx (Debian package python3-onnx"), std::string::npos)
        << r.output;
  }
  expect_error("--format tflite" + out, "--format must be dict, onnx or torchscript, got 'tflite'");
  expect_error("--format onnx --opset 8" + out, "--opset must be in 9..17");
  std::ofstream(tmp / "file") << "x";
  expect_error("--format torchscript --out " + (tmp / "file").string(), "exists and is not a folder");
  EXPECT_FALSE(fs::exists(tmp / "x"));  // refused before anything was written
}

}  // namespace
