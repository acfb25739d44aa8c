// libFuzzer target: preprocess/shard.h's ShardReader on arbitrary bytes: open (attributes, small
// datasets, checksums), then read every frame and depth map. Either it works or it throws.
//
// The HDF5 library itself is not instrumented (Debian's build); findings inside libhdf5 are reported
// upstream, not patched here. RDVO_FUZZ_SHARD_NO_VERIFY=1 fuzzes with checksums off (reaches the
// metadata checks behind a failing checksum).
#include <cstdint>
#include <cstdlib>
#include <exception>

#include "fuzz/fuzz_util.h"
#include "preprocess/shard.h"

using namespace rdvo::preprocess;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const bool verify = std::getenv("RDVO_FUZZ_SHARD_NO_VERIFY") == nullptr;
  const std::string path = rdvo::fuzz::WriteInput(data, size, "shard.h5");
  try {
    ShardReader reader(path, verify);
    for (size_t d = 0; d < reader.drives().size(); ++d) {
      const DriveMeta& m = reader.drives()[d];
      for (int64_t f = 0; f < m.num_frames() && f < 8; ++f) {
        const cv::Mat image = reader.ReadImage(d, f);
        if (image.rows != m.height || image.cols != m.width) std::abort();
        (void)reader.ReadDepth(d, f);
      }
      for (const auto& w : m.windows)
        for (const int32_t i : w)
          if (i < 0 || i >= m.num_frames()) std::abort();  // Check() promised windows in range
    }
    (void)reader.ContentChecksum();
  } catch (const std::exception&) {
  }
  return 0;
}
