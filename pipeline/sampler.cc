#include "pipeline/sampler.h"

#include <random>
#include <stdexcept>
#include <string>
#include <utility>

namespace rdvo::pipeline {

SamplerPosition SamplerPosition::Next(int64_t steps_per_epoch) const {
  if (steps_per_epoch < 1) throw std::invalid_argument("SamplerPosition::Next: steps_per_epoch must be >= 1");
  SamplerPosition next = *this;
  if (++next.step >= steps_per_epoch) {
    next.step = 0;
    ++next.epoch;
  }
  return next;
}

int64_t StepsLeftInEpoch(int64_t dataset_size, int64_t start, int64_t global_batch) {
  if (dataset_size < 1 || start < 0 || global_batch < 1)
    throw std::invalid_argument("StepsLeftInEpoch: need dataset_size >= 1, start >= 0, global_batch >= 1 (got " +
                                std::to_string(dataset_size) + ", " + std::to_string(start) + ", " +
                                std::to_string(global_batch) + ")");
  if (start >= dataset_size) return 0;
  return (dataset_size - start + global_batch - 1) / global_batch;
}

DistributedSampler::DistributedSampler(int64_t dataset_size, int rank, int world, uint64_t seed, bool shuffle)
    : size_(dataset_size), rank_(rank), world_(world), seed_(seed), shuffle_(shuffle) {
  if (dataset_size < 1)
    throw std::invalid_argument("DistributedSampler: the dataset is empty (dataset_size = " +
                                std::to_string(dataset_size) + ")");
  if (world < 1 || rank < 0 || rank >= world)
    throw std::invalid_argument("DistributedSampler: need 0 <= rank < world (rank " + std::to_string(rank) +
                                ", world " + std::to_string(world) + ")");
  SetEpoch(0);
}

std::vector<int64_t> DistributedSampler::Permutation(int epoch) const {
  std::vector<int64_t> perm(static_cast<size_t>(size_));
  for (int64_t i = 0; i < size_; ++i) perm[static_cast<size_t>(i)] = i;
  if (shuffle_) {
    std::mt19937_64 rng(seed_ + static_cast<uint64_t>(static_cast<int64_t>(epoch)));
    for (int64_t i = size_ - 1; i > 0; --i) {
      const auto j = static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1));
      std::swap(perm[static_cast<size_t>(i)], perm[static_cast<size_t>(j)]);
    }
  }
  return perm;
}

void DistributedSampler::SetEpoch(int epoch) {
  if (epoch == epoch_ && !indices_.empty()) return;
  epoch_ = epoch;
  perm_ = Permutation(epoch);
  const int64_t n = NumPerRank();
  indices_.resize(static_cast<size_t>(n));
  for (int64_t k = 0; k < n; ++k) {
    const int64_t padded = rank_ + k * world_;
    indices_[static_cast<size_t>(k)] = perm_[static_cast<size_t>(padded % size_)];
  }
}

int64_t DistributedSampler::NumPerRank() const { return (size_ + world_ - 1) / world_; }

int64_t DistributedSampler::StepsPerEpoch(int64_t batch) const {
  if (batch < 1) throw std::invalid_argument("DistributedSampler: batch must be >= 1 (got " + std::to_string(batch) + ")");
  return (NumPerRank() + batch - 1) / batch;
}

std::vector<int64_t> DistributedSampler::BatchIndices(int64_t step, int64_t batch) const {
  const int64_t steps = StepsPerEpoch(batch);
  if (step < 0 || step >= steps)
    throw std::out_of_range("DistributedSampler: step " + std::to_string(step) + " outside [0, " +
                            std::to_string(steps) + ")");
  GlobalBatch g;
  g.world = world_;
  g.batch = batch;
  return MicroBatchIndices(step * batch * world_, g, rank_, 0);
}

std::vector<int64_t> DistributedSampler::MicroBatchIndices(int64_t start, const GlobalBatch& g, int rank,
                                                           int64_t micro) const {
  if (g.world < 1 || g.batch < 1 || g.accumulate < 1)
    throw std::invalid_argument("DistributedSampler: world, batch and accumulate must be >= 1");
  if (rank < 0 || rank >= g.world || micro < 0 || micro >= g.accumulate)
    throw std::out_of_range("DistributedSampler: rank " + std::to_string(rank) + " / micro-batch " +
                            std::to_string(micro) + " outside world " + std::to_string(g.world) + " x accumulate " +
                            std::to_string(g.accumulate));
  if (start < 0 || start >= size_)
    throw std::out_of_range("DistributedSampler: epoch position " + std::to_string(start) + " outside [0, " +
                            std::to_string(size_) + ")");
  std::vector<int64_t> out(static_cast<size_t>(g.batch));
  const int64_t base = start + micro * g.world * g.batch + rank;
  for (int64_t j = 0; j < g.batch; ++j)
    out[static_cast<size_t>(j)] = perm_[static_cast<size_t>((base + j * g.world) % size_)];
  return out;
}

std::vector<int64_t> DistributedSampler::GlobalStepIndices(int64_t start, const GlobalBatch& g) const {
  if (start < 0 || start >= size_)
    throw std::out_of_range("DistributedSampler: epoch position " + std::to_string(start) + " outside [0, " +
                            std::to_string(size_) + ")");
  std::vector<int64_t> out(static_cast<size_t>(g.size()));
  for (int64_t q = 0; q < g.size(); ++q) out[static_cast<size_t>(q)] = perm_[static_cast<size_t>((start + q) % size_)];
  return out;
}

nlohmann::json DistributedSampler::ToJson(const SamplerPosition& position) const {
  return nlohmann::json{{"epoch", position.epoch}, {"step", position.step}, {"dataset_size", size_},
                        {"world", world_},         {"seed", seed_},         {"shuffle", shuffle_}};
}

SamplerPosition DistributedSampler::PositionFromJson(const nlohmann::json& j) const {
  auto mismatch = [&](const std::string& key, const std::string& found, const std::string& expected) {
    throw std::runtime_error("sampler state: " + key + " is " + found + " in the saved state but " + expected +
                             " now; the data order would differ, refusing to resume");
  };
  try {
    if (j.at("dataset_size").get<int64_t>() != size_)
      mismatch("dataset_size", std::to_string(j.at("dataset_size").get<int64_t>()), std::to_string(size_));
    if (j.at("world").get<int>() != world_)
      mismatch("world", std::to_string(j.at("world").get<int>()), std::to_string(world_));
    if (j.at("seed").get<uint64_t>() != seed_)
      mismatch("seed", std::to_string(j.at("seed").get<uint64_t>()), std::to_string(seed_));
    if (j.at("shuffle").get<bool>() != shuffle_)
      mismatch("shuffle", j.at("shuffle").get<bool>() ? "true" : "false", shuffle_ ? "true" : "false");
    SamplerPosition p;
    p.epoch = j.at("epoch").get<int>();
    p.step = j.at("step").get<int64_t>();
    if (p.epoch < 0 || p.step < 0) throw std::runtime_error("sampler state: negative epoch or step");
    return p;
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(std::string("sampler state: malformed JSON: ") + e.what());
  }
}

}  // namespace rdvo::pipeline
