#include "pipeline/shard_dataset.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>

#include "preprocess/shard.h"

namespace rdvo::pipeline {

ShardDataset::ShardDataset(const std::string& manifest_or_dir, DatasetOptions options) : options_(options) {
  options_.Check();
  manifest_ = preprocess::ReadManifest(manifest_or_dir);
  if (manifest_.shards.empty())
    throw std::runtime_error("ShardDataset: " + manifest_.root + "/manifest.json lists no shards");
  for (size_t s = 0; s < manifest_.shards.size(); ++s) {
    const preprocess::ManifestShard& entry = manifest_.shards[s];
    auto reader = std::make_unique<preprocess::ShardReader>(entry.path, options_.verify_checksums);
    if (options_.verify_checksums && !entry.checksum.empty() && reader->ContentChecksum() != entry.checksum)
      throw std::runtime_error("ShardDataset: " + entry.path + ": content checksum " + reader->ContentChecksum() +
                               " differs from the manifest's " + entry.checksum + " (stale or modified shard)");
    const auto& drives = reader->drives();
    int64_t shard_windows = 0;
    for (size_t d = 0; d < drives.size(); ++d) {
      const preprocess::DriveMeta& meta = drives[d];
      const auto count = static_cast<int64_t>(meta.windows.size());
      shard_windows += count;
      if (count == 0) continue;
      if (seq_len_ == 0) {
        seq_len_ = meta.seq_len;
        height_ = meta.height;
        width_ = meta.width;
      } else if (meta.seq_len != seq_len_ || meta.height != height_ || meta.width != width_) {
        throw std::runtime_error("ShardDataset: " + entry.path + ": drive " + meta.name + " has seq_len " +
                                 std::to_string(meta.seq_len) + " at " + std::to_string(meta.width) + "x" +
                                 std::to_string(meta.height) + ", but earlier drives have seq_len " +
                                 std::to_string(seq_len_) + " at " + std::to_string(width_) + "x" +
                                 std::to_string(height_));
      }
      any_depth_ = any_depth_ || meta.has_depth;
      ranges_.push_back({s, d, total_windows_, count});
      total_windows_ += count;
    }
    if (entry.windows != shard_windows)
      throw std::runtime_error("ShardDataset: " + entry.path + " holds " + std::to_string(shard_windows) +
                               " windows but the manifest says " + std::to_string(entry.windows));
    readers_.push_back(std::move(reader));
  }
  if (total_windows_ == 0) throw std::runtime_error("ShardDataset: " + manifest_.root + " has no windows");
}

ShardDataset::~ShardDataset() = default;

ShardDataset::WindowRef ShardDataset::Locate(int64_t i) const {
  if (i < 0 || i >= total_windows_)
    throw std::out_of_range("ShardDataset: window " + std::to_string(i) + " outside [0, " +
                            std::to_string(total_windows_) + ")");
  const auto it = std::upper_bound(ranges_.begin(), ranges_.end(), i,
                                   [](int64_t v, const DriveRange& r) { return v < r.first; });
  const DriveRange& r = *(it - 1);
  return {r.shard, r.drive, i - r.first};
}

WindowSample ShardDataset::Get(int64_t i) const {
  const WindowRef ref = Locate(i);
  const preprocess::ShardReader& reader = *readers_[ref.shard];
  const preprocess::DriveMeta& meta = reader.drives()[ref.drive];
  const std::vector<int32_t>& frames = meta.windows[static_cast<size_t>(ref.window)];
  const auto T = static_cast<int64_t>(frames.size());
  const int64_t H = meta.height, W = meta.width;

  WindowSample sample;
  sample.index = i;
  sample.drive = meta.name;
  sample.has_depth = meta.has_depth && options_.load_depth;
  auto images_u8 = torch::empty({T, H, W, 3}, torch::kUInt8);
  auto T_world_cam = torch::empty({T, 4, 4}, torch::kFloat64);
  torch::Tensor depth;
  if (sample.has_depth) depth = torch::empty({T, 1, H, W}, torch::kFloat32);
  for (int64_t t = 0; t < T; ++t) {
    const int64_t f = frames[static_cast<size_t>(t)];
    sample.frames.push_back(f);
    const cv::Mat image = reader.ReadImage(ref.drive, f);
    if (image.rows != H || image.cols != W || image.type() != CV_8UC3)
      throw std::runtime_error("ShardDataset: " + reader.path() + ": frame " + std::to_string(f) + " of drive " +
                               meta.name + " is not a " + std::to_string(W) + "x" + std::to_string(H) + " RGB image");
    cv::Mat contiguous = image.isContinuous() ? image : image.clone();
    std::memcpy(images_u8[t].data_ptr<uint8_t>(), contiguous.data, static_cast<size_t>(H * W * 3));
    const Eigen::Matrix4d& pose = meta.T_world_cam[static_cast<size_t>(f)];
    auto acc = T_world_cam.accessor<double, 3>();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) acc[t][r][c] = pose(r, c);
    if (sample.has_depth) {
      cv::Mat d = reader.ReadDepth(ref.drive, f);
      if (d.rows != H || d.cols != W || d.type() != CV_32F)
        throw std::runtime_error("ShardDataset: " + reader.path() + ": depth of frame " + std::to_string(f) +
                                 " of drive " + meta.name + " is not a " + std::to_string(W) + "x" +
                                 std::to_string(H) + " float map");
      if (!d.isContinuous()) d = d.clone();
      std::memcpy(depth[t].data_ptr<float>(), d.data, static_cast<size_t>(H * W) * sizeof(float));
    }
  }
  sample.images = images_u8.permute({0, 3, 1, 2}).to(torch::kFloat32).div_(255.0).contiguous();
  sample.T_world_cam = T_world_cam;
  sample.depth = depth;
  auto K = torch::empty({3, 3}, torch::kFloat64);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K[r][c] = meta.K(r, c);
  sample.K = K.to(torch::kFloat32);
  return sample;
}

}  // namespace rdvo::pipeline
