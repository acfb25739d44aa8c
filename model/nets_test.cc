#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/sequence.h"
#include "model/summary.h"

namespace rdvo::model {
namespace {

class NetsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(0);
  }
};

ModelConfig Sized(const std::string& preset, int h, int w) {
  ModelConfig c = ModelConfig::Preset(preset);
  c.height = h;
  c.width = w;
  // Narrow the big presets so the test stays fast; the topology is unchanged.
  if (preset == "paper" || preset == "official") c.width_mult = 0.125;
  return c;
}

// The tiny nets, randomly initialised, in eval mode.
struct EvalNets {
  ModelConfig config;
  DepthNet depth;
  PoseNet pose;
};
EvalNets TinyEvalNets() {
  const ModelConfig c = ModelConfig::Preset("tiny");
  EvalNets n{c, DepthNet(c), PoseNet(c)};
  n.depth->eval();
  n.pose->eval();
  return n;
}

void ExpectValidOutputs(const ModelConfig& c, const SequenceOutput& out, int64_t B, int64_t T) {
  ASSERT_EQ(out.inv_depth.sizes(), (std::vector<int64_t>{B, T, 1, c.height, c.width})) << c.name;
  ASSERT_EQ(out.pose_vec.sizes(), (std::vector<int64_t>{B, T, 6})) << c.name;
  EXPECT_GT(out.inv_depth.min().item<double>(), c.inv_depth_min) << c.name;
  EXPECT_LT(out.inv_depth.max().item<double>(), c.inv_depth_scale + c.inv_depth_min) << c.name;
  EXPECT_TRUE(torch::isfinite(out.pose_vec).all().item<bool>()) << c.name;
  EXPECT_DOUBLE_EQ(out.pose_vec.select(1, 0).abs().sum().item<double>(), 0.0) << "first pose = identity";
  if (T > 1) {
    EXPECT_GT(out.pose_vec.select(1, 1).abs().sum().item<double>(), 0.0) << c.name;
  }
}

TEST_F(NetsTest, DepthInitAndTranslationScale) {
  ModelConfig c = ModelConfig::Preset("tiny");
  c.depth_init = 10.0;
  DepthNet depth(c);
  depth->eval();
  torch::NoGradGuard no_grad;
  // The output conv's weights are small at initialisation, so every pixel starts near the chosen depth
  // (LibTorch's default bias would give xi ~ 5, i.e. 0.2 m).
  const auto xi = depth->forward(torch::rand({2, 3, c.height, c.width})).first;
  const auto z = 1.0 / xi;
  EXPECT_NEAR(z.median().item<double>(), 10.0, 2.5);
  const double inside = ((z > 4.0).logical_and(z < 25.0)).to(torch::kDouble).mean().item<double>();
  EXPECT_GT(inside, 0.9) << "share of pixels starting between 4 and 25 m";
  // Translation and rotation scales act on their own halves of the same raw output.
  ModelConfig a = ModelConfig::Preset("tiny"), b = a;
  b.pose_translation_scale = 1.0;
  torch::manual_seed(4);
  PoseNet pa(a);
  torch::manual_seed(4);
  PoseNet pb(b);
  const auto f = torch::rand({1, 3, a.height, a.width});
  const auto d = torch::rand({1, 1, a.height, a.width});
  const auto va = pa->forward(f, d).first, vb = pb->forward(f, d).first;
  EXPECT_TRUE(torch::allclose(vb.narrow(1, 0, 3), va.narrow(1, 0, 3) * 100.0, 1e-5, 1e-7));
  EXPECT_TRUE(torch::equal(vb.narrow(1, 3, 3), va.narrow(1, 3, 3)));
}

