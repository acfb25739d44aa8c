// `rdvo inspect` of shards and manifests: summaries as JSON (printed as text by apps/cmd_inspect.cc)
// and PNG strips of windows.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

namespace rdvo::preprocess {

// Summary of one shard: drives (frames, windows, resolution, K, keyframe baseline stats, depth
// coverage), compression, checksum status ("verified" / "not checked" / the error) when verify.
nlohmann::json InspectShard(const std::string& path, bool verify);
// Manifest (file or folder with manifest.json): per-shard summaries plus totals and, with verify,
// whether every shard's content checksum equals the manifest's.
nlohmann::json InspectManifest(const std::string& path_or_dir, bool verify);

// Window `window` (counted over all drives of the shard or the manifest's shards in order) as one PNG:
// frames side by side on top, depth (colour-mapped inverse depth, black = none) below when present.
// Returns the written file's path (out_dir/window_<i>.png).
std::string DumpWindow(const std::string& shard_or_manifest, int64_t window, const std::string& out_dir);

}  // namespace rdvo::preprocess
