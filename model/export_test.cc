// Python interop: Debian's python3-torch must read the export with identical values, and
// bench/model_ref.py (the Python version of the same nets) must reproduce rdvo's outputs from it.
#include "model/export.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>
#include <map>
#include <sstream>

#include "model/sequence.h"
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
  for (const std::string preset : {"tiny", "official"}) {
    ModelConfig c = ModelConfig::Preset(preset);
    c.height = 37;  // odd size exercises the crop path in both implementations
    c.width = 101;
    if (preset == "official") c.width_mult = 0.125;
    DepthNet depth(c);
    PoseNet pose(c);
    depth->eval();
    pose->eval();
    const std::string weights = (tmp / (preset + "_weights.pt")).string();
    const std::string config = (tmp / (preset + "_config.json")).string();
    const std::string input = (tmp / (preset + "_input.pt")).string();
    const std::string output = (tmp / (preset + "_output.pt")).string();
    ExportForPython(weights, depth, pose);
    std::ofstream(config) << c.ToJson().dump();
    const auto images = torch::rand({1, 3, 3, c.height, c.width});
    {
      c10::Dict<std::string, torch::Tensor> in;
      in.insert("images", images);
      const auto bytes = torch::pickle_save(c10::IValue(in));
      std::ofstream(input, std::ios::binary).write(bytes.data(), bytes.size());
    }
    const std::string cmd = std::string(kPython) + " " + (rdvo::testing::SourceDir() / "bench" / "model_ref.py").string() + " --config-json " + config +
                            " --check-weights " + weights + " --check-input " + input + " --check-output " + output;
    const auto r = rdvo::testing::RunCommand(cmd);
    ASSERT_EQ(r.exit_code, 0) << cmd << "\n" << r.output;
    const auto py = ReadExported(output);
    torch::NoGradGuard no_grad;
    const SequenceOutput out = RunSequence(depth, pose, images);
    EXPECT_EQ(py.at("inv_depth").sizes(), out.inv_depth.sizes());
    EXPECT_LT((py.at("inv_depth") - out.inv_depth).abs().max().item<double>(), 1e-4) << preset;
    EXPECT_LT((py.at("pose_vec") - out.pose_vec).abs().max().item<double>(), 1e-6) << preset;
    EXPECT_GT(out.pose_vec.select(1, 2).abs().sum().item<double>(), 0.0);
  }
}

}  // namespace
}  // namespace rdvo::model
