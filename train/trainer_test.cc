// The trainer as one process (options and presets: train_options_test.cc): sampler sharding, checkpoint contents, exact resume, refused
// config mismatch, signal checkpoints and skipped non-finite steps.
#include "train/trainer.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <vector>

#include "model/checkpoint.h"
#include "model/sequence.h"
#include "tests/test_util.h"
#include "train/checkpoint_dir.h"
#include "train/test_scene.h"

namespace rdvo::train {
namespace {
namespace fs = std::filesystem;

class TrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    ClearStopRequest();
  }
  static model::ModelConfig Tiny() { return model::ModelConfig::Preset("tiny"); }
  static std::shared_ptr<const WindowSource> Data(int n, uint64_t seed = 11, int frames = 3) {
    testing::SceneOptions so;
    so.frames = frames;
    so.height = Tiny().height;
    so.width = Tiny().width;
    return std::make_shared<VectorWindowSource>(testing::SceneWindows(so, n, seed));
  }
  static TrainOptions Options(int64_t max_steps) {
    TrainOptions o = TrainOptions::Preset("paper");
    o.max_steps = max_steps;
    o.consecutive_epochs = 1;  // the curriculum switches inside these short runs
    o.quiet = true;
    o.lr = 1e-3;
    return o;
  }
};

// Records which windows were read, in order (the prefetch thread calls Get).
class RecordingSource : public WindowSource {
 public:
  explicit RecordingSource(std::shared_ptr<const WindowSource> inner) : inner_(std::move(inner)) {}
  int64_t size() const override { return inner_->size(); }
  TrainWindow Get(int64_t index) const override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      reads_.push_back(index);
    }
    return inner_->Get(index);
  }
  std::vector<int64_t> reads() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return reads_;
  }

 private:
  std::shared_ptr<const WindowSource> inner_;
  mutable std::mutex mutex_;
  mutable std::vector<int64_t> reads_;
};

// The trainer reads the windows pipeline::DistributedSampler gives this rank, batch by batch, in step
// order, across an epoch boundary and after a resume (the prefetch queue restarts at the position).
TEST_F(TrainerTest, ReadsTheSamplersBatchesInStepOrder) {
  auto data = std::make_shared<RecordingSource>(Data(5));
  rdvo::testing::TempDir dir("rdvo-train-sampler");
  Communicator comm;
  TrainOptions o = Options(4);
  o.batch = 2;  // 5 windows, 1 rank, batch 2: 3 steps per epoch, the last one wraps around
  Trainer t(o, Tiny(), data, nullptr, comm, dir.path().string());
  t.Run();
  pipeline::DistributedSampler sampler(5, 0, 1, o.seed, o.shuffle);
  std::vector<int64_t> expected;
  for (int epoch = 0; epoch < 2; ++epoch) {
    sampler.SetEpoch(epoch);
    for (int64_t step = 0; step < sampler.StepsPerEpoch(2); ++step)
      for (int64_t i : sampler.BatchIndices(step, 2)) expected.push_back(i);
  }
  expected.resize(8);  // 4 steps x 2 windows
  const auto reads = data->reads();
  ASSERT_GE(reads.size(), 8u + 1u);  // + Get(0) in the constructor
  EXPECT_EQ(std::vector<int64_t>(reads.begin() + 1, reads.begin() + 9), expected);
  EXPECT_NE(sampler.Permutation(0), sampler.Permutation(1));  // epochs are shuffled differently
}

