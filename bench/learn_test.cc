// Learning is real, measured against ground truth (issue 13). Short trainings of the `rdvo` preset on
// `rdvo synth` sequences are scored on a held-out sequence rendered from a seed training never saw, with
// the same code as `rdvo bench learn` (bench/learn.h: streaming inference over the whole sequence, Eigen
// depth metrics against the exact depth, KITTI-devkit t_err and ATE against the exact poses); and
// overfitting the real KITTI raw frames in ../shared/data must bring both the photometric error and the
// depth error against their LiDAR depth down by stated factors.
//
// Every threshold keeps a margin of at least 30 % of itself on the value measured on the project machine
// (written next to it), so a different BLAS kernel or CPU does not flip the result, while a model that
// does not learn (the numbers before training) fails.
#include "bench/learn.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <memory>

#include "model/config.h"
#include "preprocess/preprocess.h"
#include "tests/test_util.h"
#include "train/comm.h"
#include "train/shard_source.h"
#include "train/trainer.h"

namespace rdvo::bench {
namespace {
namespace fs = std::filesystem;

class LearningTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(2); }
};

// Measured on the project machine (AMD EPYC, AVX-512; 2 threads) and the thresholds derived from them with
// a margin of at least 30 % of the threshold (measured <= 0.7 x an upper bound, >= 1.3 x a lower bound).
// Supervised, 600 steps: AbsRel 0.1315, delta 0.830, t_err 4.47 % (untrained, on `rdvo bench learn`'s
// held-out data: AbsRel 0.39, delta 0.31, t_err 36 %); 0.1307, 0.828, 4.78 % since the shared convolutions'
// one weight gradient per sequence (model/shared_weight_conv.h).
constexpr int64_t kSupSteps = 600;
constexpr double kSupAbsRel = 0.19, kSupA1 = 0.63, kSupTerr = 6.5;
// Unsupervised (flow consistency 0.5, the preset since lab notebook 7), 1500 steps on 16 x 120 frames:
// median-scaled AbsRel 0.1975, delta 0.667, t_err 15.42 %; the same model untrained: AbsRel 0.4383,
// t_err 24.23 % (ratios 0.451 and 0.636). With the paper's flow-consistency weight 0.05 the same test
// measured AbsRel 0.2953 and t_err 5.35 %: the depth gain costs odometry on this data (BENCHMARKS.md).
// Since the shared convolutions' one weight gradient per sequence: AbsRel 0.1952, t_err 10.31 %. The t_err
// moves by several points with any float-rounding change (15.42, 23.53 with RDVO_LSTM_GATES=fused, 10.31;
// BENCHMARKS.md issue 16, notebook 13): the bound is inside that spread.
constexpr int64_t kUnsupSteps = 1500;
constexpr double kUnsupLr = 1e-3;
constexpr double kUnsupAbsRel = 0.28, kUnsupTerr = 22.0, kUnsupAbsRelGain = 0.65, kUnsupTerrGain = 0.91;
// KITTI raw, 300 steps: photometric 0.1768 -> 0.0905 (x 0.512), LiDAR AbsRel 0.4368 -> 0.1785 (x 0.409)
// (flow consistency 0.05 measured x 0.437 and x 0.307); since the shared convolutions' one weight gradient
// per sequence 0.1034 (x 0.585) and 0.2235 (x 0.512): closer to the bounds, by float rounding alone.
constexpr int64_t kKittiSteps = 300;
constexpr double kKittiPhotometricFactor = 0.73;
constexpr double kKittiDepthFactor = 0.59;

LearnDataOptions SmallData() {
  LearnDataOptions d;
  d.train_sequences = 8;
  d.train_frames = 80;
  d.test_sequences = 1;
  d.test_frames = 220;
  d.seed = 300;
  d.test_seed = 9000;  // 1.05 m per frame: 220 frames give 100 m segments for t_err
  d.synth_height = 64;
  d.synth_width = 208;
  d.jobs = 2;
  d.seq_len = 3;  // the demo's short-schedule windows
  return d;
}

// Trains `tiny` with the rdvo preset in this process (batch 2 = the demo's 2 ranks x 1 window) and
// returns the last checkpoint.
std::string TrainTiny(const std::string& shards, const std::string& out, train::TrainMode mode, int64_t steps,
                      double lr) {
  model::ModelConfig cfg = model::ModelConfig::Preset("tiny");
  train::TrainOptions o = train::TrainOptions::Preset("rdvo");
  train::TrainOptions::ApplyPresetToModel("rdvo", &cfg);
  o.mode = mode;
  o.max_steps = steps;
  o.lr = lr;
  o.epochs = 100000;
  o.batch = 2;
  o.quiet = true;
  train::Communicator comm;
  auto source = train::OpenShardSource(shards, cfg.height, cfg.width);
  train::Trainer t(o, cfg, source, nullptr, comm, out);
  return t.Run().last_checkpoint;
}

void Print(const char* what, const HeldOutMetrics& m) {
  std::printf("%s: AbsRel %.4f  delta<1.25 %.3f  t_err %.2f %%  r_err %.2f deg/100m  ATE %.2f m  (%ld segments)\n",
              what, m.abs_rel, m.a1, m.t_err, m.r_err, m.ate, static_cast<long>(m.segments));
}

