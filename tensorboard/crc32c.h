// CRC-32C (Castagnoli; iSCSI, RFC 3720), as TFRecord framing needs it: computed by ISA-L (Debian's
// libisal, hardware-accelerated where the CPU has it) and masked the way TensorFlow masks stored CRCs.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace rdvo::tensorboard {

// The standard CRC-32C of `bytes` (reflected, initial value and final xor 0xffffffff):
// Crc32c("123456789") == 0xe3069283.
uint32_t Crc32c(std::string_view bytes);

// TensorFlow's masked CRC, stored in TFRecord files: ((crc >> 15) | (crc << 17)) + 0xa282ead8.
uint32_t MaskCrc(uint32_t crc);

}  // namespace rdvo::tensorboard