TEST_F(TrainerTest, CheckpointHoldsEverythingAndResumeIsBitIdentical) {
  const auto data = Data(3);
  rdvo::testing::TempDir a("rdvo-train-a"), b("rdvo-train-b");
  Communicator comm;
  // 4 steps straight (3 windows per epoch: crosses an epoch and the curriculum switch).
  Trainer straight(Options(4), Tiny(), data, nullptr, comm, a.path().string());
  const auto s = straight.Run();
  EXPECT_EQ(s.steps, 4);
  // 2 steps, checkpoint, a new trainer resumes from the out dir, 2 more.
  {
    Trainer first(Options(2), Tiny(), data, nullptr, comm, b.path().string());
    const auto s1 = first.Run();
    EXPECT_EQ(s1.steps, 2);
    EXPECT_FALSE(torch::equal(first.FlatState(), straight.FlatState()));
  }
  const fs::path ck = b.path() / "ckpt-00000002";
  for (const char* f : {"model.pt", "config.json", "optimizer.pt", "trainer_state.json"})
    EXPECT_TRUE(fs::exists(ck / f)) << f;
  std::ifstream latest(b.path() / "latest");
  std::string name;
  latest >> name;
  EXPECT_EQ(name, "ckpt-00000002");
  const auto state = nlohmann::json::parse(std::ifstream(ck / "trainer_state.json"));
  EXPECT_EQ(state.at("global_step").get<int64_t>(), 2);
  EXPECT_EQ(state.at("sampler").at("position").get<int64_t>(), 2);
  EXPECT_EQ(state.at("sampler").at("dataset_size").get<int64_t>(), 3);
  EXPECT_FALSE(state.at("rng").at("torch_cpu").get<std::string>().empty());
  const auto config = nlohmann::json::parse(std::ifstream(ck / "config.json"));
  EXPECT_TRUE(config.contains("model"));
  EXPECT_EQ(config.at("train").at("preset").get<std::string>(), "paper");
  int lines = 0;
  nlohmann::json last;
  std::ifstream metrics(b.path() / "metrics.jsonl");
  for (std::string line; std::getline(metrics, line);) {
    last = nlohmann::json::parse(line);
    if (last.contains("event")) continue;
    EXPECT_TRUE(last.at("loss").contains("reprojection"));
    ++lines;
  }
  EXPECT_EQ(lines, 2);
  // The run's end is recorded as the last line: where and with which checkpoint.
  EXPECT_EQ(last.value("event", ""), "finished") << last;
  EXPECT_EQ(last.value("step", -1), 2);
  EXPECT_EQ(last.value("checkpoint", ""), ck.string());

  Trainer resumed(Options(4), Tiny(), data, nullptr, comm, b.path().string(), b.path().string());
  EXPECT_EQ(resumed.global_step(), 2);
  const auto s2 = resumed.Run();
  EXPECT_EQ(s2.steps, 4);
  EXPECT_EQ(s2.history.size(), 2u);
  EXPECT_TRUE(torch::equal(resumed.FlatState(), straight.FlatState()))
      << "max diff " << (resumed.FlatState() - straight.FlatState()).abs().max().item<double>();
}

// --precision bf16 resumes bit-identically too (autocast's casts are deterministic), logs its precision
// and the CPU's bf16 ISA, and does train in bf16: the weights differ from an fp32 run's.
TEST_F(TrainerTest, Bf16ResumesBitIdenticallyAndLogsItsPrecision) {
  const auto data = Data(3);
  rdvo::testing::TempDir a("rdvo-train-bf16-a"), b("rdvo-train-bf16-b"), c("rdvo-train-fp32");
  Communicator comm;
  TrainOptions o = Options(3);
  o.precision = model::Precision::kBf16;
  Trainer straight(o, Tiny(), data, nullptr, comm, a.path().string());
  straight.Run();
  Trainer fp32(Options(3), Tiny(), data, nullptr, comm, c.path().string());
  fp32.Run();
  const double gap = (straight.FlatState() - fp32.FlatState()).abs().max().item<double>();
  EXPECT_GT(gap, 0.0) << "bf16 trained the same weights as fp32: autocast did not run";
  {
    TrainOptions o2 = o;
    o2.max_steps = 1;
    Trainer first(o2, Tiny(), data, nullptr, comm, b.path().string());
    first.Run();
  }
  const auto config = nlohmann::json::parse(std::ifstream(b.path() / "ckpt-00000001" / "config.json"));
  EXPECT_EQ(config.at("train").at("precision").get<std::string>(), "bf16");
  Trainer resumed(o, Tiny(), data, nullptr, comm, b.path().string(), b.path().string());
  resumed.Run();
  EXPECT_TRUE(torch::equal(resumed.FlatState(), straight.FlatState()))
      << "max diff " << (resumed.FlatState() - straight.FlatState()).abs().max().item<double>();
  std::ifstream metrics(a.path() / "metrics.jsonl");
  int steps = 0;
  for (std::string line; std::getline(metrics, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("event")) continue;
    ++steps;
    EXPECT_EQ(j.value("precision", ""), "bf16") << line;
    EXPECT_EQ(j.value("bf16_isa", ""), model::ToString(model::DetectBf16Isa())) << line;
  }
  EXPECT_EQ(steps, 3);
}

