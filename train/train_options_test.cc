// Training options: the presets against their sources (paper, released code, rdvo's measured choices),
// JSON round trips and the defaults that old checkpoints' JSON reads as, the learning-rate schedule.
#include "train/train_options.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace rdvo::train {
namespace {

TEST(TrainOptionsTest, PresetsMatchTheIssue) {
  const auto p = TrainOptions::Preset("paper");
  EXPECT_EQ(p.loss.reprojection.photometric, PhotometricKind::kL1);
  EXPECT_DOUBLE_EQ(p.loss.weights.smoothness, 1.0);
  EXPECT_DOUBLE_EQ(p.loss.weights.fb_consistency, 0.05);
  EXPECT_DOUBLE_EQ(p.loss.weights.mask_reg, 0.05);
  EXPECT_DOUBLE_EQ(p.loss.weights.depth_l1, 1.0);
  EXPECT_DOUBLE_EQ(p.lr, 2e-4);
  EXPECT_EQ(p.consecutive_epochs, 20);
  EXPECT_EQ(p.epochs, 30);
  EXPECT_EQ(p.loss.reduction, LossReduction::kPaper);
  EXPECT_EQ(p.loss.grad_similarity_spacings, (std::vector<int>{1}));
  EXPECT_EQ(p.mode, TrainMode::kUnsupervised);
  EXPECT_EQ(TrainOptions::PresetModelConfig("paper"), "paper");
  // docs/fidelity.md, column "released code".
  const auto o = TrainOptions::Preset("official");
  EXPECT_EQ(o.loss.reprojection.photometric, PhotometricKind::kSsimImage);
  EXPECT_DOUBLE_EQ(o.loss.reprojection.ssim_alpha, 1.0);
  EXPECT_EQ(o.loss.reprojection.view_weights, geometry::ViewWeightScheme::kOfficial);
  EXPECT_DOUBLE_EQ(o.loss.reprojection.self_weight, 0.1);
  EXPECT_TRUE(o.loss.reprojection.soft_mask);
  EXPECT_TRUE(o.loss.reprojection.occlusion_mask);
  EXPECT_EQ(o.loss.reduction, LossReduction::kOfficial);
  EXPECT_DOUBLE_EQ(o.loss.weights.depth_l1, 10.0);
  EXPECT_DOUBLE_EQ(o.loss.weights.grad_similarity, 20.0);
  EXPECT_DOUBLE_EQ(o.loss.weights.mask_reg, 0.01);
  EXPECT_DOUBLE_EQ(o.loss.weights.fb_consistency, 0.01);
  EXPECT_EQ(o.loss.grad_similarity_spacings, (std::vector<int>{1, 2, 4, 8}));
  EXPECT_DOUBLE_EQ(o.lr, 1e-4);
  EXPECT_EQ(o.batch, 3);
  EXPECT_EQ(o.epochs, 20);
  EXPECT_EQ(o.consecutive_epochs, 0);
  EXPECT_EQ(o.mode, TrainMode::kSupervised);
  EXPECT_TRUE(o.loss.supervised);
  EXPECT_EQ(TrainOptions::PresetModelConfig("official"), "official");
  const auto back = TrainOptions::FromJson(o.ToJson());
  EXPECT_EQ(back.ToJson(), o.ToJson());
  EXPECT_THROW(TrainOptions::Preset("fancy"), std::invalid_argument);
  TrainOptions bad = p;
  bad.batch = 0;
  EXPECT_THROW(bad.Check(), std::invalid_argument);
}

TEST(TrainOptionsTest, RdvoPresetAndTheLearningRateSchedule) {
  const auto r = TrainOptions::Preset("rdvo");
  EXPECT_EQ(r.loss.depth_loss, DepthLossKind::kLogL1);
  EXPECT_FALSE(r.loss.supervised_photometric);
  EXPECT_EQ(r.loss.reprojection.photometric, PhotometricKind::kSsim);
  EXPECT_EQ(r.lr_schedule, LrSchedule::kCosine);
  EXPECT_DOUBLE_EQ(r.loss.weights.pose_distill, 1.0);
  EXPECT_TRUE(r.loss.smoothness_normalize);
  EXPECT_DOUBLE_EQ(r.loss.weights.fb_consistency, 0.5);  // 10x the paper's (lab notebook 7)
  EXPECT_EQ(TrainOptions::FromJson(r.ToJson()).ToJson(), r.ToJson());
  // JSON of a checkpoint written before these keys existed reads as the paper's behaviour.
  auto old = TrainOptions::Preset("paper").ToJson();
  old.erase("lr_schedule");
  old.erase("warmup_steps");
  old.erase("lr_min_factor");
  old["loss"].erase("depth_loss");
  old["loss"].erase("supervised_photometric");
  old["loss"].erase("smoothness_normalize");
  old["loss"].erase("reprojection_reduction");
  for (const char* key : {"ssim_window", "soft_mask", "occlusion_mask", "loss_reduction"}) old["loss"].erase(key);
  old["loss"]["weights"].erase("pose_distill");
  const auto o = TrainOptions::FromJson(old);
  EXPECT_EQ(o.lr_schedule, LrSchedule::kConstant);
  EXPECT_EQ(o.loss.depth_loss, DepthLossKind::kInverseL1);
  EXPECT_TRUE(o.loss.supervised_photometric);
  EXPECT_FALSE(o.loss.smoothness_normalize);
  EXPECT_EQ(o.loss.reprojection.reduction, ReprojectionReduction::kImage);
  // Written before issue 14: the rdvo reduction, no soft or occlusion mask, the 3x3 SSIM window.
  EXPECT_EQ(o.loss.reduction, LossReduction::kRdvo);
  EXPECT_FALSE(o.loss.reprojection.soft_mask);
  EXPECT_FALSE(o.loss.reprojection.occlusion_mask);
  EXPECT_EQ(o.loss.reprojection.ssim_window, geometry::SsimWindow::kBox3);
  EXPECT_DOUBLE_EQ(o.loss.weights.pose_distill, 0.0);
  // The model side of the preset; paper and official change nothing.
  auto cfg = model::ModelConfig::Preset("tiny");
  const auto before = cfg;
  TrainOptions::ApplyPresetToModel("paper", &cfg);
  TrainOptions::ApplyPresetToModel("official", &cfg);
  EXPECT_EQ(cfg, before);
  TrainOptions::ApplyPresetToModel("rdvo", &cfg);
  EXPECT_TRUE(cfg.pose_refine());
  EXPECT_DOUBLE_EQ(cfg.pose_translation_scale, 1.0);
  EXPECT_DOUBLE_EQ(cfg.depth_init, 10.0);
  EXPECT_THROW(TrainOptions::ApplyPresetToModel("fancy", &cfg), std::invalid_argument);
  // Warm-up 1/4, 2/4, ...; then cosine from lr down to lr * 0.1 at the last step (index 13 of 14).
  const double lr = 1e-3;
  EXPECT_DOUBLE_EQ(ScheduledLr(lr, LrSchedule::kConstant, 4, 0.1, 7, 14), lr);
  EXPECT_DOUBLE_EQ(ScheduledLr(lr, LrSchedule::kCosine, 4, 0.1, 0, 14), lr / 4);
  EXPECT_DOUBLE_EQ(ScheduledLr(lr, LrSchedule::kCosine, 4, 0.1, 3, 14), lr);
  EXPECT_DOUBLE_EQ(ScheduledLr(lr, LrSchedule::kCosine, 4, 0.1, 4, 14), lr);
  EXPECT_NEAR(ScheduledLr(lr, LrSchedule::kCosine, 4, 0.1, 13, 14), 0.1 * lr, 1e-15);
  // Half way through the decay (step 4 + 9/2): cos(pi/2) = 0 -> the mean of the two ends.
  EXPECT_NEAR(ScheduledLr(lr, LrSchedule::kCosine, 4, 0.1, 13, 23), 0.55 * lr, 1e-15);
  EXPECT_THROW(ParseLrSchedule("step"), std::invalid_argument);
}

// The augmentation options: `official` has the released code's scale-and-crop, `paper` and `rdvo` none;
// the "augment" JSON object round-trips; JSON without it (older checkpoints) reads as no augmentation.
TEST(TrainOptionsTest, ElasticOptionsAndTheLearningRateRules) {
  TrainOptions o = TrainOptions::Preset("paper");
  EXPECT_EQ(o.accumulate, 0);  // auto
  EXPECT_EQ(o.global_batch_change, GlobalBatchChange::kRefuse);
  o.accumulate = 3;
  o.global_batch_change = GlobalBatchChange::kSqrt;
  o.log_windows = true;
  const TrainOptions back = TrainOptions::FromJson(o.ToJson());
  EXPECT_EQ(back.accumulate, 3);
  EXPECT_EQ(back.global_batch_change, GlobalBatchChange::kSqrt);
  EXPECT_TRUE(back.log_windows);
  nlohmann::json old = o.ToJson();  // a checkpoint from before issue 17
  old.erase("accumulate");
  old.erase("global_batch_change");
  old.erase("log_windows");
  EXPECT_EQ(TrainOptions::FromJson(old).accumulate, 0);
  o.accumulate = -1;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  for (const char* name : {"refuse", "linear", "sqrt", "keep"})
    EXPECT_EQ(ToString(ParseGlobalBatchChange(name)), name);
  EXPECT_THROW(ParseGlobalBatchChange("square"), std::invalid_argument);
  // 8 -> 2 windows per step: linear lr x 1/4, sqrt x 1/2, keep and refuse x 1.
  EXPECT_DOUBLE_EQ(GlobalBatchLrFactor(GlobalBatchChange::kLinear, 8, 2), 0.25);
  EXPECT_DOUBLE_EQ(GlobalBatchLrFactor(GlobalBatchChange::kSqrt, 8, 2), 0.5);
  EXPECT_DOUBLE_EQ(GlobalBatchLrFactor(GlobalBatchChange::kSqrt, 2, 8), 2.0);
  EXPECT_DOUBLE_EQ(GlobalBatchLrFactor(GlobalBatchChange::kKeep, 8, 2), 1.0);
  EXPECT_DOUBLE_EQ(GlobalBatchLrFactor(GlobalBatchChange::kRefuse, 8, 2), 1.0);
  EXPECT_THROW(GlobalBatchLrFactor(GlobalBatchChange::kLinear, 0, 2), std::invalid_argument);
}

TEST(TrainOptionsTest, AugmentationOptionsPresetsAndJson) {
  const auto official = TrainOptions::Preset("official").augment;
  EXPECT_TRUE(official.scale_crop);
  EXPECT_DOUBLE_EQ(official.scale_min, 1.0);
  EXPECT_DOUBLE_EQ(official.scale_max, 1.25);
  EXPECT_FALSE(official.color_jitter);
  EXPECT_DOUBLE_EQ(official.flip_probability, 0.0);
  for (const char* name : {"paper", "rdvo"}) EXPECT_FALSE(TrainOptions::Preset(name).augment.any()) << name;
  TrainOptions o = TrainOptions::Preset("rdvo");
  o.augment.color_jitter = true;
  o.augment.brightness = 0.3;
  o.augment.hue = 0.05;
  o.augment.flip_probability = 0.5;
  o.augment.scale_crop = true;
  o.augment.scale_min = 1.05;
  o.augment.scale_max = 1.4;
  const auto j = o.ToJson();
  ASSERT_TRUE(j.contains("augment"));
  EXPECT_EQ(j["augment"]["scale_max"].get<double>(), 1.4);
  const auto back = TrainOptions::FromJson(j).augment;
  EXPECT_TRUE(back.color_jitter && back.scale_crop);
  EXPECT_DOUBLE_EQ(back.brightness, 0.3);
  EXPECT_DOUBLE_EQ(back.hue, 0.05);
  EXPECT_DOUBLE_EQ(back.flip_probability, 0.5);
  EXPECT_DOUBLE_EQ(back.scale_min, 1.05);
  EXPECT_DOUBLE_EQ(back.scale_max, 1.4);
  EXPECT_EQ(TrainOptions::FromJson(j).ToJson(), j);
  auto old = TrainOptions::Preset("official").ToJson();
  old.erase("augment");
  EXPECT_FALSE(TrainOptions::FromJson(old).augment.any());
  // Check() covers the augmentation and names the field.
  o.augment.scale_min = 0.9;
  try {
    o.Check();
    FAIL() << "scale_min 0.9 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scale_min"), std::string::npos) << e.what();
  }
  o.augment.scale_min = 1.5;  // above scale_max (1.4)
  EXPECT_THROW(o.Check(), std::invalid_argument);
  auto bad = j;
  bad["augment"]["flip_probability"] = 2.0;
  EXPECT_THROW(TrainOptions::FromJson(bad), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::train
