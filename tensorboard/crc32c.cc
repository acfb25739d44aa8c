#include "tensorboard/crc32c.h"

#include <isa-l/crc.h>

#include <algorithm>
#include <climits>

namespace rdvo::tensorboard {

uint32_t Crc32c(std::string_view bytes) {
  // ISA-L's crc32_iscsi neither inverts its input nor its output: the standard CRC-32C starts from
  // ~0 and inverts the result. Its length is an int: feed larger buffers in pieces.
  uint32_t crc = 0xffffffffu;
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  for (size_t left = bytes.size(); left > 0;) {
    const size_t n = std::min<size_t>(left, INT_MAX);
    crc = crc32_iscsi(const_cast<unsigned char*>(p), static_cast<int>(n), crc);
    p += n;
    left -= n;
  }
  return crc ^ 0xffffffffu;
}

uint32_t MaskCrc(uint32_t crc) { return ((crc >> 15) | (crc << 17)) + 0xa282ead8u; }

}  // namespace rdvo::tensorboard
