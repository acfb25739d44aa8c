// bench/train_step.h: the convolution FLOP count against a count taken from the built modules' own
// weights, and the timed step (validation, determinism of its first-step terms, the profile, the export).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <regex>
#include <tuple>
#include <stdexcept>
#include <string>

#include "bench/train_step.h"
#include "model/depth_net.h"
#include "model/export.h"
#include "model/pose_net.h"
#include "tests/test_util.h"

namespace rdvo::bench {
namespace {

// ceil(n / 2^level): the size after `level` stride-2 convolutions that round up.
int64_t LevelSize(int64_t n, int level) { return (n + (int64_t{1} << level) - 1) >> level; }

// Multiply-adds of one frame, from every 4-d weight of the nets: weight elements x the pixels each weight
// is applied at (a convolution's output pixels; a transposed convolution's input pixels), the pixels read
// off the parameter's name (model/depth_net.h, model/pose_net.h).
double MacsFromWeights(const model::ModelConfig& c) {
  torch::manual_seed(0);
  model::DepthNet depth(c);
  model::PoseNet pose(c);
  const std::regex enc(R"(enc(\d)(_lstm)?\.conv\.weight)"), dec_up(R"(dec(\d)_up\.conv\.weight)"),
      dec(R"(dec(\d)\.conv\.weight)");
  auto pixels = [&](int level) { return static_cast<double>(LevelSize(c.height, level) * LevelSize(c.width, level)); };
  double macs = 0;
  int weights = 0;
  for (const bool is_depth : {true, false}) {
    const auto params = is_depth ? depth->named_parameters() : pose->named_parameters();
    for (const auto& p : params) {
      if (p.value().dim() != 4) continue;
      const std::string& name = p.key();
      std::smatch m;
      double px = -1;
      if (std::regex_match(name, m, enc)) px = pixels(std::stoi(m[1]) + 1);
      else if (is_depth && std::regex_match(name, m, dec_up)) px = pixels(7 - std::stoi(m[1]));  // its input
      else if (is_depth && std::regex_match(name, m, dec)) px = pixels(6 - std::stoi(m[1]));      // the skip's size
      else if (is_depth && name == "out_up.conv.weight") px = pixels(1);                           // its input
      else if (is_depth && (name == "out_dec.conv.weight" || name == "out_conv.weight")) px = pixels(0);
      else if (!is_depth && name == "out_conv.weight") px = pixels(7);
      EXPECT_GT(px, 0) << "no pixel count for " << name;
      macs += static_cast<double>(p.value().numel()) * px;
      ++weights;
    }
  }
  // depth: 7 x (conv + lstm) + 6 x (deconv + conv) + out_up + out_conv (+ out_dec); pose: 7 x 2 + out_conv.
  EXPECT_EQ(weights, 14 + 12 + 2 + (c.depth_head == "official" ? 1 : 0) + 15);
  return macs;
}

TEST(ConvForwardMacs, EqualsTheCountFromTheNetsWeights) {
  for (const auto& [preset, h, w] : {std::tuple<std::string, int, int>{"tiny", 32, 104}, {"tiny", 13, 37},
                                     {"official", 37, 61}, {"small", 64, 208}}) {
    model::ModelConfig c = model::ModelConfig::Preset(preset);
    c.height = h;
    c.width = w;
    if (preset == "official") c.width_mult = 0.25;  // the official pose kernels (7, 5, 3, ...) and depth head
    c.Check();
    SCOPED_TRACE(preset + " " + std::to_string(h) + "x" + std::to_string(w));
    EXPECT_DOUBLE_EQ(ConvForwardMacs(c), MacsFromWeights(c));
  }
}

TEST(ConvForwardMacs, PaperConfigGivesTheDocumentedStepFlops) {
  // BENCHMARKS.md quotes 1226 GFLOP of convolutions per paper T = 10 step: 2 FLOP per multiply-add, x3
  // for forward + backward, fw + bw sequences of 10 frames.
  const model::ModelConfig c = model::ModelConfig::Preset("paper");
  const double macs = ConvForwardMacs(c);
  EXPECT_DOUBLE_EQ(macs, MacsFromWeights(c));
  EXPECT_NEAR(3.0 * 2.0 * macs * 2 * 10 / 1e9, 1226, 1.0);
}

TEST(BenchTrainOptions, MultiViewRdvoReductionBatchOne) {
  const train::TrainOptions o = BenchTrainOptions("paper", "");
  EXPECT_EQ(o.mode, train::TrainMode::kUnsupervised);
  EXPECT_FALSE(o.loss.supervised);
  EXPECT_TRUE(o.loss.reprojection.multi_view);
  EXPECT_EQ(o.batch, 1);
  EXPECT_EQ(o.consecutive_epochs, 0);
  EXPECT_EQ(o.loss.reduction, train::LossReduction::kRdvo);
  EXPECT_TRUE(BenchTrainOptions("paper", "supervised").loss.supervised);
  EXPECT_ANY_THROW(BenchTrainOptions("paper", "sideways"));
  const auto j = LossJson(o);
  EXPECT_EQ(j.at("lr").get<double>(), o.lr);
  EXPECT_EQ(j.at("weights").at("smoothness").get<double>(), o.loss.weights.smoothness);
  EXPECT_EQ(j.at("reprojection").at("multi_view").get<bool>(), true);
}

TEST(TimeTrainStep, ValidatesDeterministicFirstStepProfileAndExport) {
  torch::set_num_threads(1);
  model::ModelConfig c = model::ModelConfig::Preset("tiny");
  const train::TrainOptions o = BenchTrainOptions("paper", "");
  const train::TrainBatch batch = SceneBatch(c, 3, 7);
  ASSERT_EQ(batch.images.size(1), 3);
  ASSERT_EQ(batch.images.size(3), c.height);

  TimeTrainStepOptions bad;
  bad.iters = 0;
  EXPECT_THROW(TimeTrainStep(c, o, batch, bad), std::invalid_argument);
  bad.iters = 1;
  bad.warmup = 0;
  EXPECT_THROW(TimeTrainStep(c, o, batch, bad), std::invalid_argument);
  bad.warmup = 1;
  bad.profile = true;  // without a trace path
  EXPECT_THROW(TimeTrainStep(c, o, batch, bad), std::invalid_argument);

  testing::TempDir dir("train_step");
  TimeTrainStepOptions to;
  to.iters = 3;
  to.warmup = 1;
  to.profile = true;
  to.trace_path = (dir.path() / "trace.json").string();
  to.export_path = (dir.path() / "weights.pt").string();
  const TrainTiming a = TimeTrainStep(c, o, batch, to);
  EXPECT_GT(a.step_ms, 0);
  EXPECT_LE(a.step_ms, a.median_ms);
  EXPECT_GT(a.peak_rss_mb, 0);
  ASSERT_TRUE(a.first_terms.count("total"));
  EXPECT_TRUE(std::isfinite(a.first_terms.at("total")));
  EXPECT_GT(a.first_terms.at("total"), 0);
  // The profile: the trace is parsed and removed; convolutions ran forward and backward in that step.
  EXPECT_FALSE(std::filesystem::exists(to.trace_path));
  ASSERT_FALSE(a.ops.empty());
  bool forward = false, backward = false;
  double self_ms = 0;  // nested ops counted once: the self times of one thread's ops add up to its wall time
  for (const auto& op : a.ops) {
    EXPECT_LE(op.self_us, op.total_us + 1e-6) << op.name;
    self_ms += op.self_us / 1e3;
    forward |= op.name == "aten::convolution" && op.calls > 0;
    backward |= op.name == "aten::convolution_backward" && op.calls > 0;
  }
  EXPECT_TRUE(forward);
  EXPECT_TRUE(backward);
  EXPECT_LE(self_ms, a.profiled_ms);
  EXPECT_GT(ConvMs(a.ops), 0);
  EXPECT_LT(ConvMs(a.ops), a.profiled_ms);
  // The export holds the initial weights (the nets are built from torch::manual_seed(0)).
  const auto exported = model::ReadExported(to.export_path);
  torch::manual_seed(0);
  model::DepthNet depth(c);
  ASSERT_TRUE(exported.contains("depth.enc0.conv.weight"));
  EXPECT_TRUE(torch::equal(exported.at("depth.enc0.conv.weight"), depth->named_parameters()["enc0.conv.weight"]));
  // The same nets and window give the same first-step terms.
  TimeTrainStepOptions again;
  again.iters = 1;
  const TrainTiming b = TimeTrainStep(c, o, batch, again);
  ASSERT_EQ(a.first_terms.size(), b.first_terms.size());
  for (const auto& [k, v] : a.first_terms) EXPECT_EQ(v, b.first_terms.at(k)) << k;
  EXPECT_TRUE(b.ops.empty());
}

}  // namespace
}  // namespace rdvo::bench
