// Learning is real, measured against ground truth (issue 13). Short trainings of the `rdvo` preset on
// `rdvo synth` sequences are scored on a held-out sequence rendered from a seed training never saw, with
// the same code as `rdvo bench learn` (bench/learn.h: streaming inference over the whole sequence, Eigen
// depth metrics against the exact depth, KITTI-devkit t_err and ATE against the exact poses); and
// overfitting the real KITTI raw frames in ../shared/data must bring both the photometric error and the
// depth error against their LiDAR depth down by stated factors.
//
// Every threshold keeps a margin of at least 30 % of itself on the value measured on the project machine
// (written next to it), so a different BLAS kernel or CPU does not flip the result, while a model that
// does not learn (the numbers before training) fails. A single short training is chaotic: any change at
// float-rounding level (a kernel's summation order, another CPU or thread count) moves its result by as
// much as a different seed does (BENCHMARKS.md, issue 16, lab notebooks 12-14). So the unsupervised tests
// train three times with the training seeds kSeeds (initialisation, sampling, augmentation; the data stay
// the same) and bound the median over the three, which one unlucky run cannot flip.
#include "bench/learn.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "eval/depth_metrics.h"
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
// a margin of at least 30 % of the threshold (measured <= 0.7 x an upper bound, >= 1.3 x a lower bound),
// on the median over the seeds kSeeds = 1, 2, 3 (per seed in brackets).
// Supervised, 600 steps, seed 1 only (per seed: AbsRel 0.1307, 0.1185, 0.1120; delta 0.828, 0.843, 0.859;
// t_err 4.78, 2.84, 3.51 %). Untrained, on `rdvo bench learn`'s held-out data: AbsRel 0.39, delta 0.31,
// t_err 36 %.
constexpr int64_t kSupSteps = 600;
constexpr double kSupAbsRel = 0.19, kSupA1 = 0.63, kSupTerr = 7.0;
// Unsupervised (flow consistency 0.5, the preset since lab notebook 7), 1500 steps on 16 x 120 frames,
// median-scaled: AbsRel 0.2177 (0.1952, 0.2289, 0.2177), t_err 11.62 % (10.31, 11.62, 22.33); the same
// models untrained: AbsRel 0.4383 / 0.4263 / 0.4433, t_err 24.23 / 30.20 / 27.49 %; ratios trained /
// untrained, median 0.491 (AbsRel) and 0.426 (t_err). Seed 3's odometry barely learns (x 0.81), which is
// why one seed could not carry a bound: with seed 1 alone the t_err moved from 15.42 to 23.53 to 10.31 %
// with float-rounding changes (BENCHMARKS.md issue 16, notebooks 12-14). With the paper's flow-consistency
// weight 0.05 the single-seed test measured AbsRel 0.2953 and t_err 5.35 %: the depth gain costs odometry
// on this data (BENCHMARKS.md).
constexpr int64_t kUnsupSteps = 1500;
constexpr double kUnsupLr = 1e-3;
constexpr double kUnsupAbsRel = 0.31, kUnsupTerr = 22.0, kUnsupAbsRelGain = 0.70, kUnsupTerrGain = 0.91;
// KITTI raw, 300 steps, median of after / before: photometric x 0.462 (0.585, 0.461, 0.462; before 0.1765 -
// 0.1775), LiDAR AbsRel x 0.440 (0.512, 0.440, 0.300; before 0.432 - 0.437).
constexpr int64_t kKittiSteps = 300;
constexpr double kKittiPhotometricFactor = 0.73;
constexpr double kKittiDepthFactor = 0.63;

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
                      double lr, uint64_t seed) {
  model::ModelConfig cfg = model::ModelConfig::Preset("tiny");
  train::TrainOptions o = train::TrainOptions::Preset("rdvo");
  train::TrainOptions::ApplyPresetToModel("rdvo", &cfg);
  o.mode = mode;
  o.max_steps = steps;
  o.lr = lr;
  o.seed = seed;
  o.epochs = 100000;
  o.batch = 2;
  o.quiet = true;
  train::Communicator comm;
  auto source = train::OpenShardSource(shards, cfg.height, cfg.width);
  train::Trainer t(o, cfg, source, nullptr, comm, out);
  return t.Run().last_checkpoint;
}

void Print(const char* what, uint64_t seed, const HeldOutMetrics& m) {
  std::printf("%s, seed %lu: AbsRel %.4f  delta<1.25 %.3f  t_err %.2f %%  r_err %.2f deg/100m  ATE %.2f m  (%ld segments)\n",
              what, static_cast<unsigned long>(seed), m.abs_rel, m.a1, m.t_err, m.r_err, m.ate,
              static_cast<long>(m.segments));
}

