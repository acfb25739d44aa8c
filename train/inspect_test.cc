// `rdvo inspect CKPT` (InspectCheckpoint): the fields it reports for a checkpoint the trainer wrote (3 steps,
// batch 2, hand-set Adam hyper-parameters) and for a model-only checkpoint, against what is known: the
// step count and options the run was given, parameter counts from the layer shapes, the Adam state
// sizes (two moments per parameter element), the last line of metrics.jsonl; JSON and text forms.
#include "train/inspect.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "model/checkpoint.h"
#include "tests/test_util.h"
#include "train/trainer.h"

namespace rdvo::train {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// tiny (width_mult 1/4, GroupNorm) from its layer shapes, as model/summary_test.cc computes them: DepthNet
// 2,605,909 and PoseNet 2,336,118 parameters.
constexpr int64_t kTinyDepth = 2605909, kTinyPose = 2336118;

struct Captured {
  int exit_code;
  std::string out;
};

Captured Inspect(const fs::path& dir, bool as_json) {
  ::testing::internal::CaptureStdout();
  const int rc = InspectCheckpoint(dir.string(), as_json);
  std::fflush(stdout);
  return {rc, ::testing::internal::GetCapturedStdout()};
}

// A constant window (no content needed: only the checkpoint's bookkeeping is inspected).
std::shared_ptr<const WindowSource> Windows(const model::ModelConfig& c, int n) {
  std::vector<TrainWindow> windows;
  for (int i = 0; i < n; ++i)
    windows.push_back({torch::rand({3, 3, c.height, c.width}), torch::tensor({{40.f, 0.f, 52.f}, {0.f, 40.f, 16.f}, {0.f, 0.f, 1.f}}),
                       torch::full({3, 1, c.height, c.width}, 8.0f)});
  return std::make_shared<VectorWindowSource>(std::move(windows));
}

class InspectTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(3);
    ClearStopRequest();
  }
};

