// ShardDataset: the windows of a preprocessed dataset (manifest + HDF5 shards) as tensors.
//
// Window i enumerates all windows of all shards in manifest order (shard, then drive, then the
// drive's window table). Frames are read through preprocess::ShardReader (which serialises HDF5
// calls, so Get may be called from the prefetch thread while the main thread does other work).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "preprocess/manifest.h"

namespace rdvo::preprocess {
class ShardReader;
}

namespace rdvo::pipeline {

struct DatasetOptions {
  bool verify_checksums = true;  // ShardReader checksums + manifest checksum == shard content checksum
  bool load_depth = true;        // false: depth stays undefined even where the shard has it
  void Check() const {}
};

struct WindowSample {
  torch::Tensor images;       // [T, 3, H, W] float32 in [0, 1], RGB
  torch::Tensor K;            // [3, 3] float32, at H x W
  torch::Tensor T_world_cam;  // [T, 4, 4] float64
  torch::Tensor depth;        // [T, 1, H, W] float32 metres, 0 = missing; undefined unless has_depth
  bool has_depth = false;
  int64_t index = -1;          // window index in the dataset
  std::string drive;           // drive name
  std::vector<int64_t> frames; // keyframe indices within the drive (time order)
};

class ShardDataset {
 public:
  // manifest_or_dir: a manifest.json or a folder holding one. Throws std::runtime_error naming the
  // file when a shard is missing, its content checksum differs from the manifest, or the shards
  // disagree on resolution or window length.
  explicit ShardDataset(const std::string& manifest_or_dir, DatasetOptions options = {});
  ~ShardDataset();
  ShardDataset(const ShardDataset&) = delete;
  ShardDataset& operator=(const ShardDataset&) = delete;

  int64_t size() const { return total_windows_; }
  // Throws std::out_of_range outside [0, size()).
  WindowSample Get(int64_t i) const;

  int seq_len() const { return seq_len_; }
  int height() const { return height_; }
  int width() const { return width_; }
  bool any_depth() const { return any_depth_; }
  const preprocess::Manifest& manifest() const { return manifest_; }

  struct WindowRef {
    size_t shard = 0, drive = 0;
    int64_t window = 0;  // index into the drive's window table
  };
  WindowRef Locate(int64_t i) const;

 private:
  struct DriveRange {
    size_t shard, drive;
    int64_t first;  // global index of the drive's first window
    int64_t count;
  };
  DatasetOptions options_;
  preprocess::Manifest manifest_;
  std::vector<std::unique_ptr<preprocess::ShardReader>> readers_;
  std::vector<DriveRange> ranges_;
  int64_t total_windows_ = 0;
  int seq_len_ = 0, height_ = 0, width_ = 0;
  bool any_depth_ = false;
};

}  // namespace rdvo::pipeline
