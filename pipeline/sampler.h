// DistributedSampler: which windows each MPI rank reads in an epoch.
//
// Every epoch has one global permutation of [0, dataset_size) (identity without shuffle), the same on
// every rank: Fisher-Yates driven by std::mt19937_64 seeded with seed + epoch (j = rng() % (i + 1),
// so it does not depend on the standard library's distributions). The permutation is padded by
// wrap-around to world * ceil(size / world) entries and rank r takes entries r, r + world, ...
// so every rank gets exactly NumPerRank() = ceil(size / world) indices, the ranks' sets are disjoint
// whenever size % world == 0, and together they cover the whole dataset.
//
// Batches: step k of an epoch uses the rank's entries [k B, (k + 1) B), wrapping around to the
// start of the rank's list for the last step, so every batch has exactly B windows and
// StepsPerEpoch(B) = ceil(NumPerRank() / B) is the same on every rank.
//
// SamplerPosition (epoch, step) is all the state: a resumed run that restores it yields the same
// batches (and, through AugmentSeed, the same augmentation) as an uninterrupted one.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <vector>

namespace rdvo::pipeline {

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
  std::vector<int64_t> indices_;
};

}  // namespace rdvo::pipeline
