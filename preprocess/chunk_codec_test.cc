// Chunks encoded outside HDF5 against HDF5 itself: its filter pipeline reads them back (inflating and
// verifying Fletcher-32), and for zlib levels its own pipeline writes the very same bytes.
#include "preprocess/chunk_codec.h"

#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

// Smooth data with noise (compressible, like images), `bytes` long.
std::vector<uint8_t> TestBytes(size_t bytes, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> v(bytes);
  for (size_t i = 0; i < bytes; ++i) v[i] = static_cast<uint8_t>((i / 7) % 200 + (rng() % 16 == 0));
  return v;
}

class Hdf5File {
 public:
  explicit Hdf5File(const std::string& path) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  }
  ~Hdf5File() {
    if (id_ >= 0) H5Fclose(id_);
  }
  hid_t id() const { return id_; }

 private:
  hid_t id_ = -1;
};

// A 1-D dataset of `elements` elements of `type`, one chunk, with `filters` (or HDF5's own
// H5Pset_deflate/shuffle/fletcher32 calls when !ours, to have a reference independent of SetChunkFilters).
hid_t CreateOneChunkDataset(hid_t file, const std::string& name, hid_t type, hsize_t elements,
                            const ChunkFilters& filters, bool ours = true) {
  hid_t space = H5Screate_simple(1, &elements, nullptr);
  hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  H5Pset_chunk(dcpl, 1, &elements);
  if (ours) {
    SetChunkFilters(dcpl, filters);
  } else {
    if (filters.compression_level > 0) {
      if (filters.shuffle) H5Pset_shuffle(dcpl);
      H5Pset_deflate(dcpl, static_cast<unsigned>(filters.compression_level));
    }
    H5Pset_fletcher32(dcpl);
  }
  hid_t ds = H5Dcreate2(file, name.c_str(), type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  H5Pclose(dcpl);
  H5Sclose(space);
  return ds;
}

struct Case {
  int level;
  bool shuffle;
  size_t element_size;
  size_t elements;
};

std::string Name(const Case& c) {
  return "level" + std::to_string(c.level) + (c.shuffle ? "_shuffle" : "") + "_u" + std::to_string(8 * c.element_size) +
         "_n" + std::to_string(c.elements);
}

std::vector<Case> Cases() {
  std::vector<Case> cases;
  for (int level : {0, 1, 2, 3, 4, 9})
    for (bool shuffle : {true, false})
      for (size_t es : {size_t{1}, size_t{2}})
        for (size_t n : {size_t{1}, size_t{105}, size_t{128 * 416 * 3}}) cases.push_back({level, shuffle, es, n});
  return cases;
}

TEST(ChunkCodec, HdfFiveReadsTheEncodedChunksBack) {
  testing::TempDir dir("chunk_codec_read");
  Hdf5File file((dir / "c.h5").string());
  ASSERT_GE(file.id(), 0);
  for (const Case& c : Cases()) {
    SCOPED_TRACE(Name(c));
    ChunkFilters f;
    f.compression_level = c.level;
    f.shuffle = c.shuffle;
    const hid_t type = c.element_size == 1 ? H5T_STD_U8LE : H5T_STD_U16LE;
    const std::vector<uint8_t> data = TestBytes(c.elements * c.element_size, 7 + c.level);
    const std::vector<uint8_t> chunk = EncodeChunk(data.data(), data.size(), c.element_size, f);
    const hid_t ds = CreateOneChunkDataset(file.id(), Name(c), type, c.elements, f);
    ASSERT_GE(ds, 0);
    const hsize_t offset = 0;
    ASSERT_GE(H5Dwrite_chunk(ds, H5P_DEFAULT, 0, &offset, chunk.size(), chunk.data()), 0);
    std::vector<uint8_t> back(data.size());
    // Through the whole pipeline: Fletcher-32 verified, inflated, unshuffled.
    ASSERT_GE(H5Dread(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, back.data()), 0);
    EXPECT_EQ(back, data);
    if (c.level > 0 && c.elements > 1000) {
      EXPECT_LT(chunk.size(), data.size() / 2);  // it did compress
    }
    H5Dclose(ds);
  }
}

TEST(ChunkCodec, MatchesHdfFivesOwnPipelineByteForByte) {
  // HDF5 writes the reference: for level 0 (Fletcher-32 only) and zlib levels (4..9: HDF5's deflate filter
  // is zlib at that level too) the stored chunk must be identical, shuffle included. ISA-L levels have no
  // such twin (a different compressor): they are covered by the read-back test above.
  testing::TempDir dir("chunk_codec_ref");
  Hdf5File file((dir / "c.h5").string());
  ASSERT_GE(file.id(), 0);
  int compared = 0;
  for (const Case& c : Cases()) {
    if (c.level >= 1 && c.level <= 3) continue;
    SCOPED_TRACE(Name(c));
    ChunkFilters f;
    f.compression_level = c.level;
    f.shuffle = c.shuffle;
    const hid_t type = c.element_size == 1 ? H5T_STD_U8LE : H5T_STD_U16LE;
    const hid_t mem = c.element_size == 1 ? H5T_NATIVE_UINT8 : H5T_NATIVE_UINT16;
    const std::vector<uint8_t> data = TestBytes(c.elements * c.element_size, 11 + c.level);
    const hid_t ds = CreateOneChunkDataset(file.id(), Name(c), type, c.elements, f, /*ours=*/false);
    ASSERT_GE(ds, 0);
    ASSERT_GE(H5Dwrite(ds, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()), 0);
    H5Fflush(file.id(), H5F_SCOPE_GLOBAL);
    const hsize_t offset = 0;
    hsize_t stored = 0;
    ASSERT_GE(H5Dget_chunk_storage_size(ds, &offset, &stored), 0);
    std::vector<uint8_t> reference(stored);
    uint32_t mask = 0;
    ASSERT_GE(H5Dread_chunk(ds, H5P_DEFAULT, &offset, &mask, reference.data()), 0);
    ASSERT_EQ(mask, 0u);
    EXPECT_EQ(EncodeChunk(data.data(), data.size(), c.element_size, f), reference);
    // The checksum alone, on the stored (filtered) bytes, little-endian at the end.
    ASSERT_GE(reference.size(), 4u);
    uint32_t sum = 0;
    for (int k = 0; k < 4; ++k) sum |= static_cast<uint32_t>(reference[reference.size() - 4 + k]) << (8 * k);
    EXPECT_EQ(Fletcher32(reference.data(), reference.size() - 4), sum);
    H5Dclose(ds);
    ++compared;
  }
  EXPECT_EQ(compared, 2 * 2 * 3 * 3);
}

// Fills the next 128 KiB of the stack (more than ISA-L's 82 KiB stream struct) with one 16-bit value, so
// that a struct the encoder puts there next sees that value in every field it does not initialise.
__attribute__((noinline)) void PoisonStack(uint16_t value) {
  [[maybe_unused]] volatile uint16_t area[64 * 1024];
  for (size_t i = 0; i < 64 * 1024; ++i) area[i] = value;
}

TEST(ChunkCodec, IsalChunksDoNotDependOnWhatWasOnTheStack) {
  // ISA-L 2.30's stateless init leaves the match-window size (hist_bits) uninitialised: a left-over 1..14
  // shrank the window and changed a chunk's bytes now and then (a resumed preprocessing job's shard
  // differed from an uninterrupted one). The same input must give the same bytes whatever was there,
  // with the zlib header announcing the 32 KiB window (CMF 0x78).
  const std::vector<uint8_t> data = TestBytes(128 * 416, 5);
  for (int level : {1, 2, 3}) {
    SCOPED_TRACE("level " + std::to_string(level));
    ChunkFilters f;
    f.compression_level = level;
    PoisonStack(0);
    const std::vector<uint8_t> reference = EncodeChunk(data.data(), data.size(), 1, f);
    ASSERT_GT(reference.size(), 2u);
    EXPECT_EQ(reference[0], 0x78);
    for (uint16_t left_over : {1, 9, 12, 14, 15, 0xABAB}) {
      PoisonStack(left_over);
      const std::vector<uint8_t> chunk = EncodeChunk(data.data(), data.size(), 1, f);
      EXPECT_TRUE(chunk == reference) << "left over on the stack: " << left_over << ": " << chunk.size()
                                      << " bytes instead of " << reference.size();
    }
  }
}

TEST(ChunkCodec, ACorruptChunkIsRefusedOnRead) {
  testing::TempDir dir("chunk_codec_corrupt");
  Hdf5File file((dir / "c.h5").string());
  ChunkFilters f;  // default: ISA-L level 2 + shuffle
  const std::vector<uint8_t> data = TestBytes(4096, 3);
  std::vector<uint8_t> chunk = EncodeChunk(data.data(), data.size(), 1, f);
  chunk[chunk.size() / 2] ^= 0x10;
  const hid_t ds = CreateOneChunkDataset(file.id(), "bad", H5T_STD_U8LE, data.size(), f);
  const hsize_t offset = 0;
  ASSERT_GE(H5Dwrite_chunk(ds, H5P_DEFAULT, 0, &offset, chunk.size(), chunk.data()), 0);
  std::vector<uint8_t> back(data.size());
  EXPECT_LT(H5Dread(ds, H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, back.data()), 0);
  H5Dclose(ds);
}

TEST(ChunkCodec, Fletcher32OfKnownInput) {
  // The definition: mod-65535 running sums of the big-endian 16-bit words "ab", "cd", and the odd last
  // byte "e" as the high byte of a word.
  uint32_t s1 = 0, s2 = 0;
  for (uint32_t w : {0x6162u, 0x6364u, 0x6500u}) {
    s1 = (s1 + w) % 65535;
    s2 = (s2 + s1) % 65535;
  }
  EXPECT_EQ(Fletcher32("abcde", 5), (s2 << 16) | s1);
  EXPECT_EQ(Fletcher32("", 0), 0u);
}

TEST(ChunkCodec, LevelsOutsideZeroToNineAreRefused) {
  ChunkFilters f;
  f.compression_level = 10;
  EXPECT_THROW(f.Check(), std::invalid_argument);
  f.compression_level = -1;
  EXPECT_THROW(EncodeChunk("x", 1, 1, f), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::preprocess
