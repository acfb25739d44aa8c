// Data-parallel training under mpirun -np 2 (1 thread per rank): the averaged gradient of 2 ranks x 1
// window equals 1 rank x the same 2 windows (also with augmentation), and parameters stay bit-identical
// across ranks. The transport entries (train/CMakeLists.txt) also run the first case over shared memory,
// TCP and between network namespaces, and compare the allreduced gradients of those runs.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <torch/torch.h>

#include "model/config.h"
#include "model/sequence.h"
#include "tests/test_util.h"
#include "train/checkpoint_dir.h"
#include "train/comm.h"
#include "train/test_scene.h"
#include "train/trainer.h"

namespace rdvo::train {
namespace {

model::ModelConfig Tiny() { return model::ModelConfig::Preset("tiny"); }  // GroupNorm: per-sample, exact

// An out dir for a multi-rank run: made by rank 0 (which writes the checkpoints) and removed there at
// the end of the scope; its path is known to every rank.
class SharedTempDir {
 public:
  SharedTempDir(const Communicator& comm, const std::string& tag) {
    if (comm.is_root()) {
      dir_ = std::make_unique<rdvo::testing::TempDir>(tag);
      path_ = dir_->path().string();
    }
    comm.BroadcastString(path_);
  }
  const std::string& path() const { return path_; }

