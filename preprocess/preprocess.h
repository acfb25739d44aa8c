// The `rdvo preprocess` job: readers -> keyframes -> resize + K scaling -> windows -> HDF5 shards +
// manifest.json. Deterministic: the shard plan depends only on the input listing and the options,
// so any --task-index/--task-count split writes the same shards as one job.
#pragma once

#include <opencv2/core.hpp>

#include <nlohmann/json.hpp>

#include <functional>
#include <string>
#include <vector>

#include "preprocess/keyframes.h"
#include "preprocess/manifest.h"
#include "preprocess/shard.h"
#include "preprocess/source.h"

namespace rdvo::preprocess {

struct PreprocessOptions {
  // Exactly one source.
  std::string kitti_raw;              // root of KITTI raw
  std::vector<std::string> drives;    // raw drive filter
  std::vector<int> raw_cameras = {2};
  std::string depth_source = "auto";  // raw: auto | none | velodyne | npz
  std::string kitti_odom;             // root of KITTI odometry
  std::vector<std::string> sequences;
  std::vector<int> odom_cameras = {2};
  FolderReaderOptions folder;         // used when folder.images is set

  std::string out_dir;
  double min_baseline = 0.3;          // metres; needs poses
  bool min_baseline_explicit = false; // the user asked for it (refused without poses)
  double min_flow_px = -1;            // > 0: image-motion rule instead (frames without poses)
  int seq_len = 10, stride = 1;       // stride: in keyframes (kKeyframes) or raw frames (kPerFrame)
  // kKeyframes: one keyframe thinning per drive, windows of seq_len consecutive keyframes.
  // kPerFrame: a window starts at every stride-th raw frame, grown greedily (MakePerFrameWindows);
  // needs poses. Stored in ConfigJson only when kPerFrame, so default shards are unchanged.
  WindowSampling window_sampling = WindowSampling::kKeyframes;
  int height = 128, width = 416;
  int compression_level = 2;         // ChunkFilters (chunk_codec.h): 1..3 ISA-L, 4..9 zlib, 0 none
  bool shuffle = true;
  double shard_size_mb = 1024;        // cap on a shard's uncompressed frame bytes (whole drives)
  int jobs = 1;                       // drives in parallel
  int threads = 1;                    // frames of a drive in parallel (decode, resize, compress), per job
  int task_index = 0, task_count = 1;
  bool progress = true;

  void Check() const;
  // Everything that changes the output (stored in every shard and the manifest).
  nlohmann::json ConfigJson() const;
};

// Drives of the chosen source, in deterministic order.
std::vector<DriveSource> ListSources(const PreprocessOptions& options);

struct ProcessedDrive {
  EncodedDrive drive;  // frames/depth as HDF5 chunks (none when the drive has no window)
  int64_t source_frames = 0;
};
// Keyframes (or, per-frame, every raw frame some window uses), image decode + INTER_AREA resize, K
// scaling, depth at output resolution, windows (indices into the stored frames), and the frames encoded
// for the shard (compressed, checksummed) on options.threads threads.
ProcessedDrive ProcessDrive(const DriveSource& drive, const PreprocessOptions& options);
// RGB uint8 image resized with INTER_AREA (a copy if the size is unchanged).
cv::Mat ResizeImage(const cv::Mat& rgb, int width, int height);

struct ShardPlan {
  std::string file_name;          // shard_00000.h5
  std::vector<size_t> drive_indices;
};
// Groups consecutive whole drives while their source frame count x H x W x 3 stays under the cap.
std::vector<ShardPlan> PlanShards(const std::vector<DriveSource>& drives, const PreprocessOptions& options);

struct PreprocessResult {
  Manifest manifest;
  std::string manifest_path;
  int shards_written = 0, shards_skipped = 0;
  // Drives left out because no window of seq_len frames could be formed (warned on stderr).
  int drives_skipped = 0;
  std::vector<std::string> skipped_drives;
  int64_t source_frames = 0, kept_frames = 0;
  double seconds = 0;
};
PreprocessResult RunPreprocess(const PreprocessOptions& options);

// Name of the manifest written by task i of n ("manifest.json" when n == 1).
std::string TaskManifestName(int task_index, int task_count);
// Merges out_dir/manifest.task-*-of-N.json (all N present) into out_dir/manifest.json.
Manifest MergeTaskManifests(const std::string& out_dir);

// Runs fn(0), ..., fn(n-1) on `threads` threads (the caller's included), each index once. The first
// exception thrown is rethrown here once every thread has stopped (no new index starts after it).
void ParallelFor(size_t n, int threads, const std::function<void(size_t)>& fn);

}  // namespace rdvo::preprocess