// The `official` preset's options (released reductions, soft and occlusion masks, the self-warp on the
// pose net's own frame-0 output, supervised) resume bit-identically too, and log the released entries.
// TensorBoard events, with a depth preview every step (the depth net in eval mode on rank 0's first
// frame), change nothing of the run: the weights equal a run without them bit for bit.
TEST_F(TrainerTest, TensorBoardPreviewsChangeNothing) {
  const auto data = Data(3);
  rdvo::testing::TempDir a("rdvo-train-tb-off"), b("rdvo-train-tb-on");
  Communicator comm;
  TrainOptions off = Options(4);
  off.tensorboard = false;
  TrainOptions on = Options(4);
  on.tensorboard = true;
  on.tb_image_every = 1;
  Trainer without(off, Tiny(), data, nullptr, comm, a.path().string());
  without.Run();
  Trainer with(on, Tiny(), data, nullptr, comm, b.path().string());
  with.Run();
  EXPECT_TRUE(torch::equal(without.FlatState(), with.FlatState()));
  EXPECT_TRUE(with.depth()->is_training());
  auto event_files = [](const fs::path& dir) {
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().filename().string().rfind("events.out.tfevents.", 0) == 0) files.push_back(e.path());
    return files;
  };
  EXPECT_TRUE(event_files(a.path()).empty());
  const auto files = event_files(b.path());
  ASSERT_EQ(files.size(), 1u);
  EXPECT_GT(fs::file_size(files[0]), 4 * 1000u);  // 4 PNG previews and 4 steps of scalars
}

TEST_F(TrainerTest, OfficialPresetResumesBitIdentically) {
  const auto data = Data(3);
  rdvo::testing::TempDir a("rdvo-train-oa"), b("rdvo-train-ob");
  Communicator comm;
  auto options = [](int64_t steps) {
    TrainOptions o = TrainOptions::Preset("official");
    o.max_steps = steps;
    o.batch = 1;
    o.quiet = true;
    o.lr = 1e-3;
    return o;
  };
  Trainer straight(options(4), Tiny(), data, nullptr, comm, a.path().string());
  straight.Run();
  { Trainer(options(2), Tiny(), data, nullptr, comm, b.path().string()).Run(); }
  Trainer resumed(options(4), Tiny(), data, nullptr, comm, b.path().string(), b.path().string());
  resumed.Run();
  EXPECT_TRUE(torch::equal(resumed.FlatState(), straight.FlatState()))
      << "max diff " << (resumed.FlatState() - straight.FlatState()).abs().max().item<double>();
  std::ifstream metrics(b.path() / "metrics.jsonl");
  int lines = 0;
  for (std::string line; std::getline(metrics, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("event")) continue;
    for (const char* key : {"pose_fw", "mask_bw", "consist_fw", "depth_fw", "grad_bw", "total"})
      EXPECT_TRUE(j.at("loss").contains(key)) << key << " in " << line;
    EXPECT_GT(j.at("loss").at("pose_fw").get<double>(), 0.0);
    ++lines;
  }
  EXPECT_GE(lines, 2);
}

// Exact resume with every augmentation on (colour jitter, flip, scale-and-crop): a window's augmentation
// is a function of (seed, epoch, window index) only, so 2 + resume + 2 steps == 4 steps, bit for bit;
// and it is applied (the weights differ from those of the same run without it).
TEST_F(TrainerTest, ResumeIsBitIdenticalWithAugmentation) {
  const auto data = Data(3);
  rdvo::testing::TempDir a("rdvo-train-aug-a"), b("rdvo-train-aug-b"), c("rdvo-train-aug-c");
  Communicator comm;
  auto augmented = [](int64_t steps) {
    TrainOptions o = Options(steps);
    o.augment.color_jitter = true;
    o.augment.flip_probability = 0.5;
    o.augment.scale_crop = true;
    return o;
  };
  Trainer straight(augmented(4), Tiny(), data, nullptr, comm, a.path().string());
  straight.Run();
  Trainer plain(Options(4), Tiny(), data, nullptr, comm, c.path().string());
  plain.Run();
  EXPECT_FALSE(torch::equal(plain.FlatState(), straight.FlatState()));
  Trainer(augmented(2), Tiny(), data, nullptr, comm, b.path().string()).Run();
  // Recorded in the checkpoint's config.json and read back.
  const auto config = nlohmann::json::parse(std::ifstream(b.path() / "ckpt-00000002" / "config.json"));
  const auto back = TrainOptions::FromJson(config.at("train"));
  EXPECT_TRUE(back.augment.color_jitter);
  EXPECT_DOUBLE_EQ(back.augment.flip_probability, 0.5);
  EXPECT_TRUE(back.augment.scale_crop);
  Trainer resumed(augmented(4), Tiny(), data, nullptr, comm, b.path().string(), b.path().string());
  resumed.Run();
  EXPECT_TRUE(torch::equal(resumed.FlatState(), straight.FlatState()))
      << "max diff " << (resumed.FlatState() - straight.FlatState()).abs().max().item<double>();
}