 private:
  std::unique_ptr<rdvo::testing::TempDir> dir_;
  std::string path_;
};

std::vector<TrainWindow> Windows(int n, uint64_t seed) {
  testing::SceneOptions so;
  so.height = Tiny().height;
  so.width = Tiny().width;
  so.frames = 3;
  return testing::SceneWindows(so, n, seed);
}

struct DistributedGradient {
  torch::Tensor flat;  // the allreduced gradient, every parameter flattened in named order (float64)
  double allreduce_seconds = 0;
};

// With augmentation, window k is AugmentWindow(raw[k], augment, seed 5, epoch 0, index k) on whichever
// rank computes it: each rank augments its own window for the distributed gradient (after seeding the
// global generator differently per rank), every rank augments both for the reference.
// With model::Precision::kBf16 the convolutions of both sides run in bfloat16: oneDNN's bf16 kernels may
// block a batch of 1 and of 2 differently, so the two gradients agree to bf16's accuracy (tolerance 1e-2
// relative) rather than float32's (1e-5).
void CheckGradientOf2RanksEquals1RankWith2Windows(const pipeline::AugmentOptions& augment,
                                                 DistributedGradient* out = nullptr,
                                                 model::Precision precision = model::Precision::kFp32) {
  Communicator comm;
  ASSERT_EQ(comm.world(), 2);
  ASSERT_EQ(Tiny().norm, model::NormType::kGroup);
  const auto raw = Windows(2, 21);
  auto window = [&](int k) { return AugmentWindow(raw[k], augment, 5, 0, k); };
  LossOptions lo = TrainOptions::Preset("paper").loss;
  lo.reprojection.multi_view = true;
  // Distributed: each rank one window, one fused allreduce.
  torch::manual_seed(100 + comm.rank());
  const TrainWindow mine = window(comm.rank());
  torch::manual_seed(3);
  model::DepthNet depth(Tiny());
  model::PoseNet pose(Tiny());
  model::SetPrecision(depth, pose, precision);
  comm.BroadcastModule(*depth);
  comm.BroadcastModule(*pose);
  auto loss = TrainingLoss(depth, pose, MakeBatch({mine}), lo, Tiny().rotation);
  loss.total.backward();
  auto state = GradientSynchronizer::CollectState({depth.ptr().get(), pose.ptr().get()});
  GradientSynchronizer sync(state.first, state.second, 1, comm);
  const auto r = sync.Synchronize({loss.total.item<double>()}, false, false);
  ASSERT_FALSE(r.skip);
  std::vector<torch::Tensor> dist;
  for (auto& p : state.first) dist.push_back(p.grad().reshape({-1}));
  const auto g_dist = torch::cat(dist).to(torch::kDouble);

  // Reference on every rank: one process, both windows in one batch.
  const std::vector<TrainWindow> windows = {window(0), window(1)};
  torch::manual_seed(3);
  model::DepthNet depth1(Tiny());
  model::PoseNet pose1(Tiny());
  model::SetPrecision(depth1, pose1, precision);
  auto loss1 = TrainingLoss(depth1, pose1, MakeBatch(windows), lo, Tiny().rotation);
  loss1.total.backward();
  std::vector<torch::Tensor> ref;
  for (auto* m : {static_cast<torch::nn::Module*>(depth1.get()), static_cast<torch::nn::Module*>(pose1.get())})
    for (auto& p : m->named_parameters(true))
      if (p.value().requires_grad()) ref.push_back(p.value().grad().reshape({-1}));
  const auto g_ref = torch::cat(ref).to(torch::kDouble);
  ASSERT_EQ(g_ref.numel(), g_dist.numel());
  const double rel = (g_dist - g_ref).norm().item<double>() / g_ref.norm().item<double>();
  const double tolerance = precision == model::Precision::kBf16 ? 1e-2 : 1e-5;
  if (comm.is_root())
    std::printf("relative gradient difference (2 ranks x 1 vs 1 rank x 2 windows, %s): %.3g\n",
                model::ToString(precision).c_str(), rel);
  EXPECT_LT(rel, tolerance) << "relative gradient difference " << rel;
  EXPECT_GT(g_ref.norm().item<double>(), 0.0);
  EXPECT_NEAR(r.scalars[0], loss1.total.item<double>(), tolerance * std::abs(loss1.total.item<double>()));
  if (out != nullptr) *out = {g_dist, r.allreduce_seconds};
}

// The transport entries: RDVO_TEST_GRADIENT_OUT (the shared-memory entry) saves rank 0's allreduced
// gradient; RDVO_TEST_GRADIENT_REF (TCP, network namespaces) compares this run's with the saved one. Two
// ranks' sum does not depend on the transport (a + b = b + a, the same inputs on every run), so the runs
// are expected bit-identical; the relative tolerance of 1e-6 only admits a reduction that rounds
// differently (the 1-rank comparison above allows 1e-5).
void CompareWithOtherTransportRun(const Communicator& comm, const torch::Tensor& g) {
  const char* save = std::getenv("RDVO_TEST_GRADIENT_OUT");
  const char* ref = std::getenv("RDVO_TEST_GRADIENT_REF");
  if (!comm.is_root() || (save == nullptr && ref == nullptr)) return;
  const torch::Tensor flat = g.contiguous();
  const int64_t n = flat.numel();
  if (save != nullptr) {
    std::ofstream f(save, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(&n), sizeof(n));
    f.write(reinterpret_cast<const char*>(flat.data_ptr<double>()), static_cast<std::streamsize>(n * sizeof(double)));
    ASSERT_TRUE(f.good()) << "cannot write " << save;
  }
  if (ref != nullptr) {
    std::ifstream f(ref, std::ios::binary);
    ASSERT_TRUE(f.good()) << "no gradient of the shared-memory run at " << ref << " (ctest runs that entry first)";
    int64_t m = 0;
    f.read(reinterpret_cast<char*>(&m), sizeof(m));
    ASSERT_EQ(m, n) << ref;
    torch::Tensor other = torch::empty({n}, torch::kDouble);
    f.read(reinterpret_cast<char*>(other.data_ptr<double>()), static_cast<std::streamsize>(n * sizeof(double)));
    ASSERT_TRUE(f.good()) << ref << " is truncated";
    const double max_abs = (flat - other).abs().max().item<double>();
    const double rel = (flat - other).norm().item<double>() / other.norm().item<double>();
    std::printf("allreduced gradient vs the shared-memory run's: max |difference| %.3g, relative %.3g%s\n", max_abs, rel,
                torch::equal(flat, other) ? " (bit-identical)" : "");
    EXPECT_LT(rel, 1e-6) << "the allreduced gradient differs from the shared-memory run's (" << ref << ")";
  }
}

TEST(TrainerMpi, GradientOf2RanksEquals1RankWith2Windows) {
  DistributedGradient g;
  CheckGradientOf2RanksEquals1RankWith2Windows({}, &g);
  ASSERT_TRUE(g.flat.defined());
  Communicator comm;
  if (comm.is_root())
    std::printf("allreduce of the step's fused buffer (gradient of %lld values, buffers, flags): %.3f ms\n",
                static_cast<long long>(g.flat.numel()), g.allreduce_seconds * 1e3);
  RecordProperty("gradient_allreduce_us", static_cast<int>(g.allreduce_seconds * 1e6));
  CompareWithOtherTransportRun(comm, g.flat);
}

TEST(TrainerMpi, GradientOf2RanksEquals1RankWith2WindowsInBf16) {
  DistributedGradient g;
  CheckGradientOf2RanksEquals1RankWith2Windows({}, &g, model::Precision::kBf16);
  ASSERT_TRUE(g.flat.defined());
}

TEST(TrainerMpi, GradientOf2RanksEquals1RankWith2WindowsWithAugmentation) {
  pipeline::AugmentOptions all;
  all.color_jitter = true;
  all.flip_probability = 0.5;
  all.scale_crop = true;
  CheckGradientOf2RanksEquals1RankWith2Windows(all);
}

// A window's augmentation does not depend on the rank that reads it: bit-identical on both ranks.
TEST(TrainerMpi, AugmentationIsTheSameOnEveryRank) {
  Communicator comm;
  pipeline::AugmentOptions all;
  all.color_jitter = true;
  all.flip_probability = 0.5;
  all.scale_crop = true;
  const auto raw = Windows(4, 51);
  torch::manual_seed(7 + comm.rank());
  std::vector<torch::Tensor> parts;
  for (int k = 0; k < 4; ++k) {
    const TrainWindow a = AugmentWindow(raw[k], all, 5, 3, 10 + k);
    for (const auto& t : {a.images, a.depth, a.K}) parts.push_back(t.reshape({-1}));
  }
  auto mine = torch::cat(parts).contiguous();
  auto root = mine.clone();
  comm.Broadcast(root, 0);
  EXPECT_TRUE(torch::equal(mine, root)) << "rank " << comm.rank();
  EXPECT_FALSE(torch::equal(AugmentWindow(raw[0], all, 5, 3, 10).images, raw[0].images));
}

TEST(TrainerMpi, ParametersAndBuffersBitIdenticalAfterSteps) {
  Communicator comm;
  auto data = std::make_shared<VectorWindowSource>(Windows(4, 31));
  for (const char* norm : {"group", "batch"}) {
    auto cfg = Tiny();
    cfg.norm = model::ParseNormType(norm);
    if (cfg.norm == model::NormType::kBatch) {
      cfg.height = 64;  // training BatchNorm needs more than one value per channel at the deepest level
      cfg.width = 208;
      testing::SceneOptions so;
      so.height = 64;
      so.width = 208;
      so.frames = 2;
      data = std::make_shared<VectorWindowSource>(testing::SceneWindows(so, 4, 31));
    }
    const SharedTempDir dir(comm, "rdvo-mpi");
    const std::string& out = dir.path();
    TrainOptions o = TrainOptions::Preset("paper");
    o.max_steps = 2;
    o.quiet = true;
    o.lr = 1e-3;
    o.seed = 100 + comm.rank();  // different local seeds: rank 0's broadcast must win
    Trainer t(o, cfg, data, nullptr, comm, out);
    const auto s = t.Run();
    EXPECT_EQ(s.steps, 2);
    auto mine = t.FlatState().contiguous();
    auto root = mine.clone();
    comm.Broadcast(root, 0);
    EXPECT_TRUE(torch::equal(mine, root)) << norm << ": rank " << comm.rank() << " differs by "
                                          << (mine - root).abs().max().item<double>();
    comm.Barrier();
  }
}

// A stop signal that reaches one rank just after the allreduce of step 2 (RDVO_TEST_SIGNAL_AT): every
// rank must stop together after step 3, whose allreduce carries it. Acting on the local flag at once
// (the bug this guards) sends rank 1 into the checkpoint's collectives while rank 0 runs step 3: a
// deadlock (ended by the watchdog below) or mismatched allreduces.
TEST(TrainerMpi, StopSignalOnOneRankAfterTheAllreduceStopsEveryRankTogether) {
  Communicator comm;
  ASSERT_EQ(comm.world(), 2);
  SetCollectiveTimeout(60.0 * rdvo::testing::TimeoutScale());
  auto data = std::make_shared<VectorWindowSource>(Windows(4, 41));
  const SharedTempDir dir(comm, "rdvo-mpi-stop");
  const std::string& out = dir.path();
  TrainOptions o = TrainOptions::Preset("paper");
  o.max_steps = 8;
  o.quiet = true;
  setenv("RDVO_TEST_SIGNAL_AT", "after-sync:2", 1);
  setenv("RDVO_TEST_HOOK_RANK", "1", 1);
  InstallStopSignalHandlers();
  Trainer t(o, Tiny(), data, nullptr, comm, out);
  const auto s = t.Run();
  unsetenv("RDVO_TEST_SIGNAL_AT");
  unsetenv("RDVO_TEST_HOOK_RANK");
  ClearStopRequest();
  SetCollectiveTimeout(0);
  EXPECT_TRUE(s.stopped_by_signal) << "rank " << comm.rank();
  EXPECT_EQ(s.steps, 3) << "rank " << comm.rank();
  auto mine = t.FlatState().contiguous();
  auto root = mine.clone();
  comm.Broadcast(root, 0);
  EXPECT_TRUE(torch::equal(mine, root)) << "rank " << comm.rank();
  if (comm.is_root()) {
    EXPECT_EQ(ResolveCheckpoint(out), (std::filesystem::path(out) / "ckpt-00000003").string());
    const nlohmann::json last = rdvo::testing::LastJsonLine(std::filesystem::path(out) / "metrics.jsonl");
    EXPECT_EQ(last.value("event", ""), "stopped") << last;
    EXPECT_EQ(last.value("signal", ""), "another rank's") << last;  // rank 0 never had the signal
    EXPECT_EQ(last.value("step", -1), 3) << last;
  }
  comm.Barrier();
}

// --ckpt-minutes: rank 0's clock decides and the step's allreduce carries the decision, so every
// rank checkpoints after the same steps even when the ranks' own clocks (here: their options) disagree.
// Acting on a local timer would send one rank into the checkpoint's collectives alone (a deadlock).
TEST(TrainerMpi, TimedCheckpointsAreAgreedByEveryRank) {
  Communicator comm;
  ASSERT_EQ(comm.world(), 2);
  SetCollectiveTimeout(60.0 * rdvo::testing::TimeoutScale());
  auto data = std::make_shared<VectorWindowSource>(Windows(4, 43));
  const SharedTempDir dir(comm, "rdvo-mpi-timed");
  const std::string& out = dir.path();
  TrainOptions o = TrainOptions::Preset("paper");
  o.max_steps = 3;
  o.quiet = true;
  o.keep_checkpoints = 0;
  o.ckpt_minutes = comm.is_root() ? 1e-9 : 1e9;  // due after every step on rank 0, never on rank 1
  Trainer t(o, Tiny(), data, nullptr, comm, out);
  const auto s = t.Run();
  SetCollectiveTimeout(0);
  EXPECT_EQ(s.steps, 3) << "rank " << comm.rank();
  if (comm.is_root())
    for (int step = 1; step <= 3; ++step)
      EXPECT_TRUE(std::filesystem::exists(std::filesystem::path(out) / CheckpointName(step) / "trainer_state.json"))
          << step;
  comm.Barrier();
}

}  // namespace
}  // namespace rdvo::train
