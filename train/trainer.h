// The data-parallel trainer: S_fw and its reverse S_bw through the shared-weight nets, the paper's
// losses, one fused gradient allreduce per step, Adam, atomic checkpoints and exact resume.
// A checkpoint directory holds model.pt + config.json (model/) plus optimizer.pt and trainer_state.json;
// its on-disk protocol (`latest`, temp dirs, durability order) is train/checkpoint_dir.h.
//
// Data parallelism: every rank holds the same weights (rank 0 broadcasts parameters and buffers at
// start), reads its own windows (pipeline::DistributedSampler: an equal count per rank, batches built
// one step ahead on a background thread by pipeline::PrefetchQueue), computes the loss of its
// batch, and GradientSynchronizer averages gradients + BN running statistics in one allreduce.
// Determinism: the window order is a pure function of (seed, epoch), a window's augmentation of (seed,
// epoch, window index) (AugmentWindow); steps run in a fixed order on
// fixed thread counts, so 2K steps straight == K steps + checkpoint + --resume + K steps, bit for bit.
//
// Elastic resume: the state of an epoch is its position (windows consumed, pipeline/sampler.h), and a
// step reads the next G = world x batch x accumulate windows of the epoch's permutation. A run resumed
// with another world size reads the rest of the epoch in its own blocks: no window of the interrupted
// epoch is trained twice or skipped. It keeps the checkpoint's G by gradient accumulation
// (TrainOptions::accumulate, auto by default) or per-rank batch; a different G is refused unless
// TrainOptions::global_batch_change names a learning-rate rule. With G kept and the same per-rank
// batch, a rank's A micro-batches are computed as A ranks would: the gradients are averaged, and
// every micro-batch's forward starts from the step's BN running statistics, which end as the mean of
// the micro-batches' updates (what the allreduce does across ranks). The final weights then equal an
// uninterrupted run's up to the order of floating-point sums (tests/elastic_test.cc).
#pragma once

#include <nlohmann/json.hpp>
#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "pipeline/augment.h"
#include "pipeline/prefetcher.h"
#include "pipeline/sampler.h"
#include "train/checkpoint_dir.h"
#include "train/comm.h"
#include "train/losses.h"
#include "train/train_options.h"

namespace rdvo::tensorboard {
class SummaryWriter;
}

namespace rdvo::train {

// One training window (time order).
struct TrainWindow {
  torch::Tensor images;  // [T, 3, H, W] float [0, 1]
  torch::Tensor K;       // [3, 3] float at the network resolution
  torch::Tensor depth;   // [T, 1, H, W] float metres, 0 = missing; undefined when there is none
};

class WindowSource {
 public:
  virtual ~WindowSource() = default;
  virtual int64_t size() const = 0;
  virtual TrainWindow Get(int64_t index) const = 0;
  // What the windows are (e.g. the shards' preprocessing config and window sampling rule), stored as
  // "data" in every checkpoint's config.json; empty for in-memory sources.
  virtual nlohmann::json Describe() const { return nlohmann::json::object(); }
};

// An in-memory source (tests, small data sets).
class VectorWindowSource : public WindowSource {
 public:
  explicit VectorWindowSource(std::vector<TrainWindow> windows) : windows_(std::move(windows)) {}
  int64_t size() const override { return static_cast<int64_t>(windows_.size()); }
  TrainWindow Get(int64_t index) const override { return windows_.at(index); }

 private:
  std::vector<TrainWindow> windows_;
};

struct TrainBatch {
  torch::Tensor images;  // [B, T, 3, H, W]
  torch::Tensor K;       // [B, 3, 3]
  torch::Tensor depth;   // [B, T, 1, H, W] or undefined (when any window lacks depth)
};
TrainBatch MakeBatch(const std::vector<TrainWindow>& windows);

// Training window `index` (its index in the data set) of `epoch` after augmentation
// (TrainOptions::augment): parameters from pipeline::AugmentSeed(seed, epoch, index) only, so the
// window looks the same whichever rank reads it, and after a resume. One draw for the whole window:
// images, depth and K change together (scale-and-crop, then colour jitter, then flip). Training uses
// the predicted poses, so nothing else needs changing (a flip mirrors the scene: checks with GT poses
// must mirror those too, pipeline::FlipPoses). Returns `window` itself when nothing is on.
TrainWindow AugmentWindow(const TrainWindow& window, const pipeline::AugmentOptions& options, uint64_t seed,
                          int epoch, int64_t index);

// Forward (S_fw and S_bw as one batch of 2B) + all loss terms; no backward. When the nets' config has
// pose refinement, every consecutive pose is refined (geometry/direct_align.h) with the predicted depth
// held fixed, the losses use the refined poses (as constants) and the pose net is trained towards them
// (LossWeights::pose_distill).
LossTerms TrainingLoss(model::DepthNet& depth, model::PoseNet& pose, const TrainBatch& batch,
                       const LossOptions& options, geometry::RotationParam rotation);

// Held-out evaluation: mean inverse-depth L1 on valid GT pixels, the consecutive-view photometric
// error and (with eval/) abs_rel of depth with median scaling. Nets in eval mode, no gradient.
std::map<std::string, double> Evaluate(model::DepthNet& depth, model::PoseNet& pose, const WindowSource& source,
                                       const LossOptions& options, geometry::RotationParam rotation,
                                       int64_t max_windows = 0);

// SIGTERM / SIGUSR1 / SIGINT set a flag that the trainer exchanges in its next allreduce; every rank
// stops after the step whose allreduce carried it (never on its local flag alone), with a checkpoint.
// A second SIGINT (Ctrl-C twice) ends the process at once.
void InstallStopSignalHandlers();
bool StopRequested();
void ClearStopRequest();

class Trainer {
 public:
  struct StepLog {
    int64_t step = 0;  // global step after this one
    int epoch = 0;
    bool skipped = false;
    std::map<std::string, double> terms;  // averaged over ranks (and micro-batches)
    std::vector<int64_t> windows;          // the global step's dataset indices (TrainOptions::log_windows)
    double step_seconds = 0, allreduce_seconds = 0;
  };
  struct Summary {
    int64_t steps = 0;          // global steps done (including resumed ones)
    int64_t skipped_steps = 0;
    bool stopped_by_signal = false;
    std::string last_checkpoint;
    std::vector<StepLog> history;  // steps of this run
  };

