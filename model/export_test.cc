// Python interop: Debian's python3-torch must read the export with identical values, and
// bench/model_ref.py (the Python version of the same nets) must reproduce rdvo's outputs from it.
#include "model/export.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>
#include <map>
#include <sstream>
#include <tuple>
#include <vector>

#include "model/checkpoint.h"
#include "model/sequence.h"
#include "model/summary.h"
#include "tests/test_util.h"

namespace rdvo::model {
namespace {

const char* kPython = "/usr/bin/python3";

bool PythonTorchAvailable() {
  static const bool ok =
      rdvo::testing::RunCommand(std::string(kPython) + " -c 'import torch' >/dev/null").exit_code == 0;
  return ok;
}

#define REQUIRE_PYTHON_TORCH() \
  RDVO_REQUIRE_PREREQUISITE(PythonTorchAvailable(), "/usr/bin/python3 with python3-torch (the Python export round trip)")

// bench/model_ref.py's nets (check mode, eval, no grad) on `images` from rdvo's export of (depth, pose):
// writes the weights, config and input under dir/tag_*, runs Python with `extra_flags`, and returns the
// saved {"inv_depth", "pose_vec"} (an empty dict, with a test failure, when Python failed).
c10::Dict<std::string, torch::Tensor> RunModelRef(const std::filesystem::path& dir, const std::string& tag,
                                                  const ModelConfig& c, DepthNet& depth, PoseNet& pose,
                                                  const torch::Tensor& images, const std::string& extra_flags = "") {
  const std::string weights = (dir / (tag + "_weights.pt")).string();
  const std::string config = (dir / (tag + "_config.json")).string();
  const std::string input = (dir / (tag + "_input.pt")).string();
  const std::string output = (dir / (tag + "_output.pt")).string();
  ExportForPython(weights, depth, pose);
  std::ofstream(config) << c.ToJson().dump();
  {
    c10::Dict<std::string, torch::Tensor> in;
    in.insert("images", images);
    const auto bytes = torch::pickle_save(c10::IValue(in));
    std::ofstream(input, std::ios::binary).write(bytes.data(), bytes.size());
  }
  const std::string cmd = std::string(kPython) + " " + (rdvo::testing::SourceDir() / "bench" / "model_ref.py").string() +
                          " --config-json " + config + " --check-weights " + weights + " --check-input " + input +
                          " --check-output " + output + " " + extra_flags;
  const auto r = rdvo::testing::RunCommand(cmd);
  EXPECT_EQ(r.exit_code, 0) << cmd << "\n" << r.output;
  if (r.exit_code != 0) return c10::Dict<std::string, torch::Tensor>();
  return ReadExported(output);
}

class ExportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(0);
  }
};

