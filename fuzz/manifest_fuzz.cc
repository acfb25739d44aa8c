// libFuzzer target: preprocess/manifest.h's ReadManifest. A manifest either parses, with every shard
// path inside the manifest's folder, or the reader throws naming the file.
#include <cstdint>
#include <cstdlib>
#include <exception>
#include <filesystem>

#include "fuzz/fuzz_util.h"
#include "preprocess/manifest.h"

using namespace rdvo::preprocess;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rdvo::fuzz::WriteInput(data, size, "manifest.json");
  try {
    const Manifest m = ReadManifest(path);
    const std::string root = std::filesystem::path(path).parent_path().string() + "/";
    for (const auto& s : m.shards)
      if (s.path.compare(0, root.size(), root) != 0 || s.path.find("/../") != std::string::npos)
        std::abort();  // a path escaped the folder
    (void)m.ToJson();
    (void)m.total_windows();
  } catch (const std::exception&) {
  }
  return 0;
}