constexpr uint64_t kSeeds[] = {1, 2, 3};

TEST_F(LearningTest, SupervisedTinyOnHeldOutSequence) {
  rdvo::testing::TempDir dir("rdvo-learn-sup");
  const LearnData data = PrepareLearnData(SmallData(), (dir / "data").string(), 32, 104);
  // One seed: over seeds 1-3 the supervised results stayed far inside every bound (above), unlike the
  // unsupervised ones, so the other two seeds' 5 min of CI are spent there instead.
  const uint64_t seed = kSeeds[0];
  const std::string ckpt = TrainTiny(data.train_shards, (dir / "run").string(), train::TrainMode::kSupervised,
                                     kSupSteps, 2e-3, seed);
  const HeldOutMetrics m = EvaluateCheckpoint(ckpt, data.test, EvalOptions{});
  Print("supervised tiny", seed, m);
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
  EvalOptions eo;
  eo.median_scaling = true;  // monocular: depth only up to scale
  std::vector<double> abs_rel, t_err, abs_rel_gain, t_err_gain;
  for (const uint64_t seed : kSeeds) {
    const std::string run = (dir / ("run" + std::to_string(seed))).string();
    const std::string ckpt =
        TrainTiny(data.train_shards, run, train::TrainMode::kUnsupervised, kUnsupSteps, kUnsupLr, seed);
    const HeldOutMetrics m = EvaluateCheckpoint(ckpt, data.test, eo);
    Print("unsupervised tiny", seed, m);
    // The same model untrained (1 step at lr 1e-9): refinement from the constant 10 m start already gives
    // some odometry, so the test also asks for a clear gain over it.
    const std::string ckpt0 =
        TrainTiny(data.train_shards, run + "_untrained", train::TrainMode::kUnsupervised, 1, 1e-9, seed);
    const HeldOutMetrics u = EvaluateCheckpoint(ckpt0, data.test, eo);
    Print("unsupervised tiny, untrained", seed, u);
    ASSERT_GT(m.segments, 0) << "the held-out sequence is too short for 100 m segments";
    abs_rel.push_back(m.abs_rel);
    t_err.push_back(m.t_err);
    abs_rel_gain.push_back(m.abs_rel / u.abs_rel);
    t_err_gain.push_back(m.t_err / u.t_err);
  }
  const double med_abs_rel = eval::NumpyMedian(abs_rel), med_abs_rel_gain = eval::NumpyMedian(abs_rel_gain);
  const double med_t_err = eval::NumpyMedian(t_err), med_t_err_gain = eval::NumpyMedian(t_err_gain);
  std::printf("unsupervised tiny, median over the seeds: AbsRel %.4f (x %.3f untrained)  t_err %.2f %% (x %.3f)\n",
              med_abs_rel, med_abs_rel_gain, med_t_err, med_t_err_gain);
  EXPECT_LE(med_abs_rel, kUnsupAbsRel);
  EXPECT_LE(med_t_err, kUnsupTerr);
  EXPECT_LE(med_abs_rel_gain, kUnsupAbsRelGain);
  EXPECT_LE(med_t_err_gain, kUnsupTerrGain);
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
  std::vector<double> photometric_gain, depth_gain;
  for (const uint64_t seed : kSeeds) {
    o.seed = seed;
    train::Trainer t(o, cfg, source, nullptr, comm, (dir / ("run" + std::to_string(seed))).string());
    const auto lo = t.options().loss;
    const auto before = train::Evaluate(t.depth(), t.pose(), *source, lo, cfg.rotation);
    t.Run();
    const auto after = train::Evaluate(t.depth(), t.pose(), *source, lo, cfg.rotation);
    std::printf("KITTI raw (%ld windows), seed %lu: photometric %.4f -> %.4f, LiDAR AbsRel (median-scaled) %.4f -> %.4f\n",
                static_cast<long>(source->size()), static_cast<unsigned long>(seed), before.at("photometric"),
                after.at("photometric"), before.at("abs_rel"), after.at("abs_rel"));
    photometric_gain.push_back(after.at("photometric") / before.at("photometric"));
    depth_gain.push_back(after.at("abs_rel") / before.at("abs_rel"));
  }
  const double med_photometric = eval::NumpyMedian(photometric_gain), med_depth = eval::NumpyMedian(depth_gain);
  std::printf("KITTI raw, median over the seeds: photometric x %.3f, LiDAR AbsRel x %.3f\n", med_photometric, med_depth);
  EXPECT_LE(med_photometric, kKittiPhotometricFactor);
  EXPECT_LE(med_depth, kKittiDepthFactor);
}

}  // namespace
}  // namespace rdvo::bench