TEST_F(LearningTest, SupervisedTinyOnHeldOutSequence) {
  rdvo::testing::TempDir dir("rdvo-learn-sup");
  const LearnData data = PrepareLearnData(SmallData(), (dir / "data").string(), 32, 104);
  const std::string ckpt = TrainTiny(data.train_shards, (dir / "run").string(), train::TrainMode::kSupervised, kSupSteps, 2e-3);
  const HeldOutMetrics m = EvaluateCheckpoint(ckpt, data.test, EvalOptions{});
  Print("supervised tiny", m);
  ASSERT_GT(m.segments, 0) << "the held-out sequence is too short for 100 m segments";
  EXPECT_LE(m.abs_rel, kSupAbsRel);
  EXPECT_GE(m.a1, kSupA1);
  EXPECT_LE(m.t_err, kSupTerr);
}

TEST_F(LearningTest, UnsupervisedTinyOnHeldOutSequence) {
  rdvo::testing::TempDir dir("rdvo-learn-unsup");
  // Three times the supervised test's data: with 8 x 80 frames and 1000 steps the odometry gained only 14 %
  // over the untrained model's (t_err 20.8 vs 24.2 %).
  LearnDataOptions d = SmallData();
  d.train_sequences = 16;
  d.train_frames = 120;
  d.seed = 100;
  const LearnData data = PrepareLearnData(d, (dir / "data").string(), 32, 104);
  const std::string ckpt =
      TrainTiny(data.train_shards, (dir / "run").string(), train::TrainMode::kUnsupervised, kUnsupSteps, kUnsupLr);
  EvalOptions eo;
  eo.median_scaling = true;  // monocular: depth only up to scale
  const HeldOutMetrics m = EvaluateCheckpoint(ckpt, data.test, eo);
  Print("unsupervised tiny", m);
  // The same model untrained (1 step at lr 1e-9): refinement from the constant 10 m start already gives
  // some odometry, so the test also asks for a clear gain over it.
  const std::string ckpt0 =
      TrainTiny(data.train_shards, (dir / "run0").string(), train::TrainMode::kUnsupervised, 1, 1e-9);
  const HeldOutMetrics u = EvaluateCheckpoint(ckpt0, data.test, eo);
  Print("unsupervised tiny, untrained", u);
  ASSERT_GT(m.segments, 0) << "the held-out sequence is too short for 100 m segments";
  EXPECT_LE(m.abs_rel, kUnsupAbsRel);
  EXPECT_LE(m.t_err, kUnsupTerr);
  EXPECT_LE(m.abs_rel, kUnsupAbsRelGain * u.abs_rel);
  EXPECT_LE(m.t_err, kUnsupTerrGain * u.t_err);
}

// Overfitting the 7 real KITTI raw frames of ../shared/data (drive 0023, left camera, PackNet's projected
// LiDAR depth): unsupervised `rdvo` training on their 3-frame windows must lower both the consecutive-view
// photometric error and the median-scaled AbsRel against the LiDAR depth of the same frames.
TEST_F(LearningTest, OverfittingRealKittiRawLowersPhotometricAndLidarDepthError) {
  RDVO_REQUIRE_SHARED_DATA(data);
  rdvo::testing::TempDir dir("rdvo-learn-kitti");
  preprocess::PreprocessOptions p;
  p.kitti_raw = (data / "kitti_raw_tiny").string();
  p.depth_source = "npz";
  p.seq_len = 3;
  p.height = 32;
  p.width = 104;
  p.out_dir = (dir / "shards").string();
  p.progress = false;
  preprocess::RunPreprocess(p);
  model::ModelConfig cfg = model::ModelConfig::Preset("tiny");
  train::TrainOptions o = train::TrainOptions::Preset("rdvo");
  train::TrainOptions::ApplyPresetToModel("rdvo", &cfg);
  o.mode = train::TrainMode::kUnsupervised;
  o.max_steps = kKittiSteps;
  o.epochs = 100000;
  o.quiet = true;
  train::Communicator comm;
  auto source = train::OpenShardSource(p.out_dir, cfg.height, cfg.width);
  ASSERT_GE(source->size(), 4);
  train::Trainer t(o, cfg, source, nullptr, comm, (dir / "run").string());
  const auto lo = t.options().loss;
  const auto before = train::Evaluate(t.depth(), t.pose(), *source, lo, cfg.rotation);
  t.Run();
  const auto after = train::Evaluate(t.depth(), t.pose(), *source, lo, cfg.rotation);
  std::printf("KITTI raw (%ld windows): photometric %.4f -> %.4f, LiDAR AbsRel (median-scaled) %.4f -> %.4f\n",
              static_cast<long>(source->size()), before.at("photometric"), after.at("photometric"),
              before.at("abs_rel"), after.at("abs_rel"));
  EXPECT_LE(after.at("photometric"), kKittiPhotometricFactor * before.at("photometric"));
  EXPECT_LE(after.at("abs_rel"), kKittiDepthFactor * before.at("abs_rel"));
}

}  // namespace
}  // namespace rdvo::bench
