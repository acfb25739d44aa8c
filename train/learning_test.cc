// Learning is real: short `tiny` trainings on synthetic scenes and on real KITTI frames lower the
// held-out depth error / the photometric error by the factors of issue 5.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>

#include "tests/test_util.h"
#include "train/test_scene.h"
#include "train/trainer.h"

namespace rdvo::train {
namespace {

model::ModelConfig Tiny() { return model::ModelConfig::Preset("tiny"); }

testing::SceneOptions Scene(int frames) {
  testing::SceneOptions so;
  so.height = Tiny().height;
  so.width = Tiny().width;
  so.frames = frames;
  return so;
}

TrainOptions Fast(TrainMode mode, int64_t steps, double lr) {
  TrainOptions o = TrainOptions::Preset("paper");
  o.mode = mode;
  o.max_steps = steps;
  o.epochs = 1000;
  o.consecutive_epochs = 1000;  // consecutive views only: the first curriculum stage
  o.lr = lr;
  o.quiet = true;
  return o;
}

class LearningTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

TEST_F(LearningTest, SupervisedLowersHeldOutDepthL1ByHalf) {
  auto train = std::make_shared<VectorWindowSource>(testing::SceneWindows(Scene(3), 6, 1000));
  VectorWindowSource held_out(testing::SceneWindows(Scene(3), 3, 5000));
  rdvo::testing::TempDir dir("rdvo-learn-sup");
  Communicator comm;
  Trainer t(Fast(TrainMode::kSupervised, 60, 1e-3), Tiny(), train, nullptr, comm, dir.path().string());
  const auto lo = t.options().loss;
  const double before = Evaluate(t.depth(), t.pose(), held_out, lo, Tiny().rotation).at("depth_l1");
  t.Run();
  const double after = Evaluate(t.depth(), t.pose(), held_out, lo, Tiny().rotation).at("depth_l1");
  std::printf("held-out inverse-depth L1: %.4f -> %.4f\n", before, after);
  EXPECT_LE(after, 0.5 * before);
}

TEST_F(LearningTest, UnsupervisedLowersPhotometricBy30Percent) {
  auto train = std::make_shared<VectorWindowSource>(testing::SceneWindows(Scene(3), 4, 2000));
  rdvo::testing::TempDir dir("rdvo-learn-unsup");
  Communicator comm;
  Trainer t(Fast(TrainMode::kUnsupervised, 150, 1e-3), Tiny(), train, nullptr, comm, dir.path().string());
  const auto lo = t.options().loss;
  const double before = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  t.Run();
  const double after = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  std::printf("photometric (synthetic): %.4f -> %.4f\n", before, after);
  EXPECT_LE(after, 0.7 * before);
}

TEST_F(LearningTest, OverfittingRealKittiWindowsHalvesPhotometric) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const auto seq = data / "kitti_odom_seq" / "KITTI_sequence_2";
  auto train = std::make_shared<VectorWindowSource>(
      testing::KittiOdomWindows(seq.string(), 2, 3, 0, 3, Tiny().height, Tiny().width));
  rdvo::testing::TempDir dir("rdvo-learn-kitti");
  Communicator comm;
  Trainer t(Fast(TrainMode::kUnsupervised, 150, 1e-3), Tiny(), train, nullptr, comm, dir.path().string());
  const auto lo = t.options().loss;
  const double before = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  t.Run();
  const double after = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  std::printf("photometric (KITTI): %.4f -> %.4f\n", before, after);
  EXPECT_LE(after, 0.5 * before);
}

}  // namespace
}  // namespace rdvo::train
