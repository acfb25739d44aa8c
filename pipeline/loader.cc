#include "pipeline/loader.h"

#include <stdexcept>
#include <string>

namespace rdvo::pipeline {

Batch Collate(const std::vector<WindowSample>& samples) {
  if (samples.empty()) throw std::invalid_argument("Collate: no samples");
  const auto& first = samples.front().images;
  TORCH_CHECK(first.dim() == 4 && first.size(1) == 3, "Collate: images must be [T, 3, H, W], got ", first.sizes());
  const int64_t T = first.size(0), H = first.size(2), W = first.size(3);
  Batch batch;
  std::vector<torch::Tensor> images, K, poses, depth;
  std::vector<uint8_t> has_depth;
  for (const WindowSample& s : samples) {
    if (!s.images.defined() || s.images.sizes() != first.sizes())
      throw std::invalid_argument("Collate: window " + std::to_string(s.index) +
                                  " has a different shape from window " + std::to_string(samples.front().index));
    images.push_back(s.images);
    K.push_back(s.K);
    poses.push_back(s.T_world_cam);
    if (s.has_depth && s.depth.defined()) {
      TORCH_CHECK(s.depth.sizes() == at::IntArrayRef({T, 1, H, W}), "Collate: depth of window ", s.index,
                  " is ", s.depth.sizes());
      depth.push_back(s.depth);
      has_depth.push_back(1);
    } else {
      depth.push_back(torch::zeros({T, 1, H, W}, torch::kFloat32));
      has_depth.push_back(0);
    }
    batch.indices.push_back(s.index);
  }
  batch.images = torch::stack(images);
  batch.K = torch::stack(K);
  batch.T_world_cam = torch::stack(poses);
  batch.depth = torch::stack(depth);
  batch.has_depth = torch::tensor(std::vector<int64_t>(has_depth.begin(), has_depth.end()), torch::kInt64).to(torch::kBool);
  return batch;
}

void LoaderOptions::Check() const {
  if (batch_size < 1) throw std::invalid_argument("LoaderOptions: batch_size must be >= 1, got " + std::to_string(batch_size));
  if (prefetch < 1) throw std::invalid_argument("LoaderOptions: prefetch must be >= 1");
  augment.Check();
}

BatchLoader::BatchLoader(const ShardDataset& dataset, const DistributedSampler& sampler, LoaderOptions options)
    : dataset_(dataset), options_(options), sampler_(sampler) {
  options_.Check();
  if (sampler.dataset_size() != dataset.size())
    throw std::invalid_argument("BatchLoader: the sampler covers " + std::to_string(sampler.dataset_size()) +
                                " windows but the dataset has " + std::to_string(dataset.size()));
  steps_per_epoch_ = sampler_.StepsPerEpoch(options_.batch_size);
}

std::vector<int64_t> BatchLoader::BatchIndices(const SamplerPosition& position) const {
  std::lock_guard<std::mutex> lock(mutex_);
  sampler_.SetEpoch(position.epoch);
  return sampler_.BatchIndices(position.step, options_.batch_size);
}

Batch BatchLoader::Load(const SamplerPosition& position) const {
  const std::vector<int64_t> indices = BatchIndices(position);
  std::vector<WindowSample> samples;
  samples.reserve(indices.size());
  for (int64_t i : indices) {
    WindowSample s = dataset_.Get(i);
    const AugmentParams params =
        SampleAugmentParams(options_.augment, AugmentSeed(options_.augment_seed, position.epoch, i));
    if (!params.identity()) ApplyAugment(&s, params);
    samples.push_back(std::move(s));
  }
  Batch batch = Collate(samples);
  batch.position = position;
  return batch;
}

Prefetcher::Prefetcher(const BatchLoader& loader, SamplerPosition start, int64_t num_batches) {
  const int64_t steps = loader.StepsPerEpoch();
  if (start.step < 0 || start.step >= steps)
    throw std::invalid_argument("Prefetcher: start step " + std::to_string(start.step) + " outside [0, " +
                                std::to_string(steps) + ")");
  const int64_t first = static_cast<int64_t>(start.epoch) * steps + start.step;
  queue_ = std::make_unique<PrefetchQueue<Batch>>(
      [&loader, first, steps](int64_t k) {
        const int64_t global = first + k;
        SamplerPosition p;
        p.epoch = static_cast<int>(global / steps);
        p.step = global % steps;
        return loader.Load(p);
      },
      num_batches, loader.options().prefetch);
}

}  // namespace rdvo::pipeline
