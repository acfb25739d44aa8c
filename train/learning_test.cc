// Learning is real: short `tiny` trainings on synthetic scenes and on real KITTI frames lower the
// held-out depth error / the photometric error by the factors of issue 5.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>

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
  Trainer t(Fast(TrainMode::kSupervised, 120, 2e-3), Tiny(), train, nullptr, comm, dir.path().string());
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
  // Paper preset (smoothness 1.0). lr 1e-3 stays on the plateau of tiny pose outputs (measured
  // 0.0702 -> 0.0695 in 200 steps); lr 3e-4, 300 steps: 0.0702 -> 0.0338 (-52 %), 1 thread.
  Trainer t(Fast(TrainMode::kUnsupervised, 300, 3e-4), Tiny(), train, nullptr, comm, dir.path().string());
  const auto lo = t.options().loss;
  const double before = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  t.Run();
  const double after = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  std::printf("photometric (synthetic): %.4f -> %.4f\n", before, after);
  EXPECT_LE(after, 0.7 * before);
}

TEST_F(LearningTest, OverfittingRealKittiWindowsHalvesPhotometric) {
  // Overfitting = fitting the photometric error alone: no smoothness prior. At the paper's weight
  // (1.0 on unnormalised inverse depth) smoothness flattens the depth map on these frames (spatial
  // std of xi 0.03 after 300 steps) and the warp can then only remove ~38 % of the error.
  // Measured on 1 thread, KITTI_sequence_2 frames 0-2 and 3-5 at 32x104, paper preset otherwise:
  //   smoothness 0, lr 3e-4, 900 steps: 0.0596 -> 0.0268 (-55 %);  600 steps: -> 0.0327 (-45 %; -58 % with
  //   the model code before the ConvLSTM first-frame / sub-pixel deconv rewrites: the ~250-step plateau
  //   makes the exact trajectory sensitive to rounding);
  //   smoothness 1, lr 3e-4, 400 steps: -> 0.0370;  lr 1e-3 (any smoothness): stays ~0.055.
  // The pose net's translations start ~1e-4 (pose_scale 0.01): the error stays flat for ~250 steps
  // until they grow, then drops (free depth with the ground-truth poses reaches 0.018, so the warp of
  // resized KITTI frames is not the limit).
  RDVO_REQUIRE_SHARED_DATA(data);
  const auto seq = data / "kitti_odom_seq" / "KITTI_sequence_2";
  auto train = std::make_shared<VectorWindowSource>(
      testing::KittiOdomWindows(seq.string(), 2, 3, 0, 3, Tiny().height, Tiny().width));
  rdvo::testing::TempDir dir("rdvo-learn-kitti");
  Communicator comm;
  TrainOptions o = Fast(TrainMode::kUnsupervised, 900, 3e-4);
  o.loss.weights.smoothness = 0.0;
  Trainer t(o, Tiny(), train, nullptr, comm, dir.path().string());
  const auto lo = t.options().loss;
  const double before = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  t.Run();
  const double after = Evaluate(t.depth(), t.pose(), *train, lo, Tiny().rotation).at("photometric");
  std::printf("photometric (KITTI): %.4f -> %.4f\n", before, after);
  EXPECT_LE(after, 0.5 * before);
}

}  // namespace
}  // namespace rdvo::train