  // out_dir: checkpoints + metrics.jsonl (rank 0). resume: "" or a checkpoint dir / an out dir with
  // `latest`. The model config must match the checkpoint's, or the constructor throws.
  Trainer(TrainOptions options, model::ModelConfig model_config, std::shared_ptr<const WindowSource> train,
          std::shared_ptr<const WindowSource> val, const Communicator& comm, std::string out_dir,
          const std::string& resume = "");
  ~Trainer();

  Summary Run();
  // One step (exposed for tests); returns its log.
  StepLog Step();
  // Writes a checkpoint of the current state (rank 0 writes, every rank must call). Returns its path.
  // `order`: see train/checkpoint_dir.h (kVisibleFirst for the stop-signal checkpoint).
  std::string SaveCheckpoint(CheckpointOrder order = CheckpointOrder::kDurableFirst);

  model::DepthNet& depth() { return depth_; }
  model::PoseNet& pose() { return pose_; }
  int64_t global_step() const { return global_step_; }
  int epoch() const { return epoch_; }
  const TrainOptions& options() const { return options_; }
  // Global steps of the whole run (max_steps when set, else epochs * steps per epoch; after a resume
  // that changed the global batch: the steps done + the steps left at the new one).
  int64_t TotalSteps() const;
  // World x batch x accumulate of this run (accumulate resolved: TrainOptions::accumulate).
  pipeline::GlobalBatch global_batch() const { return global_batch_; }
  // All parameters and buffers of both nets, flattened (for bit-identity checks).
  torch::Tensor FlatState() const;

 private:
  // Restores the state; resolves accumulate (auto) against the checkpoint's global batch and applies
  // TrainOptions::global_batch_change.
  void LoadCheckpoint(const std::string& dir);
  // Micro-batch `micro` of the step at the current epoch position.
  TrainBatch NextBatch(int64_t micro);
  void Log(const StepLog& log, double frames_per_s);
  // Appends a line {"event": ...} to metrics.jsonl (rank 0): "checkpoint" (a periodic one: reason,
  // step, checkpoint, checkpoint_seconds), "stopped" (signal, step, checkpoint, checkpoint_seconds) or
  // "finished" (step, checkpoint, checkpoint_seconds). Readers of step lines skip it (no step_time).
  void LogEvent(const nlohmann::json& event) const;
  // TensorBoard (rank 0, TrainOptions::tensorboard): the scalars of a metrics.jsonl line at `step`
  // ("loss/<term>", "train/<key>", "val/<metric>"); the first writer error as a metrics.jsonl event.
  void LogTensorBoard(int64_t step, const nlohmann::json& line);
  // The depth preview of preview_frame_ (TrainOptions::tb_image_every) as a TensorBoard image.
  void LogDepthPreview();
  bool MultiViewNow() const { return epoch_ >= options_.consecutive_epochs; }

  TrainOptions options_;
  model::ModelConfig model_config_;
  std::shared_ptr<const WindowSource> train_, val_;
  const Communicator& comm_;
  std::string out_dir_;
  model::DepthNet depth_{nullptr};
  model::PoseNet pose_{nullptr};
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  std::unique_ptr<GradientSynchronizer> sync_;
  std::vector<std::string> term_names_;
  int epoch_ = 0;
  int64_t epoch_position_ = 0;  // windows of the epoch consumed (pipeline/sampler.h)
  pipeline::GlobalBatch global_batch_;
  double lr_scale_ = 1.0;       // product of the GlobalBatchLrFactor of every resume that changed G
  int64_t total_steps_ = 0;
  int64_t global_step_ = 0;
  int64_t skipped_steps_ = 0;
  bool stop_agreed_ = false;  // the last step's allreduce: some rank had a stop signal
  bool ckpt_agreed_ = false;  // the last step's allreduce: rank 0's --ckpt-minutes timer expired
  double last_ckpt_time_ = 0;  // when the last checkpoint was written (or the run started)
  double last_ckpt_seconds_ = 0;  // how long the last SaveCheckpoint took (for metrics.jsonl)
  int64_t steps_per_epoch_ = 0;  // of a whole epoch at global_batch_
  int64_t window_frames_ = 0;  // frames per training window (for frames/s)
  std::unique_ptr<pipeline::DistributedSampler> sampler_;
  // Micro-batches of the current epoch from a position on, built on a background thread.
  std::unique_ptr<pipeline::PrefetchQueue<TrainBatch>> prefetch_;
  int prefetch_epoch_ = -1;
  int64_t prefetch_next_position_ = -1, prefetch_next_micro_ = -1;
  nlohmann::json last_metrics_;
  std::vector<nlohmann::json> pending_events_;  // metrics.jsonl events found before the out dir exists
  double run_start_ = 0;
  double current_lr_ = 0;
  int64_t run_start_step_ = 0;
  std::unique_ptr<tensorboard::SummaryWriter> tb_;  // rank 0 with TrainOptions::tensorboard
  bool tb_error_logged_ = false;
  torch::Tensor preview_frame_;  // [1, 3, H, W]: rank 0's first frame of a step due for a depth preview
};

}  // namespace rdvo::train