TEST_F(NetsTest, ShapesForEveryConfigAndSize) {
  const std::vector<std::pair<int, int>> sizes = {{128, 416}, {64, 208}, {32, 104}, {120, 400}, {37, 101}};
  for (const auto& preset : ModelConfig::PresetNames()) {
    for (const auto& [h, w] : sizes) {
      const ModelConfig c = Sized(preset, h, w);
      DepthNet depth(c);
      PoseNet pose(c);
      depth->eval();
      pose->eval();
      torch::NoGradGuard no_grad;
      const auto images = torch::rand({2, 2, 3, h, w});
      SCOPED_TRACE(preset + " " + std::to_string(h) + "x" + std::to_string(w));
      ExpectValidOutputs(c, RunSequence(depth, pose, images), 2, 2);
    }
  }
}

TEST_F(NetsTest, TrainModeShapesAndBatchNormAtOneByOne) {
  // Training-mode forward with the preset norms at the preset sizes (B = 1 -> batch 2 fw+bw).
  for (const auto& preset : {"small", "tiny"}) {
    const ModelConfig c = ModelConfig::Preset(preset);
    DepthNet depth(c);
    PoseNet pose(c);
    const auto out = RunForwardBackward(depth, pose, torch::rand({1, 2, 3, c.height, c.width}));
    ExpectValidOutputs(c, out.forward, 1, 2);
    ExpectValidOutputs(c, out.backward, 1, 2);
  }
  // Why tiny uses GroupNorm: train-mode BatchNorm with batch 1 at the 1x1 deepest level throws.
  ModelConfig bn = ModelConfig::Preset("tiny");
  bn.norm = NormType::kBatch;
  DepthNet depth(bn);
  EXPECT_THROW(depth->forward(torch::rand({1, 3, 32, 104})), c10::Error);
  // ...while batch 2 (forward + reversed sequence) works.
  EXPECT_EQ(depth->forward(torch::rand({2, 3, 32, 104})).first.size(0), 2);
}

TEST_F(NetsTest, StateIsRealRecurrence) {
  auto [c, depth, pose] = TinyEvalNets();
  torch::NoGradGuard no_grad;
  const auto f0 = torch::rand({1, 3, c.height, c.width});
  const auto f1 = torch::rand({1, 3, c.height, c.width});
  auto [xi0, ds0] = depth->forward(f0);
  auto [p0, ps0] = pose->forward(f0, xi0);
  ASSERT_EQ(ds0.levels.size(), 7u);
  ASSERT_EQ(ps0.levels.size(), 7u);
  for (int l = 0; l < 7; ++l) {
    EXPECT_GT(ds0.levels[l].h.abs().sum().item<double>(), 0.0) << "depth level " << l;
    EXPECT_GT(ds0.levels[l].c.abs().sum().item<double>(), 0.0) << "depth level " << l;
    EXPECT_GT(ps0.levels[l].h.abs().sum().item<double>(), 0.0) << "pose level " << l;
  }
  // Feeding the state changes the outputs.
  auto [xi1_state, ds1] = depth->forward(f1, ds0);
  auto [xi1_fresh, ds1_fresh] = depth->forward(f1);
  EXPECT_GT((xi1_state - xi1_fresh).abs().max().item<double>(), 1e-6);
  auto [p1_state, ps1] = pose->forward(f1, xi1_state, ps0);
  auto [p1_fresh, ps1_fresh] = pose->forward(f1, xi1_state);
  EXPECT_GT((p1_state - p1_fresh).abs().max().item<double>(), 1e-9);
  // An explicit zero state is the same as no state, up to float rounding: without a state the ConvLSTMs
  // skip the h half of their gate convolution (conv_lstm.cc), which only multiplies zeros.
  RecurrentState zeros_d, zeros_p;
  for (const auto& s : ds0.levels) zeros_d.levels.push_back({torch::zeros_like(s.h), torch::zeros_like(s.c)});
  for (const auto& s : ps0.levels) zeros_p.levels.push_back({torch::zeros_like(s.h), torch::zeros_like(s.c)});
  EXPECT_LT((depth->forward(f1, zeros_d).first - xi1_fresh).abs().max().item<double>(), 1e-5);
  EXPECT_LT((pose->forward(f1, xi1_state, zeros_p).first - p1_fresh).abs().max().item<double>(), 1e-8);
  // Wrong state shapes are rejected.
  EXPECT_THROW(depth->forward(torch::rand({2, 3, c.height, c.width}), ds0), c10::Error);
}

