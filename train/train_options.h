// Training options: the mode, loss options, Adam and its learning-rate schedule, the curriculum, the
// step / checkpoint cadence; their JSON form (stored in every checkpoint's config.json under "train")
// and the presets `paper`, `official` and `rdvo` (README.md, "Training", compares them term by term).
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "model/config.h"
#include "model/precision.h"
#include "pipeline/augment.h"
#include "train/losses.h"

namespace rdvo::train {

enum class TrainMode { kUnsupervised, kSupervised };
TrainMode ParseTrainMode(const std::string& name);  // "unsupervised" | "supervised"
std::string ToString(TrainMode mode);

// Learning-rate schedule: constant (the paper, the released code), or a linear warm-up over
// warmup_steps followed by a cosine decay from lr to lr * lr_min_factor at the last step (the `rdvo`
// preset). The last step is max_steps when set, else epochs * steps per epoch.
enum class LrSchedule { kConstant, kCosine };
LrSchedule ParseLrSchedule(const std::string& name);  // "constant" | "cosine"
std::string ToString(LrSchedule schedule);
// The learning rate of step `step` (0-based) of `total_steps`.
double ScheduledLr(double lr, LrSchedule schedule, int64_t warmup_steps, double lr_min_factor, int64_t step,
                   int64_t total_steps);

// What a resume does when the global batch (world x batch x accumulate) would differ from the
// checkpoint's: refuse (the default: keep it with --accumulate or --batch), or change it with a stated
// learning-rate rule, lr x G'/G (linear, Goyal et al. 2017), lr x sqrt(G'/G) (sqrt, the rule usually
// quoted for Adam) or lr unchanged (keep). The factor is logged and kept in the checkpoint.
enum class GlobalBatchChange { kRefuse, kLinear, kSqrt, kKeep };
GlobalBatchChange ParseGlobalBatchChange(const std::string& name);  // "refuse" | "linear" | "sqrt" | "keep"
std::string ToString(GlobalBatchChange rule);
// The learning-rate factor of `rule` for a global batch going from `from` to `to` windows (1 for kRefuse).
double GlobalBatchLrFactor(GlobalBatchChange rule, int64_t from, int64_t to);

struct TrainOptions {
  std::string preset = "paper";
  TrainMode mode = TrainMode::kUnsupervised;
  LossOptions loss;  // loss.supervised follows `mode`
  double lr = 2e-4;
  double beta1 = 0.9, beta2 = 0.999;
  double adam_eps = 1e-8;
  LrSchedule lr_schedule = LrSchedule::kConstant;
  int64_t warmup_steps = 0;
  double lr_min_factor = 0.05;    // cosine: final lr = lr * lr_min_factor
  int batch = 1;                  // windows per rank per micro-batch
  // Micro-batches per step per rank (gradient accumulation): the global batch is world x batch x
  // accumulate. 0 = auto: 1 for a new run; on --resume, whatever keeps the checkpoint's global batch
  // with this run's world size (e.g. 2 ranks -> 1 rank: 2). A rank's micro-batches see the same
  // windows, in the same BN-statistics arrangement, as that many ranks would (Trainer::Step).
  int accumulate = 0;
  GlobalBatchChange global_batch_change = GlobalBatchChange::kRefuse;
  bool log_windows = false;       // metrics.jsonl: the dataset indices of every global step ("windows")
  int epochs = 30;                // total epochs
  int consecutive_epochs = 20;    // curriculum: consecutive-view reprojection for these, then multi-view
  int64_t max_steps = 0;          // > 0: stop after this many global steps (even mid-epoch)
  int64_t ckpt_every = 0;         // > 0: checkpoint every N steps (plus at the end / on a signal)
  // > 0: also checkpoint when this many minutes of wall time passed since the last one (rank 0's
  // clock, agreed by all ranks through the step's allreduce). On by default: a stop that leaves no
  // time for a checkpoint (SIGKILL, Open MPI's 1 s grace period, a node failure) loses at most this.
  double ckpt_minutes = 10;
  // > 0: keep only the newest N complete checkpoints of the out dir (never the one `latest` names or
  // one being written); 0 keeps all.
  int keep_checkpoints = 3;
  int64_t log_every = 1;          // progress line every N steps (rank 0)
  int64_t val_every = 0;          // > 0 and a validation source: depth metrics every N steps
  uint64_t seed = 1;
  bool shuffle = true;
  bool quiet = false;             // no progress lines (metrics file still written)
  // TensorBoard event files next to metrics.jsonl (rank 0; tensorboard/event_writer.h): every scalar of
  // metrics.jsonl at its step, and with tb_image_every > 0 a depth preview every that many steps (the
  // depth net in eval mode on the first frame of rank 0's first window of the step).
  bool tensorboard = true;
  int64_t tb_image_every = 100;
  // Training-time augmentation of every window (pipeline/augment.h: colour jitter, horizontal flip with
  // flip_probability, scale-and-crop with K updated), the same for all frames of a window and a pure
  // function of (seed, epoch, window index). JSON key "augment"; absent (older checkpoints) = none.
  // Presets: `official` scale-and-crop in [1, 1.25) (the released code); `paper`, `rdvo` none.
  pipeline::AugmentOptions augment;
  // Precision of the nets' forward and backward (model/precision.h): bf16 = CPU autocast for the
  // convolutions, fp32 master weights, Adam state, norms, LSTM gates, losses and geometry. JSON key
  // "precision"; absent (older checkpoints) = fp32. A resume may change it (`rdvo train --precision`).
  model::Precision precision = model::Precision::kFp32;

  void Check() const;
  nlohmann::json ToJson() const;
  static TrainOptions FromJson(const nlohmann::json& j);
  // "paper" | "official" | "rdvo" (see trainer.cc and model/README.md for the values).
  static TrainOptions Preset(const std::string& name);
  static std::vector<std::string> PresetNames();
  // The model config a preset trains by default (`rdvo train --config` overrides): paper -> paper,
  // official -> official (the released code's pose net and depth head), rdvo -> tiny (the reduced config
  // its measurements were made with). Preset(name).mode is the preset's default mode: official
  // supervised (the released code trains with depth labels only), paper and rdvo unsupervised.
  static std::string PresetModelConfig(const std::string& preset);
  // The model-config changes a preset brings on top of a size preset (paper/official/small/tiny):
  // none for "paper" and "official"; "rdvo": pose_translation_scale 1, depth_init 10 m, pose refinement.
  static void ApplyPresetToModel(const std::string& preset, model::ModelConfig* config);
};

}  // namespace rdvo::train
