#include "train/train_options.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "geometry/composite.h"

namespace rdvo::train {
using json = nlohmann::json;

namespace {

json LossOptionsToJson(const LossOptions& o) {
  const auto& r = o.reprojection;
  const auto& w = o.weights;
  return {{"photometric", ToString(r.photometric)},
          {"reprojection_reduction", ToString(r.reduction)},
          {"ssim_alpha", r.ssim_alpha},
          {"ssim_window", geometry::ToString(r.ssim_window)},
          {"soft_mask", r.soft_mask},
          {"occlusion_mask", r.occlusion_mask},
          {"loss_reduction", ToString(o.reduction)},
          {"view_weights", r.view_weights == geometry::ViewWeightScheme::kPaper ? "paper" : "official"},
          {"self_weight", r.self_weight},
          {"min_depth", r.min_depth},
          {"grad_similarity_spacings", o.grad_similarity_spacings},
          {"depth_loss", ToString(o.depth_loss)},
          {"supervised_photometric", o.supervised_photometric},
          {"smoothness_normalize", o.smoothness_normalize},
          {"depth_scale_normalize", o.depth_scale_normalize},
          {"weights",
           {{"reprojection", w.reprojection},
            {"mask_reg", w.mask_reg},
            {"fb_consistency", w.fb_consistency},
            {"smoothness", w.smoothness},
            {"depth_l1", w.depth_l1},
            {"grad_similarity", w.grad_similarity},
            {"pose_distill", w.pose_distill}}}};
}

LossOptions LossOptionsFromJson(const json& j) {
  LossOptions o;
  auto& r = o.reprojection;
  r.photometric = ParsePhotometricKind(j.at("photometric").get<std::string>());
  r.reduction = ParseReprojectionReduction(j.value("reprojection_reduction", std::string("image")));
  r.ssim_alpha = j.at("ssim_alpha").get<double>();
  // Keys added with issue 14; checkpoints written before them computed these.
  r.ssim_window = geometry::ParseSsimWindow(j.value("ssim_window", std::string("box3")));
  r.soft_mask = j.value("soft_mask", false);
  r.occlusion_mask = j.value("occlusion_mask", false);
  o.reduction = ParseLossReduction(j.value("loss_reduction", std::string("rdvo")));
  r.view_weights = geometry::ParseViewWeightScheme(j.at("view_weights").get<std::string>());
  r.self_weight = j.at("self_weight").get<double>();
  r.min_depth = j.at("min_depth").get<double>();
  o.grad_similarity_spacings = j.at("grad_similarity_spacings").get<std::vector<int>>();
  const auto& w = j.at("weights");
  o.weights.reprojection = w.at("reprojection").get<double>();
  o.weights.mask_reg = w.at("mask_reg").get<double>();
  o.weights.fb_consistency = w.at("fb_consistency").get<double>();
  o.weights.smoothness = w.at("smoothness").get<double>();
  o.weights.depth_l1 = w.at("depth_l1").get<double>();
  o.weights.grad_similarity = w.at("grad_similarity").get<double>();
  // Keys added with the `rdvo` preset; checkpoints written before them had these values.
  o.weights.pose_distill = w.value("pose_distill", 0.0);
  o.depth_loss = ParseDepthLossKind(j.value("depth_loss", std::string("inverse-l1")));
  o.supervised_photometric = j.value("supervised_photometric", true);
  o.smoothness_normalize = j.value("smoothness_normalize", false);
  o.depth_scale_normalize = j.value("depth_scale_normalize", false);
  return o;
}

}  // namespace

// The "augment" object of the training options' JSON; a missing key reads as that part off.
namespace {

json AugmentOptionsToJson(const pipeline::AugmentOptions& a) {
  return {{"color_jitter", a.color_jitter}, {"brightness", a.brightness},       {"contrast", a.contrast},
          {"saturation", a.saturation},     {"hue", a.hue},                     {"flip_probability", a.flip_probability},
          {"scale_crop", a.scale_crop},     {"scale_min", a.scale_min},         {"scale_max", a.scale_max}};
}

pipeline::AugmentOptions AugmentOptionsFromJson(const json& j) {
  pipeline::AugmentOptions a;
  if (!j.is_object()) throw std::invalid_argument("TrainOptions: \"augment\" must be a JSON object");
  a.color_jitter = j.value("color_jitter", false);
  a.brightness = j.value("brightness", a.brightness);
  a.contrast = j.value("contrast", a.contrast);
  a.saturation = j.value("saturation", a.saturation);
  a.hue = j.value("hue", a.hue);
  a.flip_probability = j.value("flip_probability", 0.0);
  a.scale_crop = j.value("scale_crop", false);
  a.scale_min = j.value("scale_min", a.scale_min);
  a.scale_max = j.value("scale_max", a.scale_max);
  return a;
}

}  // namespace

TrainMode ParseTrainMode(const std::string& name) {
  if (name == "unsupervised") return TrainMode::kUnsupervised;
  if (name == "supervised") return TrainMode::kSupervised;
  throw std::invalid_argument("unknown training mode '" + name + "' (expected supervised | unsupervised)");
}

std::string ToString(TrainMode mode) { return mode == TrainMode::kSupervised ? "supervised" : "unsupervised"; }

LrSchedule ParseLrSchedule(const std::string& name) {
  if (name == "constant") return LrSchedule::kConstant;
  if (name == "cosine") return LrSchedule::kCosine;
  throw std::invalid_argument("unknown learning-rate schedule '" + name + "' (expected constant | cosine)");
}

std::string ToString(LrSchedule schedule) { return schedule == LrSchedule::kConstant ? "constant" : "cosine"; }

double ScheduledLr(double lr, LrSchedule schedule, int64_t warmup_steps, double lr_min_factor, int64_t step,
                   int64_t total_steps) {
  if (schedule == LrSchedule::kConstant) return lr;
  if (warmup_steps > 0 && step < warmup_steps) return lr * static_cast<double>(step + 1) / warmup_steps;
  const int64_t span = std::max<int64_t>(1, total_steps - 1 - warmup_steps);
  const double x = std::clamp(static_cast<double>(step - warmup_steps) / span, 0.0, 1.0);
  constexpr double kPi = 3.14159265358979323846;
  return lr * (lr_min_factor + (1.0 - lr_min_factor) * 0.5 * (1.0 + std::cos(kPi * x)));
}

GlobalBatchChange ParseGlobalBatchChange(const std::string& name) {
  if (name == "refuse") return GlobalBatchChange::kRefuse;
  if (name == "linear") return GlobalBatchChange::kLinear;
  if (name == "sqrt") return GlobalBatchChange::kSqrt;
  if (name == "keep") return GlobalBatchChange::kKeep;
  throw std::invalid_argument("unknown global batch change rule '" + name + "' (refuse | linear | sqrt | keep)");
}

std::string ToString(GlobalBatchChange rule) {
  switch (rule) {
    case GlobalBatchChange::kRefuse: return "refuse";
    case GlobalBatchChange::kLinear: return "linear";
    case GlobalBatchChange::kSqrt: return "sqrt";
    case GlobalBatchChange::kKeep: return "keep";
  }
  return "?";
}

double GlobalBatchLrFactor(GlobalBatchChange rule, int64_t from, int64_t to) {
  if (from < 1 || to < 1) throw std::invalid_argument("GlobalBatchLrFactor: global batches must be >= 1");
  const double ratio = static_cast<double>(to) / static_cast<double>(from);
  switch (rule) {
    case GlobalBatchChange::kLinear: return ratio;
    case GlobalBatchChange::kSqrt: return std::sqrt(ratio);
    case GlobalBatchChange::kRefuse:
    case GlobalBatchChange::kKeep: return 1.0;
  }
  return 1.0;
}

void TrainOptions::Check() const {
  loss.Check();
  auto fail = [](const std::string& m) { throw std::invalid_argument("TrainOptions: " + m); };
  if (!(lr > 0) || !std::isfinite(lr)) fail("lr must be > 0");
  if (!(beta1 >= 0 && beta1 < 1 && beta2 >= 0 && beta2 < 1)) fail("Adam betas must be in [0, 1)");
  if (!(adam_eps > 0)) fail("adam_eps must be > 0");
  if (batch < 1) fail("batch must be >= 1, got " + std::to_string(batch));
  if (accumulate < 0) fail("accumulate must be >= 0 (0 = auto), got " + std::to_string(accumulate));
  if (epochs < 1) fail("epochs must be >= 1");
  if (consecutive_epochs < 0) fail("consecutive_epochs must be >= 0");
  if (warmup_steps < 0) fail("warmup_steps must be >= 0");
  if (!(lr_min_factor >= 0 && lr_min_factor <= 1)) fail("lr_min_factor must be in [0, 1]");
  if (max_steps < 0 || ckpt_every < 0 || log_every < 0 || val_every < 0 || tb_image_every < 0)
    fail("max_steps, ckpt_every, log_every, val_every and tb_image_every must be >= 0");
  if (!(ckpt_minutes >= 0) || !std::isfinite(ckpt_minutes)) fail("ckpt_minutes must be >= 0 (0 = off)");
  if (keep_checkpoints < 0) fail("keep_checkpoints must be >= 0 (0 = keep all)");
  augment.Check();
}

json TrainOptions::ToJson() const {
  return {{"preset", preset},       {"mode", ToString(mode)},     {"loss", LossOptionsToJson(loss)},
          {"lr", lr},               {"beta1", beta1},             {"beta2", beta2},
          {"adam_eps", adam_eps},   {"lr_schedule", ToString(lr_schedule)},
          {"warmup_steps", warmup_steps}, {"lr_min_factor", lr_min_factor},
          {"batch", batch},         {"accumulate", accumulate},
          {"global_batch_change", ToString(global_batch_change)}, {"log_windows", log_windows},
          {"epochs", epochs},
          {"consecutive_epochs", consecutive_epochs},             {"max_steps", max_steps},
          {"ckpt_every", ckpt_every}, {"ckpt_minutes", ckpt_minutes},
          {"keep_checkpoints", keep_checkpoints}, {"log_every", log_every},   {"val_every", val_every},
          {"tensorboard", tensorboard}, {"tb_image_every", tb_image_every},
          {"seed", seed},           {"shuffle", shuffle},         {"augment", AugmentOptionsToJson(augment)},
          {"precision", model::ToString(precision)}};
}

TrainOptions TrainOptions::FromJson(const json& j) {
  TrainOptions o;
  o.preset = j.at("preset").get<std::string>();
  o.mode = ParseTrainMode(j.at("mode").get<std::string>());
  o.loss = LossOptionsFromJson(j.at("loss"));
  o.loss.supervised = o.mode == TrainMode::kSupervised;
  o.lr = j.at("lr").get<double>();
  o.beta1 = j.at("beta1").get<double>();
  o.beta2 = j.at("beta2").get<double>();
  o.adam_eps = j.at("adam_eps").get<double>();
  o.lr_schedule = ParseLrSchedule(j.value("lr_schedule", std::string("constant")));
  o.warmup_steps = j.value("warmup_steps", int64_t{0});
  o.lr_min_factor = j.value("lr_min_factor", 0.05);
  o.batch = j.at("batch").get<int>();
  o.accumulate = j.value("accumulate", 0);  // keys added with issue 17
  o.global_batch_change = ParseGlobalBatchChange(j.value("global_batch_change", std::string("refuse")));
  o.log_windows = j.value("log_windows", false);
  o.epochs = j.at("epochs").get<int>();
  o.consecutive_epochs = j.at("consecutive_epochs").get<int>();
  o.max_steps = j.at("max_steps").get<int64_t>();
  o.ckpt_every = j.at("ckpt_every").get<int64_t>();
  // Keys added with issue 19; older checkpoints had step-based checkpoints only and kept all.
  o.ckpt_minutes = j.value("ckpt_minutes", 0.0);
  o.keep_checkpoints = j.value("keep_checkpoints", 0);
  o.log_every = j.at("log_every").get<int64_t>();
  o.val_every = j.at("val_every").get<int64_t>();
  o.tensorboard = j.value("tensorboard", true);  // keys added with issue 18
  o.tb_image_every = j.value("tb_image_every", int64_t{100});
  o.seed = j.at("seed").get<uint64_t>();
  o.shuffle = j.at("shuffle").get<bool>();
  o.augment = AugmentOptionsFromJson(j.value("augment", json::object()));  // absent: no augmentation
  o.precision = model::ParsePrecision(j.value("precision", std::string("fp32")));  // added with issue 16
  o.Check();
  return o;
}

TrainOptions TrainOptions::Preset(const std::string& name) {
  TrainOptions o;
  o.preset = name;
  o.mode = TrainMode::kUnsupervised;
  auto& r = o.loss.reprojection;
  auto& w = o.loss.weights;
  if (name == "paper") {
    // Wang et al. 2019 (docs/fidelity.md has the equation of every term): L1 photometric,
    // lambda(d) = 1/(2^d - 1), depth 1.0, smoothness 1.0, fb-consistency 0.05, mask regularisation 0.05,
    // every term summed over t (and view pairs) and both passes, Adam(0.9, 0.999), lr 2e-4, 20 + 10 epochs.
    // The paper writes one depth-gradient term and no weight for it: spacing 1 at weight 1.0 is our
    // choice for --mode supervised (the released code's spacings 1, 2, 4, 8 at 20 are `official`'s).
    r.photometric = PhotometricKind::kL1;
    r.view_weights = geometry::ViewWeightScheme::kPaper;
    r.self_weight = 0.0;
    w = LossWeights{};
    w.depth_l1 = 1.0;
    w.grad_similarity = 1.0;
    o.loss.grad_similarity_spacings = {1};
    o.loss.reduction = LossReduction::kPaper;
    o.lr = 2e-4;
    o.batch = 1;
    o.epochs = 30;
    o.consecutive_epochs = 20;
  } else if (name == "official") {
    // The released code (wrlife/RNN_depth_pose, RNN_depth_trainer_mtv_occ.py compute_loss; docs/fidelity.md):
    // per-image DSSIM (tf.image.ssim, alpha 1: no L1 share), lambda(d) = 1/(10 * 2^(d-1)), a self-warp of
    // frame 0 with the predicted pose at 0.1, the soft bilinear mask, the fw-bw occlusion mask, mask
    // regulariser 0.01 and flow consistency 0.01 on adjacent pairs, depth L1 10, gradient similarity
    // (spacings 1,2,4,8) 20, the released reductions (mean of its 10 loss entries), lr 1e-4, batch 3,
    // 20 epochs, no curriculum (multi-view from the start).
    r.photometric = PhotometricKind::kSsimImage;
    r.ssim_alpha = 1.0;
    r.view_weights = geometry::ViewWeightScheme::kOfficial;
    r.self_weight = 0.1;
    r.soft_mask = true;
    r.occlusion_mask = true;
    w = LossWeights{};
    w.mask_reg = 0.01;
    w.fb_consistency = 0.01;
    w.depth_l1 = 10.0;
    w.grad_similarity = 20.0;
    o.loss.grad_similarity_spacings = {1, 2, 4, 8};
    o.loss.reduction = LossReduction::kOfficial;
    o.mode = TrainMode::kSupervised;
    o.lr = 1e-4;
    o.batch = 3;
    o.epochs = 20;
    o.consecutive_epochs = 0;
    // data/data_loader_outdoor.py, data_augmentation2: scale U[1, 1.25) + crop back, K updated; its
    // flip is commented out and it has no colour jitter.
    o.augment.scale_crop = true;
  } else if (name == "rdvo") {
    // rdvo's recommended settings (issue 13; measured in BENCHMARKS.md, "Learning"): the paper's terms
    // and view weights, plus what made the nets learn in minutes on a CPU: log-depth L1 for the
    // supervised term, SSIM photometric, pose refinement with distillation (model side, see
    // ApplyPresetToModel), lr 1e-3 with a 50-step warm-up and cosine decay, multi-view from the start.
    r.photometric = PhotometricKind::kSsim;
    r.ssim_alpha = 0.85;
    r.reduction = ReprojectionReduction::kImage;
    r.view_weights = geometry::ViewWeightScheme::kPaper;
    r.self_weight = 0.0;
    w = LossWeights{};
    w.depth_l1 = 1.0;
    w.grad_similarity = 0.0;
    w.pose_distill = 1.0;
    o.loss.depth_loss = DepthLossKind::kLogL1;
    o.loss.supervised_photometric = false;
    // Smoothness of mean-normalised inverse depth (monodepth2): the paper's unnormalised form pushed the
    // free scale of unsupervised training to the 100 m output ceiling.
    o.loss.smoothness_normalize = true;
    o.loss.depth_scale_normalize = true;
    w.smoothness = 0.01;
    // Forward-backward flow consistency 10x the paper's 0.05: the term that ties the depth of
    // neighbouring views together in unsupervised training (BENCHMARKS.md, lab notebook 7: AbsRel 0.26 ->
    // 0.16 on tiny). Inert in supervised mode (supervised_photometric = false zeroes it).
    w.fb_consistency = 0.5;
    o.loss.reduction = LossReduction::kRdvo;
    o.lr = 1e-3;
    o.lr_schedule = LrSchedule::kCosine;
    o.warmup_steps = 50;
    o.lr_min_factor = 0.05;
    o.batch = 1;
    o.epochs = 30;
    o.consecutive_epochs = 0;
  } else {
    throw std::invalid_argument("unknown training preset '" + name + "' (expected paper | official | rdvo)");
  }
  o.loss.supervised = o.mode == TrainMode::kSupervised;
  return o;
}

std::vector<std::string> TrainOptions::PresetNames() { return {"paper", "official", "rdvo"}; }

std::string TrainOptions::PresetModelConfig(const std::string& preset) {
  if (preset == "paper") return "paper";
  if (preset == "official") return "official";
  if (preset == "rdvo") return "tiny";
  throw std::invalid_argument("unknown training preset '" + preset + "' (expected paper | official | rdvo)");
}

void TrainOptions::ApplyPresetToModel(const std::string& preset, model::ModelConfig* config) {
  if (preset == "paper" || preset == "official") return;
  if (preset != "rdvo")
    throw std::invalid_argument("unknown training preset '" + preset + "' (expected paper | official | rdvo)");
  config->pose_translation_scale = 1.0;
  config->depth_init = 10.0;
  config->pose_refine_iterations = 5;
  config->Check();
}

}  // namespace rdvo::train