TEST_F(ExportTest, PythonReadsIdenticalValues) {
  REQUIRE_PYTHON_TORCH();
  rdvo::testing::TempDir tmp("rdvo-export");
  ModelConfig c = ModelConfig::Preset("official");  // BatchNorm buffers (incl. int64) included
  c.width_mult = 0.125;
  DepthNet depth(c);
  PoseNet pose(c);
  const std::string file = (tmp / "weights.pt").string();
  ExportForPython(file, depth, pose);
  const auto dict = NamedTensors(depth, pose);

  // Python prints name, dtype, shape, float64 sum and the exact first value; then writes the dict back.
  const std::string script = (tmp / "check.py").string();
  {
    std::ofstream py(script);
    py << "import sys, torch\n"
          "d = torch.load(sys.argv[1])\n"
          "for k in sorted(d):\n"
          "    t = d[k]\n"
          "    print(k, str(t.dtype), 'x'.join(map(str, t.shape)) or 'scalar', repr(float(t.double().sum())),\n"
          "          repr(float(t.flatten()[0])) if t.numel() else 'nan')\n"
          "torch.save(d, sys.argv[2])\n";
  }
  const auto r = rdvo::testing::RunCommand(std::string(kPython) + " " + script + " " + file + " " +
                                           (tmp / "back.pt").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::istringstream lines(r.output);
  std::string name, dtype, shape;
  double sum = 0, first = 0;
  size_t seen = 0;
  while (lines >> name >> dtype >> shape >> sum >> first) {
    ASSERT_TRUE(dict.contains(name)) << name;
    const torch::Tensor t = dict.at(name);
    std::ostringstream s;
    for (int64_t i = 0; i < t.dim(); ++i) s << (i ? "x" : "") << t.size(i);
    EXPECT_EQ(shape, t.dim() ? s.str() : "scalar") << name;
    EXPECT_EQ(dtype, t.scalar_type() == torch::kLong ? "torch.int64" : "torch.float32") << name;
    const double cpp_sum = t.to(torch::kDouble).sum().item<double>();
    EXPECT_NEAR(sum, cpp_sum, 1e-9 * (1.0 + std::abs(cpp_sum))) << name;
    EXPECT_EQ(first, t.flatten()[0].item<double>()) << name;
    ++seen;
  }
  EXPECT_EQ(seen, dict.size());
  EXPECT_GT(seen, 100u);

  // What Python saved back is bit-identical.
  const auto back = ReadExported((tmp / "back.pt").string());
  ASSERT_EQ(back.size(), dict.size());
  for (const auto& item : dict) EXPECT_TRUE(torch::equal(back.at(item.key()), item.value())) << item.key();
}

TEST_F(ExportTest, PythonReferenceNetsReproduceOutputs) {
  REQUIRE_PYTHON_TORCH();
  rdvo::testing::TempDir tmp("rdvo-export");
  // Odd sizes exercise the crop path in both implementations; the even official size TF "SAME" padding's
  // asymmetric case (tf_same_padding), with the official depth head and BatchNorm without gamma.
  for (const auto& [preset, h, w] : std::vector<std::tuple<std::string, int, int>>{
           {"tiny", 37, 101}, {"official", 37, 101}, {"official", 40, 96}}) {
    ModelConfig c = ModelConfig::Preset(preset);
    c.height = h;
    c.width = w;
    if (preset == "official") c.width_mult = 0.125;
    DepthNet depth(c);
    PoseNet pose(c);
    depth->eval();
    pose->eval();
    const std::string tag = preset + "_" + std::to_string(h);
    const auto images = torch::rand({1, 3, 3, c.height, c.width});
    const auto py = RunModelRef(tmp.path(), tag, c, depth, pose, images);
    ASSERT_TRUE(py.contains("inv_depth")) << tag;
    torch::NoGradGuard no_grad;
    const SequenceOutput out = RunSequence(depth, pose, images);
    EXPECT_EQ(py.at("inv_depth").sizes(), out.inv_depth.sizes());
    EXPECT_LT((py.at("inv_depth") - out.inv_depth).abs().max().item<double>(), 1e-4) << tag;
    EXPECT_LT((py.at("pose_vec") - out.pose_vec).abs().max().item<double>(), 1e-6) << tag;
    EXPECT_GT(out.pose_vec.select(1, 2).abs().sum().item<double>(), 0.0);
  }
}

// --precision bf16 against an independent implementation of the same casts: bench/model_ref.py with
// torch.cpu.amp.autocast(bfloat16) around each net call and each sequence (norms, ConvLSTM gates and output
// heads in float32).
// Both sides round the same convolution inputs to bfloat16, so they agree with each other far better
// than either agrees with float32; a bf16 path that left out a cast, or added one, would not.
TEST_F(ExportTest, Bf16MatchesPythonAutocast) {
  REQUIRE_PYTHON_TORCH();
  rdvo::testing::TempDir tmp("rdvo-export-bf16");
  ModelConfig c = ModelConfig::Preset("small");
  c.height = 64;
  c.width = 208;
  DepthNet depth(c);
  PoseNet pose(c);
  depth->eval();
  pose->eval();
  const auto images = torch::rand({1, 3, 3, c.height, c.width});
  const auto py = RunModelRef(tmp.path(), "bf16", c, depth, pose, images, "--precision bf16");
  ASSERT_TRUE(py.contains("inv_depth"));
  torch::NoGradGuard no_grad;
  const SequenceOutput fp32 = RunSequence(depth, pose, images);
  SetPrecision(depth, pose, Precision::kBf16);
  const SequenceOutput bf16 = RunSequence(depth, pose, images);
  auto mean_abs = [](const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().mean().item<double>(); };
  const double vs_python = mean_abs(py.at("inv_depth"), bf16.inv_depth);
  const double vs_fp32 = mean_abs(fp32.inv_depth, bf16.inv_depth);
  const double python_vs_fp32 = mean_abs(py.at("inv_depth"), fp32.inv_depth);
  const double pose_vs_python = (py.at("pose_vec") - bf16.pose_vec).abs().max().item<double>();
  const double pose_scale = fp32.pose_vec.abs().max().item<double>();
  std::printf("bf16 inv_depth mean |diff|: rdvo vs Python autocast %.3g, rdvo vs fp32 %.3g, Python vs fp32 %.3g; "
              "pose_vec max |diff| vs Python %.3g (max |pose_vec| %.3g)\n",
              vs_python, vs_fp32, python_vs_fp32, pose_vs_python, pose_scale);
  EXPECT_GT(vs_fp32, 1e-4);  // bf16 ran
  EXPECT_GT(python_vs_fp32, 1e-4);
  // A rounding that flips one bf16 ulp somewhere propagates, so two bf16 implementations differ by a
  // fraction of what separates either from fp32; a missing or extra cast makes that fraction ~1.
  EXPECT_LT(vs_python, 0.5 * vs_fp32);
  EXPECT_LT(pose_vs_python, 0.02 * pose_scale);  // the pose head averages the rounding out
}

// `rdvo export` of a checkpoint: the printed summary, then Python reads the file, reproduces the loaded
// checkpoint's outputs with bench/model_ref.py's nets and writes the dict back bit-identically.
TEST_F(ExportTest, CliExportOfACheckpointRoundTripsThroughPython) {
  REQUIRE_PYTHON_TORCH();
  const std::string bin = rdvo::testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(std::filesystem::exists(bin), "the rdvo binary at " + bin);
  rdvo::testing::TempDir tmp("rdvo-export-cli");
  ModelConfig c = ModelConfig::Preset("tiny");
  c.pose_translation_scale = 1.0;  // the rdvo preset's output scales (distinct t and r scales)
  {
    DepthNet depth(c);
    PoseNet pose(c);
    SaveModel((tmp / "ckpt").string(), c, depth, pose);
  }
  const std::string weights = (tmp / "weights.pt").string();
  const auto r = rdvo::testing::RunCommand(bin + " export --checkpoint " + (tmp / "ckpt").string() + " --out " + weights);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  LoadedModel m = LoadModel((tmp / "ckpt").string());
  size_t tensors = 0;
  for (const torch::nn::Module* net : {static_cast<const torch::nn::Module*>(m.depth.get()),
                                       static_cast<const torch::nn::Module*>(m.pose.get())})
    tensors += net->named_parameters(true).size() + net->named_buffers(true).size();
  EXPECT_NE(r.output.find("wrote " + weights + ": " + std::to_string(tensors) + " tensors; " + ParameterSummary(c)),
            std::string::npos)
      << r.output;

  std::ofstream(tmp / "config.json") << c.ToJson().dump();
  const auto images = torch::rand({1, 4, 3, c.height, c.width});
  {
    c10::Dict<std::string, torch::Tensor> in;
    in.insert("images", images);
    const auto bytes = torch::pickle_save(c10::IValue(in));
    std::ofstream((tmp / "input.pt").string(), std::ios::binary).write(bytes.data(), bytes.size());
  }
  const std::string cmd = std::string(kPython) + " " + (rdvo::testing::SourceDir() / "bench" / "model_ref.py").string() +
                          " --config-json " + (tmp / "config.json").string() + " --check-weights " + weights +
                          " --check-input " + (tmp / "input.pt").string() + " --check-output " +
                          (tmp / "output.pt").string() + " && " + kPython +
                          " -c 'import sys, torch; torch.save(torch.load(sys.argv[1]), sys.argv[2])' " + weights + " " +
                          (tmp / "back.pt").string();
  const auto py = rdvo::testing::RunCommand(cmd);
  ASSERT_EQ(py.exit_code, 0) << cmd << "\n" << py.output;
  const auto out = ReadExported((tmp / "output.pt").string());
  torch::NoGradGuard no_grad;
  const SequenceOutput ref = RunSequence(m.depth, m.pose, images);
  ASSERT_EQ(out.at("inv_depth").sizes(), ref.inv_depth.sizes());
  EXPECT_LT((out.at("inv_depth") - ref.inv_depth).abs().max().item<double>(), 1e-4);
  ASSERT_EQ(out.at("pose_vec").sizes(), ref.pose_vec.sizes());
  EXPECT_LT((out.at("pose_vec") - ref.pose_vec).abs().max().item<double>(), 1e-6);
  EXPECT_GT(ref.pose_vec.narrow(1, 1, 3).abs().sum().item<double>(), 0.0);  // frames after the first move
  // Every tensor Python saved back equals the checkpoint's.
  const auto back = ReadExported((tmp / "back.pt").string());
  const auto cpp = NamedTensors(m.depth, m.pose);
  ASSERT_EQ(back.size(), tensors);
  for (const auto& item : cpp) EXPECT_TRUE(torch::equal(back.at(item.key()), item.value())) << item.key();

  // Refusals: one message, exit 1.
  const auto missing = rdvo::testing::RunCommand(bin + " export --checkpoint " + (tmp / "none").string() + " --out " + weights);
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(missing.output.rfind("rdvo export: ", 0), 0u) << missing.output;
  EXPECT_NE(missing.output.find("is " + (tmp / "none").string() + " a model checkpoint?"), std::string::npos)
      << missing.output;
  const auto no_out = rdvo::testing::RunCommand(bin + " export --checkpoint " + (tmp / "ckpt").string());
  EXPECT_EQ(no_out.exit_code, 1);
  EXPECT_NE(no_out.output.find("--checkpoint DIR and --out FILE are required"), std::string::npos) << no_out.output;
}

}  // namespace
}  // namespace rdvo::model
