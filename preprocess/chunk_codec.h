// HDF5 chunks encoded outside HDF5: the exact bytes the shard datasets' filter pipeline
// ([shuffle] → [deflate] → fletcher32) stores, so that the writer can compress frames in worker threads
// and hand them to H5Dwrite_chunk under the HDF5 lock. Any HDF5 reader decodes them with its own
// filters (standard deflate/zlib streams, HDF5's Fletcher-32); chunk_codec_test reads them back with
// H5Dread and compares the checksum with HDF5's own.
#pragma once

#include <hdf5.h>

#include <cstddef>
#include <cstdint>
#include <vector>

namespace rdvo::preprocess {

// Compression of a shard's frame/depth chunks (`rdvo preprocess --compression`):
//   0     no deflate filter (fletcher32 only)
//   1..3  ISA-L igzip levels 1..3 (the default, 2: ~6x zlib's speed at 14 % more bytes than zlib 4 on
//         KITTI frames; BENCHMARKS "Preprocessing")
//   4..9  zlib levels 4..9 (denser, slower)
// All are stored as HDF5's standard deflate filter (id 1) with the level as its client value.
struct ChunkFilters {
  int compression_level = 2;
  bool shuffle = true;  // HDF5's shuffle filter before deflate (only with compression; no-op for bytes)
  void Check() const;
  bool operator==(const ChunkFilters& o) const { return compression_level == o.compression_level && shuffle == o.shuffle; }
  bool operator!=(const ChunkFilters& o) const { return !(*this == o); }
};

// Sets the filter pipeline on a dataset-creation property list; chunks from EncodeChunk match it.
void SetChunkFilters(hid_t dcpl, const ChunkFilters& filters);

// Encodes one chunk of `bytes` bytes (elements of `element_size` bytes, little-endian) through the
// pipeline. Thread-safe (touches no HDF5 state). Throws std::runtime_error if compression fails.
std::vector<uint8_t> EncodeChunk(const void* data, size_t bytes, size_t element_size, const ChunkFilters& filters);

// HDF5's Fletcher-32 (H5Z_FILTER_FLETCHER32): 16-bit big-endian words, an odd last byte as the high
// byte of a word; stored after the chunk little-endian.
uint32_t Fletcher32(const void* data, size_t bytes);

}  // namespace rdvo::preprocess
