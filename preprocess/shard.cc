// Stub while the implementation is written (see shard.h).
#include "preprocess/shard.h"

#include <stdexcept>

namespace rdvo::preprocess {
std::mutex& Hdf5Mutex() { static std::mutex m; return m; }
void DriveMeta::Check() const {}
void ShardWriterOptions::Check() const {}
struct ShardWriter::Impl {};
ShardWriter::ShardWriter(const std::string& path, ShardWriterOptions options) {
  throw std::runtime_error("ShardWriter: not implemented yet");
}
ShardWriter::~ShardWriter() = default;
void ShardWriter::AddDrive(const DriveMeta&, const std::vector<cv::Mat>&, const std::vector<cv::Mat>&) {}
ShardSummary ShardWriter::Finish() { return {}; }
struct ShardReader::Impl { std::string path; std::vector<DriveMeta> drives; nlohmann::json config; std::string version; };
ShardReader::ShardReader(const std::string& path, bool) {
  throw std::runtime_error(path + ": ShardReader not implemented yet");
}
ShardReader::~ShardReader() = default;
ShardReader::ShardReader(ShardReader&&) noexcept = default;
ShardReader& ShardReader::operator=(ShardReader&&) noexcept = default;
const std::string& ShardReader::path() const { return impl_->path; }
const std::vector<DriveMeta>& ShardReader::drives() const { return impl_->drives; }
const nlohmann::json& ShardReader::config() const { return impl_->config; }
const std::string& ShardReader::rdvo_version() const { return impl_->version; }
int ShardReader::format_version() const { return kShardFormatVersion; }
int ShardReader::compression_level() const { return 0; }
cv::Mat ShardReader::ReadImage(size_t, int64_t) const { return {}; }
cv::Mat ShardReader::ReadDepth(size_t, int64_t) const { return {}; }
void ShardReader::VerifyAll() const {}
std::string ShardReader::ContentChecksum() const { return {}; }
uint32_t Crc32(const void*, size_t, uint32_t crc) { return crc; }
}  // namespace rdvo::preprocess
