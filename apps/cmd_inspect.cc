// rdvo inspect: Print the contents of a shard, manifest or checkpoint.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>

#include "apps/command.h"
#include "train/inspect.h"
#include "preprocess/inspect.h"

DECLARE_bool(json);  // shared (apps/shared_flags.cc)
DEFINE_bool(verify, false, "Read every dataset and check all checksums");
DEFINE_int64(dump_window, -1, "Write window i (over all drives in order) as a PNG strip with depth into --out");
DECLARE_string(out);  // --out DIR for --dump-window (defined once elsewhere in the binary)

namespace {

namespace fs = std::filesystem;

int InspectCheckpoint(const std::string& dir) { return rdvo::train::InspectCheckpoint(dir, FLAGS_json); }

void PrintShardText(const nlohmann::json& j) {
  std::printf("shard %s\n  %lld bytes, format %d, rdvo %s, compression level %d (ratio %.2f), checksum %s\n",
              j["path"].get<std::string>().c_str(), static_cast<long long>(j["bytes"].get<int64_t>()),
              j["format_version"].get<int>(), j["rdvo_version"].get<std::string>().c_str(),
              j["compression_level"].get<int>(), j["compression_ratio"].get<double>(),
              j["checksum_status"].get<std::string>().c_str());
  std::printf("  %lld frames, %lld windows, content %s\n", static_cast<long long>(j["frames"].get<int64_t>()),
              static_cast<long long>(j["windows"].get<int64_t>()), j["content_checksum"].get<std::string>().c_str());
  std::printf("  window sampling %s\n", j["window_rule"].get<std::string>().c_str());
  const bool per_frame = j["window_sampling"] == "per-frame";
  for (const auto& d : j["drives"]) {
    std::printf("  drive %s: %lld frames (source %lld..%lld), %lld windows of %d, %dx%d%s\n",
                d["name"].get<std::string>().c_str(), static_cast<long long>(d["frames"].get<int64_t>()),
                static_cast<long long>(d["source_index_first"].get<int64_t>()),
                static_cast<long long>(d["source_index_last"].get<int64_t>()),
                static_cast<long long>(d["windows"].get<int64_t>()), d["seq_len"].get<int>(), d["width"].get<int>(),
                d["height"].get<int>(), d["channels"] == 1 ? ", gray (stored as 1 channel)" : "");
    const auto& K = d["K"];
    std::printf("    K: fx %.4f fy %.4f cx %.4f cy %.4f\n", K[0][0].get<double>(), K[1][1].get<double>(),
                K[0][2].get<double>(), K[1][2].get<double>());
    if (!d["baseline_m"].is_null())
      std::printf("    %s baseline [m]: min %.3f median %.3f mean %.3f max %.3f\n",
                  per_frame ? "window-neighbour" : "keyframe", d["baseline_m"]["min"].get<double>(), d["baseline_m"]["median"].get<double>(),
                  d["baseline_m"]["mean"].get<double>(), d["baseline_m"]["max"].get<double>());
    else
      std::printf("    keyframe baseline: %s\n", d["has_poses"].get<bool>() ? "single frame" : "no poses");
    if (d.contains("depth_coverage"))
      std::printf("    depth coverage: %.2f%% of pixels\n", 100.0 * d["depth_coverage"].get<double>());
    else
      std::printf("    depth: none\n");
  }
}

int Run(int argc, char** argv) {
  using namespace rdvo::preprocess;
  if (argc != 2) {
    std::fprintf(stderr, "usage: rdvo inspect SHARD|manifest.json|DIR [--json] [--verify] [--dump-window i --out DIR]\n");
    return 1;
  }
  const std::string target = argv[1];
  try {
    if (!fs::exists(target)) throw std::runtime_error(target + ": does not exist");
    if (fs::is_directory(target) && rdvo::train::IsCheckpoint(target)) return InspectCheckpoint(target);
    const bool is_manifest = fs::is_directory(target) || fs::path(target).extension() == ".json";
    if (FLAGS_dump_window >= 0) {
      if (FLAGS_out.empty()) throw std::invalid_argument("--dump-window needs --out DIR");
      const std::string png = DumpWindow(target, FLAGS_dump_window, FLAGS_out);
      std::printf("%s\n", png.c_str());
      return 0;
    }
    nlohmann::json j = is_manifest ? InspectManifest(target, FLAGS_verify) : InspectShard(target, FLAGS_verify);
    if (FLAGS_json) {
      std::printf("%s\n", j.dump(2).c_str());
    } else if (is_manifest) {
      std::printf("manifest %s (rdvo %s): %zu shards, %lld frames, %lld windows, checksums: %s\n",
                  j["manifest"].get<std::string>().c_str(), j["rdvo_version"].get<std::string>().c_str(),
                  j["shards"].size(), static_cast<long long>(j["total_frames"].get<int64_t>()),
                  static_cast<long long>(j["total_windows"].get<int64_t>()),
                  j["checksum_status"].get<std::string>().c_str());
      std::printf("window sampling %s\n", j["window_rule"].get<std::string>().c_str());
      for (const auto& s : j["shards"]) {
        if (s.contains("error")) {
          std::printf("shard %s: ERROR %s\n", s["path"].get<std::string>().c_str(), s["error"].get<std::string>().c_str());
          continue;
        }
        PrintShardText(s);
        if (!s["matches_manifest"].get<bool>()) std::printf("  WARNING: shard content differs from the manifest\n");
      }
    } else {
      PrintShardText(j);
    }
    const std::string status = j["checksum_status"].get<std::string>();
    return status.rfind("FAILED", 0) == 0 ? 1 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo inspect: error: %s\n", e.what());
    return 1;
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("inspect", "Print the contents of a shard, manifest or checkpoint",
                      "rdvo inspect SHARD|manifest.json|DIR [--json] [--verify] [--dump-window i --out DIR]", Run);
