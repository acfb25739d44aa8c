// HDF5 chunk encoding outside HDF5 (see chunk_codec.h).
#include "preprocess/chunk_codec.h"

#include <immintrin.h>
#include <isa-l/igzip_lib.h>
#include <zlib.h>

#include <cstring>
#include <stdexcept>
#include <string>

namespace rdvo::preprocess {
namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "chunks are written as stored (little-endian file types) without HDF5's conversion");

// HDF5's shuffle filter: byte k of every element goes to plane k.
void Shuffle(const uint8_t* in, size_t bytes, size_t element_size, std::vector<uint8_t>* shuffled) {
  std::vector<uint8_t>& out = *shuffled;
  out.resize(bytes);
  const size_t n = bytes / element_size;
  for (size_t k = 0; k < element_size; ++k) {
    uint8_t* plane = out.data() + k * n;
    for (size_t i = 0; i < n; ++i) plane[i] = in[i * element_size + k];
  }
  // Bytes past the last whole element stay where they are (as H5Z_filter_shuffle leaves them).
  std::memcpy(out.data() + n * element_size, in + n * element_size, bytes - n * element_size);
}

__attribute__((target("avx"))) void Vzeroupper() { _mm256_zeroupper(); }

void ClearUpperVectorState() {
  static const bool has_avx = __builtin_cpu_supports("avx");
  if (has_avx) Vzeroupper();
}

// Compresses into a per-thread worst-case buffer (reused: no frame touches fresh pages) and returns
// the stream's size; the caller copies it out, so a chunk keeps 75 KiB, not the 171 KiB worst case.
// zlib stream (RFC 1950) by ISA-L's igzip, levels 1..3.
size_t IsalDeflate(const uint8_t* in, size_t bytes, int level, std::vector<uint8_t>* out) {
  static constexpr uint32_t kLevelBuffer[] = {ISAL_DEF_LVL0_DEFAULT, ISAL_DEF_LVL1_DEFAULT, ISAL_DEF_LVL2_DEFAULT,
                                               ISAL_DEF_LVL3_DEFAULT};
  thread_local std::vector<uint8_t> level_buf;
  level_buf.resize(kLevelBuffer[level]);
  // Incompressible input grows by at most a stored-block header per 64 KiB plus the zlib framing.
  out->resize(bytes + bytes / 16 + 1024);
  // ISA-L 2.30's isal_deflate_stateless_init leaves `hist_bits` (the log2 of the match window) as it finds
  // it: on the stack, any value 1..14 left there by earlier calls shrinks the window and changes the
  // compressed bytes (valid, but a resumed job's shard then differs from an uninterrupted one). So the
  // window is set explicitly (0 = ISA-L's default, 32 KiB); every other field the stateless path reads is
  // set by the init or below (chunk_codec_test poisons the whole struct's stack area).
  isal_zstream s;
  isal_deflate_stateless_init(&s);
  s.hist_bits = 0;
  s.level = static_cast<uint32_t>(level);
  s.level_buf = level_buf.data();
  s.level_buf_size = static_cast<uint32_t>(level_buf.size());
  s.gzip_flag = IGZIP_ZLIB;
  s.flush = NO_FLUSH;
  s.end_of_stream = 1;
  s.next_in = const_cast<uint8_t*>(in);
  s.avail_in = static_cast<uint32_t>(bytes);
  s.next_out = out->data();
  s.avail_out = static_cast<uint32_t>(out->size());
  const int rc = isal_deflate_stateless(&s);
  // ISA-L's AVX-512 kernels return with the upper vector state dirty (no vzeroupper); until it is cleared,
  // every legacy-SSE instruction after them runs slowly: OpenCV's INTER_AREA resize went from 0.6 to
  // 3.1 ms a frame once the first frame had been compressed.
  ClearUpperVectorState();
  if (rc != COMP_OK) throw std::runtime_error("ISA-L deflate failed (code " + std::to_string(rc) + ")");
  return s.total_out;
}

size_t ZlibDeflate(const uint8_t* in, size_t bytes, int level, std::vector<uint8_t>* out) {
  uLongf size = compressBound(static_cast<uLong>(bytes));
  out->resize(size);
  const int rc = compress2(out->data(), &size, in, static_cast<uLong>(bytes), level);
  if (rc != Z_OK) throw std::runtime_error("zlib deflate failed (code " + std::to_string(rc) + ")");
  return size;
}

}  // namespace

void ChunkFilters::Check() const {
  if (compression_level < 0 || compression_level > 9)
    throw std::invalid_argument("compression level must be in 0..9 (got " + std::to_string(compression_level) + ")");
}

void SetChunkFilters(hid_t dcpl, const ChunkFilters& filters) {
  filters.Check();
  auto check = [](herr_t status, const char* what) {
    if (status < 0) throw std::runtime_error(std::string("HDF5 error: cannot set the ") + what + " filter");
  };
  if (filters.compression_level > 0) {
    if (filters.shuffle) check(H5Pset_shuffle(dcpl), "shuffle");
    check(H5Pset_deflate(dcpl, static_cast<unsigned>(filters.compression_level)), "deflate");
  }
  check(H5Pset_fletcher32(dcpl), "fletcher32");
}

std::vector<uint8_t> EncodeChunk(const void* data, size_t bytes, size_t element_size, const ChunkFilters& filters) {
  filters.Check();
  if (element_size < 1) throw std::invalid_argument("EncodeChunk: element size must be >= 1");
  if (bytes > 0xFFFFFFFFu) throw std::invalid_argument("EncodeChunk: a chunk must be below 4 GiB");
  const uint8_t* in = static_cast<const uint8_t*>(data);
  const int level = filters.compression_level;
  size_t size = bytes;
  if (level > 0) {
    thread_local std::vector<uint8_t> shuffled, deflated;
    if (filters.shuffle && element_size > 1 && bytes / element_size > 1) {
      Shuffle(in, bytes, element_size, &shuffled);
      in = shuffled.data();
    }
    size = level <= 3 ? IsalDeflate(in, bytes, level, &deflated) : ZlibDeflate(in, bytes, level, &deflated);
    in = deflated.data();
  }
  std::vector<uint8_t> out(size + 4);
  std::memcpy(out.data(), in, size);
  const uint32_t sum = Fletcher32(out.data(), size);
  for (int k = 0; k < 4; ++k) out[size + k] = static_cast<uint8_t>(sum >> (8 * k));
  return out;
}

uint32_t Fletcher32(const void* data, size_t bytes) {
  const uint8_t* p = static_cast<const uint8_t*>(data);
  uint32_t sum1 = 0, sum2 = 0;
  size_t words = bytes / 2;
  // 360 words is the most that can be summed before the 32-bit accumulators may overflow.
  while (words > 0) {
    size_t block = words > 360 ? 360 : words;
    words -= block;
    for (; block > 0; --block, p += 2) {
      sum1 += (static_cast<uint32_t>(p[0]) << 8) | p[1];
      sum2 += sum1;
    }
    sum1 = (sum1 & 0xffff) + (sum1 >> 16);
    sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  }
  if (bytes % 2) {
    sum1 += static_cast<uint32_t>(*p) << 8;
    sum2 += sum1;
    sum1 = (sum1 & 0xffff) + (sum1 >> 16);
    sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  }
  sum1 = (sum1 & 0xffff) + (sum1 >> 16);
  sum2 = (sum2 & 0xffff) + (sum2 >> 16);
  return (sum2 << 16) | sum1;
}

}  // namespace rdvo::preprocess
