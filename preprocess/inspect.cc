// Shard/manifest inspection (see inspect.h).
#include "preprocess/inspect.h"

#include "common/atomic_file.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>
#include <stdexcept>
#include <utility>

#include "preprocess/manifest.h"
#include "preprocess/shard.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

nlohmann::json Stats(std::vector<double> v) {
  nlohmann::json j;
  if (v.empty()) return nullptr;
  std::sort(v.begin(), v.end());
  double sum = 0;
  for (double x : v) sum += x;
  j["min"] = v.front();
  j["median"] = v[v.size() / 2];
  j["mean"] = sum / v.size();
  j["max"] = v.back();
  return j;
}

bool IsManifestPath(const std::string& p) {
  return fs::is_directory(p) || fs::path(p).extension() == ".json";
}

}  // namespace

nlohmann::json InspectShard(const std::string& path, bool verify) {
  nlohmann::json j;
  j["path"] = path;
  j["bytes"] = fs::is_regular_file(path) ? static_cast<int64_t>(fs::file_size(path)) : 0;
  ShardReader reader(path, /*verify_checksums=*/verify);
  j["format_version"] = reader.format_version();
  j["rdvo_version"] = reader.rdvo_version();
  j["config"] = reader.config();
  j["window_sampling"] = WindowSamplingName(reader.config());
  j["window_rule"] = WindowSamplingRule(reader.config());
  const bool per_frame = j["window_sampling"] == "per-frame";
  j["compression_level"] = reader.compression_level();
  j["content_checksum"] = reader.ContentChecksum();
  int64_t frames = 0, windows = 0, raw_bytes = 0;
  nlohmann::json drives = nlohmann::json::array();
  for (size_t d = 0; d < reader.drives().size(); ++d) {
    const DriveMeta& m = reader.drives()[d];
    nlohmann::json jd;
    jd["name"] = m.name;
    jd["frames"] = m.num_frames();
    jd["windows"] = m.windows.size();
    jd["seq_len"] = m.seq_len;
    jd["height"] = m.height;
    jd["width"] = m.width;
    jd["channels"] = m.channels;  // stored: 1 for a gray source (read back as RGB)
    jd["K"] = {{m.K(0, 0), m.K(0, 1), m.K(0, 2)}, {m.K(1, 0), m.K(1, 1), m.K(1, 2)}, {m.K(2, 0), m.K(2, 1), m.K(2, 2)}};
    jd["has_poses"] = m.has_poses;
    jd["has_depth"] = m.has_depth;
    std::vector<double> baselines;
    auto baseline = [&](int64_t a, int64_t b) {
      return (m.T_world_cam[b].block<3, 1>(0, 3) - m.T_world_cam[a].block<3, 1>(0, 3)).norm();
    };
    if (m.has_poses && per_frame) {
      // Stored frames are the union of overlapping windows: the baselines are those of each pair of
      // frames consecutive in some window (each pair counted once).
      std::set<std::pair<int32_t, int32_t>> pairs;
      for (const auto& w : m.windows)
        for (size_t i = 1; i < w.size(); ++i) pairs.insert({w[i - 1], w[i]});
      for (const auto& [a, b] : pairs) baselines.push_back(baseline(a, b));
    } else if (m.has_poses) {
      for (int64_t f = 1; f < m.num_frames(); ++f) baselines.push_back(baseline(f - 1, f));
    }
    jd["baseline_m"] = Stats(baselines);
    jd["source_index_first"] = m.num_frames() ? m.source_index.front() : -1;
    jd["source_index_last"] = m.num_frames() ? m.source_index.back() : -1;
    if (m.has_depth && m.num_frames() > 0) {
      // Coverage over up to 16 evenly spaced frames.
      const int64_t step = std::max<int64_t>(1, m.num_frames() / 16);
      int64_t valid = 0, total = 0;
      for (int64_t f = 0; f < m.num_frames(); f += step) {
        const cv::Mat depth = reader.ReadDepth(d, f);
        valid += cv::countNonZero(depth > 0);
        total += depth.total();
      }
      jd["depth_coverage"] = total ? static_cast<double>(valid) / total : 0.0;
    }
    frames += m.num_frames();
    windows += static_cast<int64_t>(m.windows.size());
    raw_bytes += m.num_frames() * m.height * m.width * m.channels;
    drives.push_back(jd);
  }
  j["drives"] = drives;
  j["frames"] = frames;
  j["windows"] = windows;
  j["compression_ratio"] = j["bytes"].get<int64_t>() > 0 ? static_cast<double>(raw_bytes) / j["bytes"].get<int64_t>() : 0.0;
  if (verify) {
    try {
      reader.VerifyAll();
      j["checksum_status"] = "verified";
    } catch (const std::exception& e) {
      j["checksum_status"] = std::string("FAILED: ") + e.what();
    }
  } else {
    j["checksum_status"] = "not checked (use --verify)";
  }
  return j;
}

