// --precision bf16 (model/precision.h): the autocast guard's state handling, the ISA detection, and what
// the nets do under bf16 — convolutions in bfloat16, everything the header promises in float32 (outputs,
// LSTM states, parameter gradients), outputs and gradients close to fp32's.
#include "model/precision.h"

#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <stdexcept>

#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/sequence.h"

namespace rdvo::model {
namespace {

TEST(PrecisionTest, ParsesAndPrintsBothNames) {
  EXPECT_EQ(ParsePrecision("fp32"), Precision::kFp32);
  EXPECT_EQ(ParsePrecision("bf16"), Precision::kBf16);
  EXPECT_EQ(ToString(ParsePrecision("bf16")), "bf16");
  EXPECT_EQ(ToString(ParsePrecision("fp32")), "fp32");
  try {
    ParsePrecision("fp16");
    FAIL() << "fp16 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("expected fp32 or bf16"), std::string::npos) << e.what();
  }
}

TEST(PrecisionTest, IsaFromTheKernelsCpuFlags) {
  const std::string avx512 = " avx512f avx512dq avx512cd avx512bw avx512vl";
  EXPECT_EQ(Bf16IsaFromCpuFlags(" fpu sse" + avx512 + " avx512_bf16 amx_bf16 amx_tile"), Bf16Isa::kAmx);
  EXPECT_EQ(Bf16IsaFromCpuFlags("fpu" + avx512 + " avx512_bf16 avx512_vnni"), Bf16Isa::kAvx512Bf16);  // Zen 4/5
  EXPECT_EQ(Bf16IsaFromCpuFlags("fpu avx2" + avx512 + " avx512_vnni"), Bf16Isa::kEmulated);  // Skylake-SP
  EXPECT_EQ(Bf16IsaFromCpuFlags("fpu avx2 fma avx512f"), Bf16Isa::kNone);  // no BW/VL/DQ: not avx512_core
  EXPECT_EQ(Bf16IsaFromCpuFlags("fpu avx2 fma"), Bf16Isa::kNone);
  EXPECT_EQ(Bf16IsaFromCpuFlags("xavx512_bf16 amx_bf16x"), Bf16Isa::kNone);  // whole flag names only
  EXPECT_EQ(ToString(Bf16Isa::kAmx), "amx-bf16");
  EXPECT_EQ(ToString(Bf16Isa::kAvx512Bf16), "avx512-bf16");
  EXPECT_EQ(ToString(Bf16Isa::kEmulated), "avx512-emulated");
  EXPECT_EQ(ToString(Bf16Isa::kNone), "none");
}

TEST(PrecisionTest, Bf16WarnsWhereEmulatedAndIsRefusedWhereUnsupported) {
  EXPECT_EQ(CheckPrecision(Precision::kBf16, Bf16Isa::kAmx), "");
  EXPECT_EQ(CheckPrecision(Precision::kBf16, Bf16Isa::kAvx512Bf16), "");
  EXPECT_EQ(CheckPrecision(Precision::kFp32, Bf16Isa::kNone), "");
  EXPECT_NE(CheckPrecision(Precision::kBf16, Bf16Isa::kEmulated).find("2.0x slower than fp32"), std::string::npos);
  try {
    CheckPrecision(Precision::kBf16, Bf16Isa::kNone);
    FAIL() << "bf16 accepted on a CPU without AVX-512";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("use --precision fp32"), std::string::npos) << e.what();
  }
}

TEST(PrecisionTest, GuardSwitchesAutocastAndRestoresIt) {
  const torch::Tensor x = torch::rand({1, 2, 5, 5}), w = torch::rand({3, 2, 3, 3});
  ASSERT_FALSE(at::autocast::is_cpu_enabled());
  {
    const AutocastGuard bf16(Precision::kBf16);
    EXPECT_TRUE(at::autocast::is_cpu_enabled());
    EXPECT_EQ(torch::conv2d(x, w).scalar_type(), torch::kBFloat16);
    EXPECT_EQ(torch::sigmoid(x).scalar_type(), torch::kFloat);  // not on autocast's list: as given
    {
      const AutocastGuard fp32(Precision::kFp32);  // a float32 island inside
      EXPECT_FALSE(at::autocast::is_cpu_enabled());
      EXPECT_EQ(torch::conv2d(x, w).scalar_type(), torch::kFloat);
    }
    EXPECT_TRUE(at::autocast::is_cpu_enabled());
    EXPECT_EQ(at::autocast::get_autocast_cpu_dtype(), at::kBFloat16);
  }
  EXPECT_FALSE(at::autocast::is_cpu_enabled());
  EXPECT_EQ(torch::conv2d(x, w).scalar_type(), torch::kFloat);
  EXPECT_EQ(ToFloat32(torch::ones({2}, torch::kBFloat16)).scalar_type(), torch::kFloat);
}

struct Nets {
  DepthNet depth{nullptr};
  PoseNet pose{nullptr};
};

Nets MakeNets(const ModelConfig& c, Precision p) {
  torch::manual_seed(3);
  Nets n{DepthNet(c), PoseNet(c)};
  SetPrecision(n.depth, n.pose, p);
  return n;
}

// Max |a - b| / max |b|.
double RelMaxDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / b.abs().max().item<double>();
}