TEST_F(TrainerTest, ResumeRefusesAMismatchedModelConfig) {
  const auto data = Data(2);
  rdvo::testing::TempDir dir("rdvo-train-cfg");
  Communicator comm;
  Trainer(Options(1), Tiny(), data, nullptr, comm, dir.path().string()).Run();
  auto other = Tiny();
  other.inv_depth_scale = 5.0;
  try {
    Trainer t(Options(2), other, data, nullptr, comm, dir.path().string(), dir.path().string());
    FAIL() << "a mismatched config was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("--resume"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Trainer(Options(2), Tiny(), data, nullptr, comm, dir.path().string(), (dir / "nothing").string()),
               std::runtime_error);
}

// --val-data: every val_every steps rank 0 appends the held-out depth metrics to metrics.jsonl, and
// the checkpoint's last_metrics carries the newest; validation leaves the nets in training mode.
TEST_F(TrainerTest, ValidationMetricsEveryKSteps) {
  const auto data = Data(2);
  const auto val = Data(1, /*seed=*/99);
  rdvo::testing::TempDir dir("rdvo-train-val");
  Communicator comm;
  TrainOptions o = Options(4);
  o.val_every = 2;
  Trainer t(o, Tiny(), data, val, comm, dir.path().string());
  const auto summary = t.Run();
  EXPECT_TRUE(t.depth()->is_training());
  EXPECT_TRUE(t.pose()->is_training());
  std::vector<int64_t> val_steps;
  std::ifstream metrics(dir.path() / "metrics.jsonl");
  nlohmann::json last;
  for (std::string line; std::getline(metrics, line);) {
    const auto j = nlohmann::json::parse(line);
    if (!j.contains("val")) continue;
    val_steps.push_back(j.at("step").get<int64_t>());
    for (const char* key : {"photometric", "depth_l1", "abs_rel", "a1"}) {
      ASSERT_TRUE(j["val"].contains(key)) << key << " missing in " << line;
      EXPECT_TRUE(std::isfinite(j["val"][key].get<double>())) << line;
    }
    last = j["val"];
  }
  EXPECT_EQ(val_steps, (std::vector<int64_t>{2, 4}));
  // The logged depth_l1 by hand: per held-out window, the mean |xi - 1/Z| over the GT pixels of the
  // final nets in eval mode, averaged over windows. The same number on the training windows differs.
  auto by_hand = [&](const WindowSource& source) {
    torch::NoGradGuard no_grad;
    t.depth()->eval();
    t.pose()->eval();
    double sum = 0;
    for (int64_t i = 0; i < source.size(); ++i) {
      const TrainBatch b = MakeBatch({source.Get(i)});
      const auto xi = model::RunSequence(t.depth(), t.pose(), b.images).inv_depth;
      const auto valid = b.depth > 0;
      sum += (xi - 1.0 / b.depth.clamp_min(1e-6)).abs().masked_select(valid).mean().item<double>();
    }
    t.depth()->train();
    t.pose()->train();
    return sum / static_cast<double>(source.size());
  };
  const double val_l1 = by_hand(*val);
  EXPECT_NEAR(last["depth_l1"].get<double>(), val_l1, 1e-5 * val_l1);
  EXPECT_GT(std::abs(by_hand(*data) - val_l1), 20 * 1e-5 * val_l1);  // 0.1 % apart, 20x the tolerance
  // The held-out numbers are those of the held-out windows, not of the training ones.
  const auto on_val = Evaluate(t.depth(), t.pose(), *val, t.options().loss, Tiny().rotation);
  EXPECT_NEAR(last["depth_l1"].get<double>(), on_val.at("depth_l1"), 1e-9);
  const auto state = nlohmann::json::parse(std::ifstream(fs::path(summary.last_checkpoint) / "trainer_state.json"));
  EXPECT_NEAR(state["last_metrics"]["val"]["depth_l1"].get<double>(), on_val.at("depth_l1"), 1e-9);
}

