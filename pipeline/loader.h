// Batches for training: sampler indices -> ShardDataset windows -> augmentation -> stacked tensors,
// optionally produced ahead of time on a background thread (Prefetcher).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

#include "pipeline/augment.h"
#include "pipeline/prefetcher.h"
#include "pipeline/sampler.h"
#include "pipeline/shard_dataset.h"

namespace rdvo::pipeline {

struct Batch {
  torch::Tensor images;       // [B, T, 3, H, W] float32 in [0, 1]
  torch::Tensor K;            // [B, 3, 3] float32
  torch::Tensor T_world_cam;  // [B, T, 4, 4] float64
  torch::Tensor depth;        // [B, T, 1, H, W] float32, 0 = missing (all zeros where !has_depth)
  torch::Tensor has_depth;    // [B] bool
  std::vector<int64_t> indices;  // dataset window index of each row
  SamplerPosition position;      // (epoch, step) this batch belongs to
};

// Stacks samples (same T, H, W; throws std::invalid_argument otherwise).
Batch Collate(const std::vector<WindowSample>& samples);

struct LoaderOptions {
  int64_t batch_size = 4;
  AugmentOptions augment;
  uint64_t augment_seed = 0;  // AugmentSeed(augment_seed, epoch, index) per window
  size_t prefetch = 2;        // batches kept ready by the Prefetcher
  void Check() const;         // batch_size >= 1, prefetch >= 1, augment.Check()
};

// Stateless mapping position -> batch: Load(p) returns the same batch whenever it is called
// (given the same dataset, sampler configuration and options). Thread-safe.
class BatchLoader {
 public:
  BatchLoader(const ShardDataset& dataset, const DistributedSampler& sampler, LoaderOptions options);
  int64_t StepsPerEpoch() const { return steps_per_epoch_; }
  const LoaderOptions& options() const { return options_; }
  std::vector<int64_t> BatchIndices(const SamplerPosition& position) const;
  Batch Load(const SamplerPosition& position) const;

 private:
  const ShardDataset& dataset_;
  LoaderOptions options_;
  mutable std::mutex mutex_;
  mutable DistributedSampler sampler_;  // epoch cache, guarded by mutex_
  int64_t steps_per_epoch_;
};

// Loads `num_batches` consecutive batches starting at `start` (rolling over epochs) on a background
// thread; Next() returns them in order, nullopt at the end, and rethrows loading errors. The loader
// (and its dataset) must outlive the Prefetcher; destroying the Prefetcher stops and joins its thread.
class Prefetcher {
 public:
  Prefetcher(const BatchLoader& loader, SamplerPosition start, int64_t num_batches);
  std::optional<Batch> Next() { return queue_->Next(); }
  void Stop() { queue_->Stop(); }

 private:
  std::unique_ptr<PrefetchQueue<Batch>> queue_;
};

}  // namespace rdvo::pipeline