TEST_F(NetsTest, SequenceEqualsFrameByFrame) {
  for (const auto& preset : {"tiny", "paper"}) {
    ModelConfig c = Sized(preset, 32, 104);
    DepthNet depth(c);
    PoseNet pose(c);
    depth->eval();
    pose->eval();
    torch::NoGradGuard no_grad;
    const auto images = torch::rand({2, 10, 3, c.height, c.width});
    const SequenceOutput seq = RunSequence(depth, pose, images);
    DepthState ds;
    PoseState ps;
    for (int t = 0; t < 10; ++t) {
      const auto frame = images.select(1, t);
      auto [xi, ds_next] = depth->forward(frame, ds);
      auto [p, ps_next] = pose->forward(frame, xi, ps);
      ds = ds_next;
      ps = ps_next;
      EXPECT_TRUE(torch::equal(seq.inv_depth.select(1, t), xi)) << preset << " frame " << t;
      if (t > 0) {
        EXPECT_TRUE(torch::equal(seq.pose_vec.select(1, t), p)) << preset << " frame " << t;
      }
    }
    // The streaming runner matches too, and Reset() starts over.
    SequenceRunner runner(depth, pose);
    for (int t = 0; t < 10; ++t) {
      const auto out = runner.Step(images.select(1, t));
      EXPECT_TRUE(torch::equal(out.inv_depth, seq.inv_depth.select(1, t)));
      EXPECT_TRUE(torch::equal(out.pose_vec, seq.pose_vec.select(1, t)));
    }
    EXPECT_EQ(runner.frames_seen(), 10);
    runner.Reset();
    EXPECT_TRUE(torch::equal(runner.Step(images.select(1, 0)).inv_depth, seq.inv_depth.select(1, 0)));
  }
}

// The bounded-context runner against its definition: frame t's output is a fresh SequenceRunner's output
// for frame t after frames t-context+1 .. t-1 (an independent run, one window at a time).
TEST_F(NetsTest, ContextRunnerEqualsFreshWindowsEndingAtEachFrame) {
  auto [c, depth, pose] = TinyEvalNets();
  torch::NoGradGuard no_grad;
  const int64_t T = 8;
  const auto images = torch::rand({1, T, 3, c.height, c.width});
  for (int64_t context : {1, 2, 3, 5}) {
    ContextRunner windowed(depth, pose, context);
    EXPECT_EQ(windowed.history(), 0);
    for (int64_t t = 0; t < T; ++t) {
      const auto out = windowed.Step(images.select(1, t));
      const int64_t begin = std::max<int64_t>(0, t - context + 1);
      const SequenceOutput ref = RunSequence(depth, pose, images.narrow(1, begin, t - begin + 1));
      const auto ref_xi = ref.inv_depth.select(1, t - begin), ref_p = ref.pose_vec.select(1, t - begin);
      ASSERT_EQ(out.inv_depth.sizes(), ref_xi.sizes());
      // Relative: an explicit zero state and an empty one agree up to float rounding (conv_lstm.h).
      EXPECT_LT(((out.inv_depth - ref_xi).abs() / ref_xi.abs()).max().item<double>(), 1e-5)
          << "context " << context << " t " << t;
      EXPECT_LT((out.pose_vec - ref_p).abs().max().item<double>(), 1e-6) << "context " << context << " t " << t;
      // The oldest open window after frame t: the one that started at max(0, t - context + 2).
      EXPECT_EQ(windowed.history(), std::min<int64_t>(t + 1, context - 1)) << "context " << context << " t " << t;
    }
  }
  // The windows matter: after 8 frames, a 2-frame context differs from the unbounded stream ...
  ContextRunner bounded(depth, pose, 2), unbounded(depth, pose, 0);
  SequenceRunner stream(depth, pose);
  torch::Tensor a, b, s;
  for (int64_t t = 0; t < T; ++t) {
    a = bounded.Step(images.select(1, t)).inv_depth;
    b = unbounded.Step(images.select(1, t)).inv_depth;
    s = stream.Step(images.select(1, t)).inv_depth;
  }
  EXPECT_GT(((a - s).abs() / s.abs()).max().item<double>(), 1e-3);
  // ... and context 0 is the unbounded stream.
  EXPECT_TRUE(torch::equal(b, s));
  EXPECT_EQ(unbounded.history(), T);
  // Reset() starts over.
  bounded.Reset();
  EXPECT_EQ(bounded.history(), 0);
  EXPECT_LT((bounded.Step(images.select(1, 0)).inv_depth - RunSequence(depth, pose, images.narrow(1, 0, 1)).inv_depth.select(1, 0))
                .abs().max().item<double>(), 1e-5);
}