// SIGUSR1 (Slurm via train.sbatch) and SIGINT (Ctrl-C) are stop signals like SIGTERM: checkpoint after
// the step, then exit; metrics.jsonl names the signal.
TEST_F(TrainerTest, StopSignalCheckpointsAndExits) {
  const auto data = Data(2);
  for (const auto& [sig, name] : std::vector<std::pair<int, std::string>>{{SIGUSR1, "SIGUSR1"}, {SIGINT, "SIGINT"}}) {
    SCOPED_TRACE(name);
    rdvo::testing::TempDir dir("rdvo-train-sig");
    Communicator comm;
    InstallStopSignalHandlers();
    Trainer t(Options(50), Tiny(), data, nullptr, comm, dir.path().string());
    std::raise(sig);
    const auto s = t.Run();
    ClearStopRequest();
    EXPECT_TRUE(s.stopped_by_signal);
    EXPECT_EQ(s.steps, 1);
    EXPECT_EQ(ResolveCheckpoint(dir.path().string()), (dir.path() / "ckpt-00000001").string());
    EXPECT_EQ(rdvo::testing::LastJsonLine(dir.path() / "metrics.jsonl").value("signal", ""), name);
  }
}

// Pressing Ctrl-C again while the checkpoint is written: the default action, at once.
TEST_F(TrainerTest, ASecondSigintEndsTheProcess) {
  EXPECT_EXIT(
      {
        InstallStopSignalHandlers();
        std::raise(SIGINT);
        std::raise(SIGINT);
        std::exit(0);
      },
      ::testing::KilledBySignal(SIGINT), "");
}

// The `ckpt-N` dirs of an out dir, sorted.
std::vector<std::string> CheckpointDirs(const fs::path& out) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(out))
    if (e.path().filename().string().rfind("ckpt-", 0) == 0) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// --ckpt-minutes (here: due after every step) and --keep-checkpoints 2: a checkpoint after each step,
// only the newest two remain, `latest` names the last; with both off, only the final one is written.
TEST_F(TrainerTest, TimedCheckpointsAndRetention) {
  const auto data = Data(4);
  rdvo::testing::TempDir dir("rdvo-train-timed");
  Communicator comm;
  TrainOptions o = Options(4);
  o.ckpt_minutes = 1e-9;
  o.keep_checkpoints = 2;
  Trainer t(o, Tiny(), data, nullptr, comm, (dir.path() / "a").string());
  const auto s = t.Run();
  EXPECT_EQ(s.steps, 4);
  EXPECT_EQ(CheckpointDirs(dir.path() / "a"), (std::vector<std::string>{"ckpt-00000003", "ckpt-00000004"}));
  EXPECT_EQ(ResolveCheckpoint((dir.path() / "a").string()), (dir.path() / "a" / "ckpt-00000004").string());
  // The options are part of the checkpoint and read back.
  const auto state = nlohmann::json::parse(std::ifstream(dir.path() / "a" / "ckpt-00000004" / "trainer_state.json"));
  EXPECT_EQ(state["config"]["train"]["keep_checkpoints"].get<int>(), 2);
  // metrics.jsonl records each periodic checkpoint and its cost; the final one after step 4 is the
  // periodic one (not written twice).
  int events = 0;
  for (const auto& j : rdvo::testing::JsonLines(dir.path() / "a" / "metrics.jsonl")) {
    if (j.value("event", "") != "checkpoint") continue;
    ++events;
    EXPECT_EQ(j.value("reason", ""), "ckpt_minutes") << j;
    EXPECT_EQ(j.value("step", -1), events) << j;
    EXPECT_GE(j.value("checkpoint_seconds", -1.0), 0.0) << j;
  }
  EXPECT_EQ(events, 4);
  const auto last = rdvo::testing::LastJsonLine(dir.path() / "a" / "metrics.jsonl");
  EXPECT_EQ(last.value("event", ""), "finished") << last;
  EXPECT_EQ(last.value("checkpoint_seconds", -1.0), 0.0) << last;

  o.ckpt_minutes = 0;
  o.keep_checkpoints = 0;
  Trainer u(o, Tiny(), data, nullptr, comm, (dir.path() / "b").string());
  u.Run();
  EXPECT_EQ(CheckpointDirs(dir.path() / "b"), (std::vector<std::string>{"ckpt-00000004"}));
}

TEST_F(TrainerTest, NonFiniteLossSkipsTheStep) {
  auto windows = testing::SceneWindows(testing::SceneOptions{}, 1, 3);
  windows[0].images[1][0][5][5] = std::nanf("");
  auto data = std::make_shared<VectorWindowSource>(windows);
  rdvo::testing::TempDir dir("rdvo-train-nan");
  Communicator comm;
  Trainer t(Options(2), Tiny(), data, nullptr, comm, dir.path().string());
  const auto before = t.FlatState();
  const auto log = t.Step();
  EXPECT_TRUE(log.skipped);
  EXPECT_TRUE(torch::equal(t.FlatState(), before));
  const auto s = t.Run();
  EXPECT_EQ(s.skipped_steps, 2);
}

}  // namespace
}  // namespace rdvo::train
