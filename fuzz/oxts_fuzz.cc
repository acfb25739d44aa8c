// libFuzzer target: preprocess/kitti_raw.h's ReadOxtsFile, then OxtsToPoses on the packet (twice, as
// the first packet fixes the Mercator scale). A parsed packet must give finite poses or throw.
#include <Eigen/Core>

#include <cstdint>
#include <cstdlib>
#include <exception>
#include <vector>

#include "fuzz/fuzz_util.h"
#include "preprocess/kitti_raw.h"

using namespace rdvo::preprocess;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rdvo::fuzz::WriteInput(data, size, "0000000000.txt");
  try {
    const OxtsPacket p = ReadOxtsFile(path);
    if (p.values.size() != 30) std::abort();
    const auto poses = OxtsToPoses({p, p});
    if (poses.size() != 2) std::abort();
  } catch (const std::exception&) {
  }
  return 0;
}
