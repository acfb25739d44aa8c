// HDF5 shards: keyframes of whole drives stored once, plus a window index table.
// Layout and format version: docs/shard_format.md. Writing and reading are serialised through
// Hdf5Mutex() (Debian's HDF5 is built without thread safety).
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "preprocess/chunk_codec.h"

namespace rdvo::preprocess {

// Bumped whenever the on-disk layout changes; ShardReader reads this version and the older ones it lists
// (docs/shard_format.md): 2 stores gray drives as one channel, 1 stored every drive as RGB.
constexpr int kShardFormatVersion = 2;
constexpr int kOldestReadableShardFormatVersion = 1;
// Depth is stored as uint16 metres * kDepthScale (0 = no value), as rdvo's depth PNGs.
constexpr double kDepthScale = 256.0;

// Limits the reader enforces on a shard's metadata before allocating anything (far above real data:
// KITTI images are 1242x375, its longest drive ~5k frames); a shard beyond them is refused as corrupt.
constexpr int kMaxShardImageSide = 1 << 15;
constexpr int kMaxShardSeqLen = 1 << 12;
constexpr int64_t kMaxShardDriveFrames = int64_t{1} << 20;
constexpr size_t kMaxShardPathLength = 4096;

// The one mutex every HDF5 call in rdvo goes through.
std::mutex& Hdf5Mutex();

struct DriveMeta {
  std::string name;
  int height = 0, width = 0;
  int channels = 3;  // of the stored frames: 3 (RGB) or 1 (a gray source; ShardReader::ReadImage replicates it)
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // at stored resolution
  std::vector<Eigen::Matrix4d> T_world_cam;          // one per stored frame (NaN if !has_poses)
  std::vector<int64_t> source_index;                 // frame index in the source sequence
  std::vector<std::string> source_files;             // source image path, relative to the input root
  std::vector<double> timestamps;                    // seconds (NaN when the source has none)
  bool has_depth = false;
  bool has_poses = true;
  int seq_len = 0;
  std::vector<std::vector<int32_t>> windows;  // [W][seq_len] frame indices into this drive's keyframes

  int64_t num_frames() const { return static_cast<int64_t>(source_index.size()); }
  void Check() const;  // sizes consistent, windows in range and increasing
};

struct ShardWriterOptions {
  int compression_level = 2;  // 0..9 (0 = no compression filter): ChunkFilters in chunk_codec.h
  bool shuffle = true;        // HDF5 shuffle filter (only with compression)
  nlohmann::json config;      // preprocessing config, stored as the "config" attribute
  void Check() const;
  ChunkFilters filters() const { return {compression_level, shuffle}; }  // of the frames and depth chunks
};

// Content summary of one written shard (for the manifest).
struct ShardSummary {
  std::string path;
  std::vector<std::string> drives;
  std::vector<int64_t> drive_frames, drive_windows;
  std::vector<std::string> skipped_drives;
  int64_t frames = 0, windows = 0;
  std::string checksum;  // "crc32:xxxxxxxx" over the per-dataset checksums, in order
  int64_t bytes = 0;
};

// One stored frame (or depth map): its HDF5 chunk through the frames/depth filter pipeline and the
// CRC-32 and size of its raw bytes.
struct EncodedFrame {
  std::vector<uint8_t> chunk;
  uint32_t crc32 = 0;
  size_t raw_bytes = 0;  // H*W*channels (image) or H*W*2 (depth): checked against the drive by the writer
};

// A drive ready for ShardWriter::AddEncodedDrive: compression and checksums done, no HDF5 call made,
// so drives and frames are encoded in worker threads while the writer holds the HDF5 lock briefly.
struct EncodedDrive {
  DriveMeta meta;
  ChunkFilters filters;
  std::vector<EncodedFrame> frames;  // uint8 [H,W,meta.channels] each: RGB, or gray for a gray drive
  std::vector<EncodedFrame> depths;  // uint16 metres*256 [H,W] each (empty unless meta.has_depth)
};

// image: continuous CV_8UC3 RGB or CV_8UC1 gray of height x width. depth: CV_32F metres (0, negative or
// non-finite = none), quantised to uint16 metres*256. Both thread-safe; throw std::invalid_argument on a
// bad type.
EncodedFrame EncodeImage(const cv::Mat& image, int height, int width, const ChunkFilters& filters);
EncodedFrame EncodeDepth(const cv::Mat& depth, int height, int width, const ChunkFilters& filters);
// Checks meta and the counts, then encodes every frame (on this thread).
EncodedDrive EncodeDrive(const DriveMeta& meta, const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& depths,
                         const ChunkFilters& filters);

// Writes `path` through a temporary name in the same folder; Finish() renames it into place.
// A writer destroyed without Finish() removes its temporary file.
class ShardWriter {
 public:
  ShardWriter(const std::string& path, ShardWriterOptions options);
  ~ShardWriter();
  ShardWriter(const ShardWriter&) = delete;
  ShardWriter& operator=(const ShardWriter&) = delete;

  // images: CV_8UC3 RGB, meta.height x meta.width; depths: CV_32F metres (empty unless has_depth).
  // (= AddEncodedDrive(EncodeDrive(meta, images, depths, the writer's filters))).
  void AddDrive(const DriveMeta& meta, const std::vector<cv::Mat>& images,
                const std::vector<cv::Mat>& depths);
  // drive.filters must equal the writer's compression options.
  void AddEncodedDrive(const EncodedDrive& drive);
  // Records a planned drive that was left out (fewer keyframes than seq_len): stored in the optional
  // root attribute "skipped_drives" so that a rerun recognises the shard as complete.
  void AddSkippedDrive(const std::string& name);
  ShardSummary Finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class ShardReader {
 public:
  // Throws naming the file (and dataset) when the file is not a valid shard or a checksum fails.
  // With verify_checksums, small datasets are checked on open and each frame/depth on read.
  explicit ShardReader(const std::string& path, bool verify_checksums = true);
  ~ShardReader();
  ShardReader(ShardReader&&) noexcept;
  ShardReader& operator=(ShardReader&&) noexcept;

  const std::string& path() const;
  const std::vector<DriveMeta>& drives() const;
  const nlohmann::json& config() const;        // preprocessing config attribute
  const std::string& rdvo_version() const;
  const std::vector<std::string>& skipped_drives() const;  // see ShardWriter::AddSkippedDrive
  int format_version() const;
  int compression_level() const;                // of the frames dataset (0 = none)

  cv::Mat ReadImage(size_t drive, int64_t frame) const;  // CV_8UC3, RGB channel order (gray: 3 equal channels)
  cv::Mat ReadDepth(size_t drive, int64_t frame) const;  // CV_32F metres, 0 = missing; empty if !has_depth

  // Reads every dataset and checks all checksums; throws naming file and dataset on the first error.
  void VerifyAll() const;
  // Same content checksum as ShardSummary::checksum (from the stored per-dataset checksums).
  std::string ContentChecksum() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// CRC-32 (IEEE, zlib's crc32) of a byte range, chainable through `crc`.
uint32_t Crc32(const void* data, size_t size, uint32_t crc = 0);
// The CRC-32 of A followed by B from crc(A), crc(B) and B's length (zlib's crc32_combine).
uint32_t Crc32Combine(uint32_t crc_a, uint32_t crc_b, size_t size_b);

}  // namespace rdvo::preprocess
