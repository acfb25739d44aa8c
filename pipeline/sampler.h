// DistributedSampler: which windows each MPI rank reads in an epoch.
//
// Every epoch has one global permutation of [0, dataset_size) (identity without shuffle), the same on
// every rank: Fisher-Yates driven by std::mt19937_64 seeded with seed + epoch (j = rng() % (i + 1),
// so it does not depend on the standard library's distributions). The permutation is padded by
// wrap-around to world * ceil(size / world) entries and rank r takes entries r, r + world, ...
// so every rank gets exactly NumPerRank() = ceil(size / world) indices, the ranks' sets are disjoint
// whenever size % world == 0, and together they cover the whole dataset.
//
// Batches (the elastic layout): an epoch reads its permutation front to back in global steps of
// G = world * batch * accumulate windows (GlobalBatch). The step that starts at epoch position s
// (windows of the epoch already consumed) gives rank r, micro-batch a (gradient accumulation), item j
// the permutation entry at s + a * world * batch + j * world + r; an entry past the end (only in the
// epoch's last step) reads perm[p % dataset_size], i.e. is padded from the epoch's start, so every
// batch has exactly `batch` windows. With accumulate 1 and s = k * world * batch, rank r reads its own
// strided list (Indices()) in order: step k = entries [k B, (k + 1) B) of it.
// StepsPerEpoch(B) = ceil(dataset_size / (world B)) = ceil(NumPerRank() / B), the same on every rank.
//
// The epoch position (not the step) is the state of an epoch: a run resumed with another world size,
// batch or accumulation reads the remaining entries [s, dataset_size) in its own blocks, so the
// windows seen before and after the interruption are exactly one epoch (plus the padding of the last
// step), whatever the rank counts. SamplerPosition (epoch, step) is the fixed-batch form the
// BatchLoader uses (position = step * world * batch).
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <vector>

namespace rdvo::pipeline {

// Windows per global step: world ranks x batch windows x accumulate micro-batches.
struct GlobalBatch {
  int world = 1;
  int64_t batch = 1;
  int64_t accumulate = 1;
  int64_t size() const { return static_cast<int64_t>(world) * batch * accumulate; }
};

// Global steps left in an epoch of dataset_size windows from epoch position `start`:
// ceil((dataset_size - start) / global_batch); 0 when start >= dataset_size. Throws unless
// dataset_size >= 1, start >= 0 and global_batch >= 1.
int64_t StepsLeftInEpoch(int64_t dataset_size, int64_t start, int64_t global_batch);

struct SamplerPosition {
  int epoch = 0;
  int64_t step = 0;

  // The position after this one, rolling over to the next epoch after steps_per_epoch steps.
  SamplerPosition Next(int64_t steps_per_epoch) const;
  bool operator==(const SamplerPosition& o) const { return epoch == o.epoch && step == o.step; }
  bool operator!=(const SamplerPosition& o) const { return !(*this == o); }
};

class DistributedSampler {
 public:
  // Throws std::invalid_argument unless dataset_size >= 1, world >= 1 and 0 <= rank < world.
  DistributedSampler(int64_t dataset_size, int rank, int world, uint64_t seed, bool shuffle);

  void SetEpoch(int epoch);
  int epoch() const { return epoch_; }
  int64_t dataset_size() const { return size_; }
  int rank() const { return rank_; }
  int world() const { return world_; }

  // ceil(dataset_size / world).
  int64_t NumPerRank() const;
  // This rank's dataset indices for the current epoch (NumPerRank() of them).
  const std::vector<int64_t>& Indices() const { return indices_; }
  // ceil(NumPerRank() / batch); throws unless batch >= 1.
  int64_t StepsPerEpoch(int64_t batch) const;
  // The `batch` indices of step `step` in the current epoch (see the header comment).
  std::vector<int64_t> BatchIndices(int64_t step, int64_t batch) const;
  // The elastic layout (header comment), current epoch: rank `rank`'s micro-batch `micro` of the global
  // step starting at epoch position `start`. Throws unless 0 <= rank < g.world, 0 <= micro <
  // g.accumulate and 0 <= start < dataset_size. Independent of this sampler's own rank and world.
  std::vector<int64_t> MicroBatchIndices(int64_t start, const GlobalBatch& g, int rank, int64_t micro) const;
  // Every window of that global step (all ranks and micro-batches), in position order.
  std::vector<int64_t> GlobalStepIndices(int64_t start, const GlobalBatch& g) const;

  // The global permutation of an epoch (identical on every rank).
  std::vector<int64_t> Permutation(int epoch) const;

  // {"epoch", "step", "dataset_size", "world", "seed", "shuffle"}.
  nlohmann::json ToJson(const SamplerPosition& position) const;
  // Reads a position written by ToJson; throws std::runtime_error when dataset_size, world, seed or
  // shuffle differ from this sampler's (the batches would not be the same).
  SamplerPosition PositionFromJson(const nlohmann::json& j) const;

 private:
  int64_t size_;
  int rank_, world_;
  uint64_t seed_;
  bool shuffle_;
  int epoch_ = -1;
  std::vector<int64_t> perm_;     // Permutation(epoch_)
  std::vector<int64_t> indices_;
};

}  // namespace rdvo::pipeline