nlohmann::json InspectManifest(const std::string& path_or_dir, bool verify) {
  const Manifest m = ReadManifest(path_or_dir);
  nlohmann::json j;
  j["manifest"] = fs::is_directory(path_or_dir) ? (fs::path(path_or_dir) / "manifest.json").string() : path_or_dir;
  j["root"] = m.root;
  j["rdvo_version"] = m.rdvo_version;
  j["config"] = m.config;
  j["window_sampling"] = WindowSamplingName(m.config);
  j["window_rule"] = WindowSamplingRule(m.config);
  j["total_frames"] = m.total_frames();
  j["total_windows"] = m.total_windows();
  j["task_index"] = m.task_index;
  j["task_count"] = m.task_count;
  nlohmann::json shards = nlohmann::json::array();
  bool all_ok = true;
  for (const auto& s : m.shards) {
    nlohmann::json js;
    try {
      js = InspectShard(s.path, verify);
      const bool match = js["content_checksum"] == s.checksum && js["frames"] == s.frames && js["windows"] == s.windows;
      js["manifest_checksum"] = s.checksum;
      js["matches_manifest"] = match;
      if (!match) all_ok = false;
      if (verify && js["checksum_status"] != "verified") all_ok = false;
    } catch (const std::exception& e) {
      js["path"] = s.path;
      js["error"] = e.what();
      all_ok = false;
    }
    shards.push_back(js);
  }
  j["shards"] = shards;
  j["checksum_status"] = verify ? (all_ok ? "verified" : "FAILED") : (all_ok ? "manifest consistent (use --verify)" : "FAILED");
  return j;
}

std::string DumpWindow(const std::string& shard_or_manifest, int64_t window, const std::string& out_dir) {
  std::vector<std::string> shards;
  if (IsManifestPath(shard_or_manifest)) {
    for (const auto& s : ReadManifest(shard_or_manifest).shards) shards.push_back(s.path);
  } else {
    shards.push_back(shard_or_manifest);
  }
  if (window < 0) throw std::invalid_argument("--dump-window must be >= 0");
  int64_t remaining = window;
  for (const auto& path : shards) {
    ShardReader reader(path, true);
    for (size_t d = 0; d < reader.drives().size(); ++d) {
      const DriveMeta& m = reader.drives()[d];
      const auto n = static_cast<int64_t>(m.windows.size());
      if (remaining >= n) {
        remaining -= n;
        continue;
      }
      const auto& frames = m.windows[remaining];
      std::vector<cv::Mat> tops, bottoms;
      for (int32_t f : frames) {
        cv::Mat bgr;
        cv::cvtColor(reader.ReadImage(d, f), bgr, cv::COLOR_RGB2BGR);
        tops.push_back(bgr);
        if (m.has_depth) {
          const cv::Mat depth = reader.ReadDepth(d, f);
          cv::Mat inv(depth.size(), CV_32F, cv::Scalar(0));
          for (int r = 0; r < depth.rows; ++r)
            for (int c = 0; c < depth.cols; ++c) {
              const float z = depth.at<float>(r, c);
              if (z > 0) inv.at<float>(r, c) = 1.f / z;
            }
          double mx = 0;
          cv::minMaxLoc(inv, nullptr, &mx);
          cv::Mat u8, colour;
          inv.convertTo(u8, CV_8U, mx > 0 ? 255.0 / mx : 0.0);
          cv::applyColorMap(u8, colour, cv::COLORMAP_MAGMA);
          colour.setTo(cv::Scalar(0, 0, 0), depth <= 0);
          bottoms.push_back(colour);
        }
      }
      cv::Mat strip;
      cv::hconcat(tops, strip);
      if (!bottoms.empty()) {
        cv::Mat depth_strip;
        cv::hconcat(bottoms, depth_strip);
        cv::vconcat(strip, depth_strip, strip);
      }
      fs::create_directories(out_dir);
      const std::string out = (fs::path(out_dir) / ("window_" + std::to_string(window) + ".png")).string();
      files::WriteViaTempFile(out, "PNG", [&](const std::string& tmp) { return cv::imwrite(tmp, strip); },
                              files::Durability::kNoSync);
      return out;
    }
  }
  throw std::out_of_range(shard_or_manifest + ": window " + std::to_string(window) + " out of range (" +
                          std::to_string(window - remaining) + " windows)");
}

}  // namespace rdvo::preprocess
