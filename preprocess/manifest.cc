// Stub while the implementation is written (see manifest.h).
#include "preprocess/manifest.h"

#include <stdexcept>

namespace rdvo::preprocess {
int64_t Manifest::total_frames() const { return 0; }
int64_t Manifest::total_windows() const { return 0; }
nlohmann::json Manifest::ToJson() const { return {}; }
Manifest ReadManifest(const std::string& path_or_dir) { throw std::runtime_error("ReadManifest: not implemented yet"); }
void WriteManifest(const std::string&, const Manifest&) {}
Manifest MergeManifests(const std::vector<std::string>&) { return {}; }
}  // namespace rdvo::preprocess
