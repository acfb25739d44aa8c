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
  const std::vector<int64_t> perm = Permutation(epoch);
  const int64_t n = NumPerRank();
  indices_.resize(static_cast<size_t>(n));
  for (int64_t k = 0; k < n; ++k) {
    const int64_t padded = rank_ + k * world_;
    indices_[static_cast<size_t>(k)] = perm[static_cast<size_t>(padded % size_)];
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
  std::vector<int64_t> out(static_cast<size_t>(batch));
  const auto n = static_cast<int64_t>(indices_.size());
  for (int64_t j = 0; j < batch; ++j) out[static_cast<size_t>(j)] = indices_[static_cast<size_t>((step * batch + j) % n)];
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
