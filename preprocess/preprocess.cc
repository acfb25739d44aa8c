// The preprocessing job (see preprocess.h).
#include "preprocess/preprocess.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <future>
#include <map>
#include <mutex>
#include <regex>
#include <set>
#include <stdexcept>
#include <thread>
#include <unistd.h>

#include "common/fault_hooks.h"
#include "geometry/camera.h"
#include "preprocess/keyframes.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

std::string FormatEta(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  const int t = static_cast<int>(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof(buf), "%dh%02dm", t / 3600, (t / 60) % 60);
  else
    std::snprintf(buf, sizeof(buf), "%dm%02ds", t / 60, t % 60);
  return buf;
}

}  // namespace

void ParallelFor(size_t n, int threads, const std::function<void(size_t)>& fn) {
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&] {
    for (size_t i; !failed && (i = next++) < n;) {
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  const size_t extra = std::min<size_t>(n, static_cast<size_t>(std::max(1, threads))) - (n > 0 ? 1 : 0);
  for (size_t t = 0; t < extra; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

void PreprocessOptions::Check() const {
  const int sources = !kitti_raw.empty() + !kitti_odom.empty() + !folder.images.empty();
  if (sources != 1)
    throw std::invalid_argument("give exactly one source: --kitti-raw ROOT, --kitti-odom ROOT or --images DIR --calib FILE");
  if (!folder.images.empty() && folder.calib.empty()) throw std::invalid_argument("--images needs --calib FILE");
  if (out_dir.empty()) throw std::invalid_argument("--out DIR is required");
  if (!(min_baseline >= 0) || !std::isfinite(min_baseline))
    throw std::invalid_argument("--min-baseline must be a finite number >= 0 (got " + std::to_string(min_baseline) +
                                " m)");
  // A window needs a target and at least one source frame (the losses warp between frames).
  if (seq_len < 2) throw std::invalid_argument("--seq-len must be >= 2 (got " + std::to_string(seq_len) + ")");
  if (stride < 1) throw std::invalid_argument("--stride must be >= 1");
  if (height < 1 || width < 1) throw std::invalid_argument("--height and --width must be >= 1");
  if (compression_level < 0 || compression_level > 9) throw std::invalid_argument("--compression must be in 0..9");
  if (!(shard_size_mb > 0)) throw std::invalid_argument("--shard-size-mb must be > 0");
  if (jobs < 1) throw std::invalid_argument("--jobs must be >= 1 (got " + std::to_string(jobs) + ")");
  if (threads < 1) throw std::invalid_argument("--threads must be >= 1 per job (got " + std::to_string(threads) + ")");
  if (task_count < 1 || task_index < 0 || task_index >= task_count)
    throw std::invalid_argument("need 0 <= --task-index < --task-count (got " + std::to_string(task_index) + " of " +
                                std::to_string(task_count) + ")");
  if (window_sampling == WindowSampling::kPerFrame && !folder.images.empty() && folder.poses.empty())
    throw std::invalid_argument("--window-sampling per-frame grows windows by the --min-baseline rule and needs "
                                "camera poses (--poses FILE); without poses use --window-sampling keyframes");
  if (!folder.images.empty() && folder.poses.empty()) {
    if (min_baseline_explicit)
      throw std::invalid_argument("--min-baseline needs camera poses (--poses FILE); without poses use --min-flow-px P "
                                  "(median optical flow in pixels at output resolution, 0 keeps every frame)");
    if (min_flow_px < 0)
      throw std::invalid_argument("no --poses given: the 0.3 m keyframe rule is impossible; pass --min-flow-px P "
                                  "(median optical flow in pixels, 0 keeps every frame)");
  }
  for (int c : raw_cameras)
    if (c != 2 && c != 3) throw std::invalid_argument("KITTI raw --camera must be 02, 03 or both");
}

nlohmann::json PreprocessOptions::ConfigJson() const {
  nlohmann::json j;
  if (!kitti_raw.empty()) {
    j["source"] = "kitti-raw";
    j["drives"] = drives;
    j["cameras"] = raw_cameras;
    j["depth_source"] = depth_source;
  } else if (!kitti_odom.empty()) {
    j["source"] = "kitti-odom";
    j["sequences"] = sequences;
    j["cameras"] = odom_cameras;
  } else {
    j["source"] = "folder";
    j["calib_row"] = folder.calib_row;
    j["pose_format"] = folder.pose_format;
    j["has_depth_dir"] = !folder.depth.empty();
    j["has_poses"] = !folder.poses.empty();
    j["name"] = folder.name;
  }
  j["min_baseline"] = min_baseline;
  j["min_flow_px"] = min_flow_px;
  j["seq_len"] = seq_len;
  j["stride"] = stride;
  j["height"] = height;
  j["width"] = width;
  j["compression_level"] = compression_level;
  j["shuffle"] = shuffle;
  j["shard_size_mb"] = shard_size_mb;
  j["shard_format_version"] = kShardFormatVersion;
  // Only when not the default: shards written with the default stay byte-identical to earlier ones
  // (and are reused by a rerun). Absent means "keyframes" (WindowSamplingName).
  if (window_sampling != WindowSampling::kKeyframes) j["window_sampling"] = ToString(window_sampling);
  j["image_resize"] = "INTER_AREA";
  j["image_channels"] = "RGB (grayscale replicated)";
  j["depth_storage"] = "uint16 metres*256, 0 = none";
  return j;
}

std::vector<DriveSource> ListSources(const PreprocessOptions& options) {
  if (!options.kitti_raw.empty()) {
    KittiRawReaderOptions o;
    o.root = options.kitti_raw;
    o.drives = options.drives;
    o.cameras = options.raw_cameras;
    o.depth = options.depth_source;
    return ListKittiRaw(o);
  }
  if (!options.kitti_odom.empty()) {
    KittiOdomReaderOptions o;
    o.root = options.kitti_odom;
    o.sequences = options.sequences;
    o.cameras = options.odom_cameras;
    return ListKittiOdom(o);
  }
  return {ReadFolder(options.folder)};
}

cv::Mat ResizeImage(const cv::Mat& rgb, int width, int height) {
  if (rgb.cols == width && rgb.rows == height) return rgb.clone();
  cv::Mat out;
  cv::resize(rgb, out, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  return out;
}

ProcessedDrive ProcessDrive(const DriveSource& drive, const PreprocessOptions& options) {
  ProcessedDrive out;
  out.source_frames = static_cast<int64_t>(drive.frames.size());
  const int W = options.width, H = options.height;
  std::vector<int> kept;
  std::vector<std::vector<int32_t>> per_frame_windows;  // raw frame indices (kPerFrame only)
  if (options.window_sampling == WindowSampling::kPerFrame) {
    if (!drive.has_poses)
      throw std::invalid_argument(drive.name + ": --window-sampling per-frame needs camera poses; this drive has none");
    std::vector<Eigen::Vector3d> centres;
    for (const auto& f : drive.frames) centres.push_back(f.T_world_cam.block<3, 1>(0, 3));
    per_frame_windows = MakePerFrameWindows(centres, options.min_baseline, options.seq_len, options.stride);
    // Store every raw frame some window uses, once, in source order.
    std::vector<char> used(drive.frames.size(), 0);
    for (const auto& w : per_frame_windows)
      for (const int32_t j : w) used[j] = 1;
    for (size_t j = 0; j < used.size(); ++j)
      if (used[j]) kept.push_back(static_cast<int>(j));
  } else if (drive.has_poses) {
    std::vector<Eigen::Vector3d> centres;
    for (const auto& f : drive.frames) centres.push_back(f.T_world_cam.block<3, 1>(0, 3));
    kept = SelectKeyframesByBaseline(centres, options.min_baseline);
  } else {
    if (options.min_baseline_explicit)
      throw std::invalid_argument(drive.name + ": --min-baseline needs poses; this drive has none (use --min-flow-px)");
    if (options.min_flow_px < 0)
      throw std::invalid_argument(drive.name + ": no poses, so the baseline rule is impossible; pass --min-flow-px P");
    kept = SelectKeyframesByFlow(
        static_cast<int>(drive.frames.size()),
        [&](int i) {
          cv::Mat gray;
          cv::cvtColor(LoadFrameImageResized(drive, drive.frames[i], W, H), gray, cv::COLOR_RGB2GRAY);
          return gray;
        },
        options.min_flow_px);
  }
  geometry::PinholeIntrinsics intr = geometry::PinholeIntrinsics::FromK(drive.K);
  const Eigen::Matrix3d K_out = intr.Resized(drive.width, drive.height, W, H).K();
  DriveMeta& m = out.drive.meta;
  m.name = drive.name;
  m.height = H;
  m.width = W;
  m.K = K_out;
  m.has_depth = drive.depth_kind != DepthKind::kNone;
  m.has_poses = drive.has_poses;
  m.seq_len = options.seq_len;
  for (const int k : kept) {
    const SourceFrame& f = drive.frames[k];
    m.T_world_cam.push_back(f.T_world_cam);
    m.source_index.push_back(f.index);
    m.source_files.push_back(f.name);
    m.timestamps.push_back(f.timestamp);
  }
  if (options.window_sampling == WindowSampling::kPerFrame) {
    std::vector<int32_t> stored_index(drive.frames.size(), -1);
    for (size_t i = 0; i < kept.size(); ++i) stored_index[kept[i]] = static_cast<int32_t>(i);
    for (auto& w : per_frame_windows)
      for (int32_t& j : w) j = stored_index[j];
    m.windows = std::move(per_frame_windows);
  } else {
    m.windows = MakeWindows(static_cast<int>(kept.size()), options.seq_len, options.stride);
  }
  m.Check();
  if (m.windows.empty()) return out;  // skipped by the caller: nothing to decode
  // Decode, resize and compress the kept frames on options.threads threads (each frame on its own;
  // only the encoded chunks are kept, 2-3x smaller than the pixels).
  // A gray drive (8-bit one-channel PNGs) is stored as one channel: a third of the bytes to compress and
  // store; ShardReader::ReadImage replicates it to RGB. Should a later frame of it turn out to be colour,
  // the whole drive is encoded again as RGB.
  const ChunkFilters& filters = out.drive.filters = {options.compression_level, options.shuffle};
  out.drive.frames.resize(kept.size());
  if (m.has_depth) out.drive.depths.resize(kept.size());
  std::atomic<bool> colour_frame{false};
  auto encode = [&](bool keep_gray) {
    ParallelFor(kept.size(), options.threads, [&](size_t i) {
      const SourceFrame& f = drive.frames[kept[i]];
      try {
        const cv::Mat image = LoadFrameImageResized(drive, f, W, H, keep_gray);
        if (keep_gray && image.channels() != 1) {
          colour_frame = true;
          return;
        }
        out.drive.frames[i] = EncodeImage(image, H, W, filters);
        if (m.has_depth) out.drive.depths[i] = EncodeDepth(LoadFrameDepth(drive, f, W, H, K_out), H, W, filters);
      } catch (const std::invalid_argument& e) {
        throw std::runtime_error(f.image_path + ": " + e.what());
      }
    });
  };
  m.channels = drive.gray ? 1 : 3;
  encode(drive.gray);
  if (colour_frame) {
    m.channels = 3;
    encode(false);
  }
  return out;
}

std::vector<ShardPlan> PlanShards(const std::vector<DriveSource>& drives, const PreprocessOptions& options) {
  const double cap = options.shard_size_mb * 1024.0 * 1024.0;
  const double frame_bytes = static_cast<double>(options.width) * options.height * 3;
  std::vector<ShardPlan> plans;
  double current = 0;
  for (size_t i = 0; i < drives.size(); ++i) {
    const double bytes = frame_bytes * static_cast<double>(drives[i].frames.size());
    if (plans.empty() || (current > 0 && current + bytes > cap)) {
      plans.emplace_back();
      current = 0;
    }
    plans.back().drive_indices.push_back(i);
    current += bytes;
  }
  for (size_t s = 0; s < plans.size(); ++s) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "shard_%05zu.h5", s);
    plans[s].file_name = buf;
  }
  return plans;
}

std::string TaskManifestName(int task_index, int task_count) {
  if (task_count == 1) return "manifest.json";
  return "manifest.task-" + std::to_string(task_index) + "-of-" + std::to_string(task_count) + ".json";
}

PreprocessResult RunPreprocess(const PreprocessOptions& options) {
  options.Check();
  const auto t0 = Clock::now();
  const std::vector<DriveSource> drives = ListSources(options);
  if (drives.empty())
    throw std::runtime_error((!options.kitti_odom.empty() ? options.kitti_odom + "/sequences" : options.kitti_raw) +
                             ": no input drives found (empty input folder)");
  {
    std::set<std::string> names;
    for (const auto& d : drives)
      if (!names.insert(d.name).second) throw std::runtime_error("two input drives are both named '" + d.name + "'");
  }
  const auto plans = PlanShards(drives, options);
  fs::create_directories(options.out_dir);
  const nlohmann::json config = options.ConfigJson();
  PreprocessResult result;
  Manifest& manifest = result.manifest;
  manifest.root = fs::absolute(options.out_dir).lexically_normal().string();
  manifest.shard_format_version = kShardFormatVersion;
  manifest.rdvo_version = RDVO_VERSION;
  manifest.config = config;
  manifest.task_index = options.task_index;
  manifest.task_count = options.task_count;

  // This task's shards (round robin over the deterministic plan).
  std::vector<const ShardPlan*> mine;
  for (size_t s = 0; s < plans.size(); ++s)
    if (static_cast<int>(s % options.task_count) == options.task_index) mine.push_back(&plans[s]);
  int64_t total_frames = 0, done_frames = 0;
  int total_drives = 0, done_drives = 0;
  for (const auto* p : mine)
    for (size_t i : p->drive_indices) {
      total_frames += static_cast<int64_t>(drives[i].frames.size());
      ++total_drives;
    }
  auto progress = [&] {
    if (!options.progress) return;
    const double el = Seconds(t0, Clock::now());
    const double fps = el > 0 ? done_frames / el : 0;
    std::fprintf(stderr, "\r[preprocess] drives %d/%d, frames %lld/%lld, %.1f frames/s, ETA %s   ", done_drives,
                 total_drives, static_cast<long long>(done_frames), static_cast<long long>(total_frames), fps,
                 FormatEta(fps > 0 ? (total_frames - done_frames) / fps : NAN).c_str());
    std::fflush(stderr);
  };

  for (const ShardPlan* plan : mine) {
    const fs::path shard_path = fs::path(manifest.root) / plan->file_name;
    std::vector<std::string> planned_names;
    for (size_t i : plan->drive_indices) planned_names.push_back(drives[i].name);
    // Rerun: reuse a complete shard with the same drives and config.
    if (fs::exists(shard_path)) {
      try {
        ShardReader existing(shard_path.string(), /*verify_checksums=*/true);
        std::vector<std::string> names;
        ManifestShard ms;
        for (const auto& d : existing.drives()) {
          names.push_back(d.name);
          ms.drives.push_back(d.name);
          ms.drive_frames.push_back(d.num_frames());
          ms.drive_windows.push_back(static_cast<int64_t>(d.windows.size()));
          ms.frames += d.num_frames();
          ms.windows += static_cast<int64_t>(d.windows.size());
        }
        // Drives skipped when the shard was written (too few keyframes) count as present.
        const std::set<std::string> skipped(existing.skipped_drives().begin(), existing.skipped_drives().end());
        std::vector<std::string> expected;
        for (const auto& n : planned_names)
          if (!skipped.count(n)) expected.push_back(n);
        const bool skipped_planned = std::all_of(skipped.begin(), skipped.end(), [&](const std::string& n) {
          return std::find(planned_names.begin(), planned_names.end(), n) != planned_names.end();
        });
        if (names == expected && skipped_planned && existing.config() == config) {
          result.drives_skipped += static_cast<int>(skipped.size());
          result.skipped_drives.insert(result.skipped_drives.end(), existing.skipped_drives().begin(),
                                       existing.skipped_drives().end());
          ms.path = shard_path.string();
          ms.checksum = existing.ContentChecksum();
          ms.bytes = static_cast<int64_t>(fs::file_size(shard_path));
          manifest.shards.push_back(ms);
          ++result.shards_skipped;
          result.kept_frames += ms.frames;
          for (size_t i : plan->drive_indices) {
            done_frames += static_cast<int64_t>(drives[i].frames.size());
            ++done_drives;
          }
          result.source_frames = done_frames;
          progress();
          continue;
        }
        if (options.progress) std::fprintf(stderr, "\n[preprocess] %s differs from the plan: rewriting\n", shard_path.c_str());
      } catch (const std::exception& e) {
        if (options.progress) std::fprintf(stderr, "\n[preprocess] %s is unusable (%s): rewriting\n", shard_path.c_str(), e.what());
      }
    }
    // Temp files of this shard left by a killed run (ShardWriter names them <shard>.tmp.<pid>.<n>):
    // each shard belongs to exactly one task, so whoever writes it now owns them.
    {
      std::error_code ec;
      const std::string prefix = plan->file_name + ".tmp.";
      for (const auto& e : fs::directory_iterator(manifest.root, ec))
        if (e.path().filename().string().rfind(prefix, 0) == 0) fs::remove(e.path(), ec);
    }
    ShardWriterOptions wo;
    wo.compression_level = options.compression_level;
    wo.shuffle = options.shuffle;
    wo.config = config;
    // Decode/resize up to `jobs` drives in parallel; write them in order. The first drives start before
    // the shard file is created (ProcessDrive makes no HDF5 call), so its creation overlaps them.
    std::deque<std::future<ProcessedDrive>> inflight;
    size_t next = 0;
    auto launch = [&] {
      const DriveSource* d = &drives[plan->drive_indices[next++]];
      inflight.push_back(std::async(std::launch::async, [d, &options] { return ProcessDrive(*d, options); }));
    };
    while (next < plan->drive_indices.size() && static_cast<int>(inflight.size()) < options.jobs) launch();
    ShardWriter writer(shard_path.string(), wo);
    while (!inflight.empty()) {
      ProcessedDrive pd = inflight.front().get();
      inflight.pop_front();
      if (next < plan->drive_indices.size()) launch();
      const DriveMeta& meta = pd.drive.meta;
      if (meta.windows.empty()) {
        // Fewer keyframes than --seq-len: no window can be formed. Skip the drive (and say so) rather
        // than fail the whole job; the shard records it so that a rerun still reuses the shard.
        if (options.window_sampling == WindowSampling::kPerFrame)
          std::fprintf(stderr, "%srdvo preprocess: warning: drive %s (%lld frames): no window of --seq-len %d frames "
                       "%g m apart fits before the drive ends (--window-sampling per-frame): skipped\n",
                       options.progress ? "\n" : "", meta.name.c_str(), static_cast<long long>(pd.source_frames),
                       options.seq_len, options.min_baseline);
        else
          std::fprintf(stderr, "%srdvo preprocess: warning: drive %s has %lld keyframes (of %lld frames), fewer than "
                       "--seq-len %d: skipped\n", options.progress ? "\n" : "", meta.name.c_str(),
                       static_cast<long long>(meta.num_frames()), static_cast<long long>(pd.source_frames),
                       options.seq_len);
        writer.AddSkippedDrive(meta.name);
        ++result.drives_skipped;
        result.skipped_drives.push_back(meta.name);
      } else {
        writer.AddEncodedDrive(pd.drive);
        fault::PausePoint("shard-write");  // test hook (common/fault_hooks.h): killed mid-shard
        result.kept_frames += meta.num_frames();
      }
      done_frames += pd.source_frames;
      ++done_drives;
      progress();
    }
    const ShardSummary summary = writer.Finish();
    manifest.shards.push_back(ManifestEntryFor(summary));
    ++result.shards_written;
  }
  result.source_frames = done_frames;
  result.manifest_path = (fs::path(manifest.root) / TaskManifestName(options.task_index, options.task_count)).string();
  WriteManifest(result.manifest_path, manifest);
  result.seconds = Seconds(t0, Clock::now());
  if (options.progress) std::fprintf(stderr, "\n");
  return result;
}

Manifest MergeTaskManifests(const std::string& out_dir) {
  const std::regex re("manifest\\.task-(\\d+)-of-(\\d+)\\.json");
  std::map<int, std::string> found;
  int count = -1;
  if (!fs::is_directory(out_dir)) throw std::runtime_error(out_dir + ": not a folder");
  for (const auto& e : fs::directory_iterator(out_dir)) {
    std::smatch m;
    const std::string name = e.path().filename().string();
    if (!std::regex_match(name, m, re)) continue;
    const int i = std::stoi(m[1]), n = std::stoi(m[2]);
    if (count >= 0 && n != count)
      throw std::runtime_error(out_dir + ": task manifests of different splits (" + std::to_string(count) + " and " +
                               std::to_string(n) + " tasks); remove the stale ones");
    count = n;
    found[i] = e.path().string();
  }
  if (count < 0) throw std::runtime_error(out_dir + ": no manifest.task-I-of-N.json files to merge");
  std::vector<std::string> paths;
  for (int i = 0; i < count; ++i) {
    if (!found.count(i))
      throw std::runtime_error(out_dir + ": " + TaskManifestName(i, count) + " is missing (task " + std::to_string(i) +
                               " not finished?)");
    paths.push_back(found[i]);
  }
  Manifest merged = MergeManifests(paths);
  WriteManifest((fs::path(out_dir) / "manifest.json").string(), merged);
  return merged;
}

}  // namespace rdvo::preprocess