TEST(PrecisionTest, Bf16NetsKeepFloat32OutputsStatesAndGradients) {
  torch::set_num_threads(1);
  ModelConfig c = ModelConfig::Preset("tiny");
  torch::manual_seed(11);  // the same frames every run (the printed differences are then reproducible)
  const torch::Tensor images = torch::rand({2, 3, 3, c.height, c.width});
  Nets fp = MakeNets(c, Precision::kFp32), bf = MakeNets(c, Precision::kBf16);
  EXPECT_EQ(bf.depth->precision(), Precision::kBf16);
  const SequenceOutput a = RunSequence(fp.depth, fp.pose, images);
  const SequenceOutput b = RunSequence(bf.depth, bf.pose, images);
  // Float32 out of the nets, whatever ran inside.
  EXPECT_EQ(b.inv_depth.scalar_type(), torch::kFloat);
  EXPECT_EQ(b.pose_vec.scalar_type(), torch::kFloat);
  // Close to fp32 (bf16 has 8 mantissa bits: ~0.4 % per rounding), but not identical (bf16 ran).
  const double d_depth = RelMaxDiff(b.inv_depth, a.inv_depth), d_pose = RelMaxDiff(b.pose_vec, a.pose_vec);
  EXPECT_LT(d_depth, 0.05);
  EXPECT_LT(d_pose, 0.1);
  EXPECT_GT(d_depth, 1e-5) << "bf16 gave fp32's numbers: autocast did not run";
  // The recurrent states stay float32.
  SequenceRunner runner(bf.depth, bf.pose);
  runner.Step(images.select(1, 0));
  runner.Step(images.select(1, 1));
  for (const auto& l : runner.depth_state().levels) {
    EXPECT_EQ(l.h.scalar_type(), torch::kFloat);
    EXPECT_EQ(l.c.scalar_type(), torch::kFloat);
  }
  for (const auto& l : runner.pose_state().levels) EXPECT_EQ(l.c.scalar_type(), torch::kFloat);
  // Gradients: float32 on every parameter, in the direction of fp32's.
  auto grads = [&](Nets& n, const SequenceOutput& o) {
    (o.inv_depth.log().mean() + o.pose_vec.pow(2).sum() * 100).backward();
    std::vector<torch::Tensor> g;
    for (auto* m : {static_cast<torch::nn::Module*>(n.depth.get()), static_cast<torch::nn::Module*>(n.pose.get())})
      for (const auto& p : m->parameters()) {
        EXPECT_TRUE(p.grad().defined());
        if (!p.grad().defined()) continue;
        EXPECT_EQ(p.scalar_type(), torch::kFloat);
        EXPECT_EQ(p.grad().scalar_type(), torch::kFloat);
        g.push_back(p.grad().flatten());
      }
    return torch::cat(g);
  };
  const torch::Tensor ga = grads(fp, a), gb = grads(bf, b);
  ASSERT_EQ(ga.numel(), gb.numel());
  const double cosine = (ga * gb).sum().item<double>() / (ga.norm() * gb.norm()).item<double>();
  std::printf("bf16 vs fp32 (tiny, 3 frames, batch 2): inv_depth max rel %.3g, pose_vec %.3g; gradient cosine %.6f, "
              "max rel %.3g\n", d_depth, d_pose, cosine, RelMaxDiff(gb, ga));
  EXPECT_GT(cosine, 0.99);
  EXPECT_LT(RelMaxDiff(gb, ga), 0.2);
}

TEST(PrecisionTest, OutputHeadsRunInFloat32UnderAnOuterBf16Region) {
  // A caller's autocast region does not reach into an fp32 net: the nets own their precision.
  ModelConfig c = ModelConfig::Preset("tiny");
  Nets fp = MakeNets(c, Precision::kFp32);
  const torch::Tensor frame = torch::rand({1, 3, c.height, c.width});
  torch::NoGradGuard no_grad;
  const torch::Tensor plain = fp.depth->forward(frame).first;
  torch::Tensor inside;
  {
    const AutocastGuard outer(Precision::kBf16);
    inside = fp.depth->forward(frame).first;
  }
  EXPECT_TRUE(torch::equal(plain, inside));
}

}  // namespace
}  // namespace rdvo::model