TEST_F(InspectTest, TrainerCheckpointFieldsMatchTheRun) {
  rdvo::testing::TempDir out("rdvo-inspect");
  const model::ModelConfig cfg = model::ModelConfig::Preset("tiny");
  TrainOptions o = TrainOptions::Preset("paper");
  o.mode = TrainMode::kSupervised;
  o.loss.supervised = true;
  o.max_steps = 3;
  o.batch = 2;  // 5 windows, 1 rank: 3 steps per epoch, so the run ends at epoch 1, step 0
  o.lr = 3e-4;
  o.beta1 = 0.8;
  o.beta2 = 0.99;
  o.adam_eps = 1e-7;
  o.quiet = true;
  Communicator comm;
  {
    Trainer trainer(o, cfg, Windows(cfg, 5), nullptr, comm, out.path().string());
    const auto s = trainer.Run();
    ASSERT_EQ(s.steps, 3);
  }
  const fs::path ckpt = out.path() / "ckpt-00000003";
  ASSERT_TRUE(fs::exists(ckpt / "optimizer.pt"));
  const json last_step = [&] {
    json last;
    for (const auto& line : rdvo::testing::JsonLines(out.path() / "metrics.jsonl"))
      if (!line.contains("event")) last = line;
    return last;
  }();

  // The run folder (through `latest`) and the checkpoint itself report the same.
  for (const fs::path& target : {ckpt, out.path()}) {
    const Captured r = Inspect(target, true);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    const json j = json::parse(r.out);
    EXPECT_EQ(j["path"], fs::absolute(ckpt).string());
    EXPECT_EQ(j["config"]["model"]["name"], "tiny");
    EXPECT_EQ(j["config"]["train"]["preset"], "paper");
    EXPECT_EQ(j["parameters"]["depth"], kTinyDepth);
    EXPECT_EQ(j["parameters"]["pose"], kTinyPose);
    EXPECT_EQ(j["parameters"]["total"], kTinyDepth + kTinyPose);
    EXPECT_EQ(j["training"]["global_step"], 3);
    EXPECT_EQ(j["training"]["epoch"], 1);
    EXPECT_EQ(j["training"]["step_in_epoch"], 0);
    EXPECT_EQ(j["training"]["skipped_steps"], 0);
    EXPECT_EQ(j["training"]["world"], 1);
    EXPECT_EQ(j["training"]["batch"], 2);
    EXPECT_EQ(j["training"]["accumulate"], 1);
    EXPECT_EQ(j["training"]["global_batch"], 2);
    EXPECT_EQ(j["training"]["epoch_position"], 0);  // the epoch ended with step 3
    EXPECT_EQ(j["training"]["lr_scale"], 1.0);
    // Adam: one state per parameter tensor, two moments per element, 3 steps each.
    const auto& opt = j["optimizer"];
    EXPECT_EQ(opt["type"], "Adam");
    EXPECT_EQ(opt["step"], 3);
    EXPECT_EQ(opt["moment_elements"], 2 * (kTinyDepth + kTinyPose));
    const model::LoadedModel m = model::LoadModel(ckpt.string());
    EXPECT_EQ(opt["param_states"], m.depth->parameters().size() + m.pose->parameters().size());
    EXPECT_DOUBLE_EQ(opt["lr"].get<double>(), 3e-4);
    EXPECT_DOUBLE_EQ(opt["betas"][0].get<double>(), 0.8);
    EXPECT_DOUBLE_EQ(opt["betas"][1].get<double>(), 0.99);
    EXPECT_DOUBLE_EQ(opt["eps"].get<double>(), 1e-7);
    // The last metrics are those of the last step in metrics.jsonl.
    ASSERT_TRUE(j.contains("last_metrics"));
    ASSERT_TRUE(last_step.contains("loss")) << last_step;
    for (const auto& [term, value] : last_step["loss"].items())
      EXPECT_NEAR(j["last_metrics"]["loss"][term].get<double>(), value.get<double>(),
                  1e-6 * (1 + std::abs(value.get<double>())))
          << term << " " << j["last_metrics"];
  }

  const Captured text = Inspect(ckpt, false);
  ASSERT_EQ(text.exit_code, 0);
  for (const std::string& line :
       {"checkpoint " + fs::absolute(ckpt).string() + "\n", std::string("model: tiny  32x104  width_mult 0.25  norm group"),
        std::string("parameters: depth 2605909  pose 2336118  total 4942027\n"),
        std::string("training: epoch 1  global step 3  skipped steps 0\n"),
        std::string("world size 1  global batch 2 (world 1 x batch 2 x accumulate 1)\n"),
        std::string("position in epoch 1: 0 of 5 windows done\n"),
        std::string("optimizer: {")})
    EXPECT_NE(text.out.find(line), std::string::npos) << "'" << line << "' not in:\n" << text.out;
}

TEST_F(InspectTest, ModelOnlyCheckpointHasNoTrainingOrOptimizer) {
  rdvo::testing::TempDir dir("rdvo-inspect-model");
  model::ModelConfig cfg = model::ModelConfig::Preset("tiny");
  cfg.width_mult = 0.125;  // 4, 8, 16, 32, 32, 32, 64 encoder channels
  model::SaveModel(dir.path().string(), cfg, model::DepthNet(cfg), model::PoseNet(cfg));
  const Captured r = Inspect(dir.path(), true);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const json j = json::parse(r.out);
  EXPECT_FALSE(j.contains("training"));
  EXPECT_FALSE(j.contains("optimizer"));
  EXPECT_FALSE(j.contains("last_metrics"));
  EXPECT_EQ(j["config"]["model"]["width_mult"], 0.125);
  // Hand count at width_mult 1/8 (conv k*k*in*out + 2*out of GroupNorm; ConvLSTM 9*(in+h)*4h + 4h):
  // DepthNet 652,291, PoseNet 584,862 (see model/summary_test.cc for the layer list).
  EXPECT_EQ(j["parameters"]["depth"], 652291);
  EXPECT_EQ(j["parameters"]["pose"], 584862);
  const Captured text = Inspect(dir.path(), false);
  EXPECT_NE(text.out.find("optimizer: none (model-only checkpoint)"), std::string::npos) << text.out;
  EXPECT_EQ(text.out.find("training:"), std::string::npos) << text.out;

  // A checkpoint whose tensors do not fit its config: exit 1 (one message on stderr, nothing on stdout).
  model::ModelConfig other = cfg;
  other.width_mult = 0.25;
  std::ofstream(dir / "config.json") << json{{"model", other.ToJson()}}.dump();
  const Captured bad = Inspect(dir.path(), true);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_EQ(bad.out, "");
}

}  // namespace
}  // namespace rdvo::train