TEST_F(NetsTest, ForwardBackwardHalvesMatchSeparateRuns) {
  auto [c, depth, pose] = TinyEvalNets();
  torch::NoGradGuard no_grad;
  const auto images = torch::rand({2, 4, 3, c.height, c.width});
  const auto fb = RunForwardBackward(depth, pose, images);
  const auto fw = RunSequence(depth, pose, images);
  const auto bw = RunSequence(depth, pose, images.flip({1}));
  EXPECT_LT((fb.forward.inv_depth - fw.inv_depth).abs().max().item<double>(), 1e-5);
  EXPECT_LT((fb.forward.pose_vec - fw.pose_vec).abs().max().item<double>(), 1e-7);
  EXPECT_LT((fb.backward.inv_depth - bw.inv_depth).abs().max().item<double>(), 1e-5);
  EXPECT_LT((fb.backward.pose_vec - bw.pose_vec).abs().max().item<double>(), 1e-7);
  // The backward half really is the reversed sequence: it differs from the forward half.
  EXPECT_GT((fb.backward.inv_depth.select(1, 0) - fb.forward.inv_depth.select(1, 0)).abs().max().item<double>(),
            1e-6);
}

// Builds the paper nets once: parameter counts, then one full-size forward.
TEST_F(NetsTest, PaperParameterCountsAndFullSizeForward) {
  const ModelConfig c = ModelConfig::Preset("paper");
  DepthNet depth(c);
  PoseNet pose(c);
  const ParameterCounts paper = CountModelParameters(depth, pose);
  // Independent estimate in the issue: DepthNet ~41.7 M, PoseNet ~37.3 M. The exact counts of every
  // preset are checked against a hand count from the layer shapes in model/summary_test.cc.
  EXPECT_NEAR(paper.depth / 1e6, 41.7, 0.1);
  EXPECT_NEAR(paper.pose / 1e6, 37.3, 0.1);
  std::printf("%s\n", ParameterSummary(c).c_str());
  const ParameterCounts tiny = CountModelParameters(ModelConfig::Preset("tiny"));
  EXPECT_LT(tiny.depth, paper.depth / 10);
  EXPECT_GT(tiny.depth, paper.depth / 20);

  depth->eval();
  pose->eval();
  torch::NoGradGuard no_grad;
  const auto t0 = std::chrono::steady_clock::now();
  const auto out = RunSequence(depth, pose, torch::rand({1, 2, 3, 128, 416}));
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ExpectValidOutputs(c, out, 1, 2);
  std::printf("paper 128x416, 2 frames, 1 thread: %.2f s\n", s);
}

}  // namespace
}  // namespace rdvo::model
