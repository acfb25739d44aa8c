// Shard writer/reader round trip, checksums catching a bit flip, and manifest path rules.
#include "preprocess/shard.h"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <opencv2/core.hpp>

#include <filesystem>
#include <functional>
#include <fstream>
#include <random>

#include "preprocess/hdf5_access.h"
#include "preprocess/manifest.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

struct Drive {
  DriveMeta meta;
  std::vector<cv::Mat> images, depths;
};

Drive MakeDrive(const std::string& name, int frames, int H, int W, int seq_len, uint32_t seed, bool depth) {
  std::mt19937 rng(seed);
  Drive d;
  d.meta.name = name;
  d.meta.height = H;
  d.meta.width = W;
  d.meta.K << 100, 0, W / 2.0, 0, 110, H / 2.0, 0, 0, 1;
  d.meta.has_depth = depth;
  d.meta.seq_len = seq_len;
  for (int f = 0; f < frames; ++f) {
    cv::Mat im(H, W, CV_8UC3);
    for (size_t i = 0; i < im.total() * 3; ++i) im.data[i] = static_cast<uint8_t>(rng());
    d.images.push_back(im);
    if (depth) {
      cv::Mat z(H, W, CV_32F, cv::Scalar(0));
      for (int r = 0; r < H; ++r)
        for (int c = 0; c < W; ++c)
          if ((r + c + f) % 3 == 0) z.at<float>(r, c) = 1.0f + static_cast<float>(rng() % 20000) / 256.0f;
      d.depths.push_back(z);
    }
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(2, 3) = 0.5 * f;
    d.meta.T_world_cam.push_back(T);
    d.meta.source_index.push_back(2 * f + 1);
    d.meta.source_files.push_back(name + "/" + std::to_string(2 * f + 1) + ".png");
    d.meta.timestamps.push_back(0.1 * f);
  }
  for (int s = 0; s + seq_len <= frames; ++s) {
    std::vector<int32_t> w;
    for (int j = 0; j < seq_len; ++j) w.push_back(s + j);
    d.meta.windows.push_back(w);
  }
  return d;
}

TEST(Shard, RoundTripKeepsEveryDatasetExactly) {
  testing::TempDir tmp("shard");
  const std::string path = (tmp / "a.h5").string();
  Drive a = MakeDrive("drive_a", 6, 12, 20, 3, 1, true);
  Drive b = MakeDrive("drive_b", 4, 12, 20, 3, 2, false);
  ShardWriterOptions o;
  o.compression_level = 6;
  o.config = {{"seq_len", 3}};
  ShardSummary summary;
  {
    ShardWriter w(path, o);
    w.AddDrive(a.meta, a.images, a.depths);
    w.AddDrive(b.meta, b.images, b.depths);
    EXPECT_FALSE(fs::exists(path));  // only the temporary exists before Finish
    summary = w.Finish();
  }
  EXPECT_EQ(summary.frames, 10);
  EXPECT_EQ(summary.windows, 4 + 2);
  ShardReader r(path);
  ASSERT_EQ(r.drives().size(), 2u);
  EXPECT_EQ(r.config()["seq_len"], 3);
  EXPECT_EQ(r.format_version(), kShardFormatVersion);
  EXPECT_EQ(r.compression_level(), 6);
  EXPECT_EQ(r.ContentChecksum(), summary.checksum);
  const DriveMeta& m = r.drives()[0];
  EXPECT_EQ(m.name, "drive_a");
  EXPECT_EQ(m.source_index, a.meta.source_index);
  EXPECT_EQ(m.source_files, a.meta.source_files);
  EXPECT_EQ(m.timestamps, a.meta.timestamps);
  EXPECT_EQ(m.windows, a.meta.windows);
  EXPECT_TRUE(m.K.isApprox(a.meta.K, 0));
  EXPECT_DOUBLE_EQ(m.T_world_cam[5](2, 3), 2.5);
  EXPECT_FALSE(r.drives()[1].has_depth);
  EXPECT_TRUE(r.ReadDepth(1, 0).empty());
  for (int f = 0; f < 6; ++f) {
    const cv::Mat im = r.ReadImage(0, f);
    EXPECT_EQ(cv::norm(im, a.images[f], cv::NORM_INF), 0) << f;
    const cv::Mat z = r.ReadDepth(0, f);
    // uint16 metres*256: exact for the multiples of 1/256 written above; zeros stay zero.
    EXPECT_EQ(cv::norm(z, a.depths[f], cv::NORM_INF), 0) << f;
  }
  EXPECT_EQ(cv::norm(r.ReadImage(1, 3), b.images[3], cv::NORM_INF), 0);
  EXPECT_NO_THROW(r.VerifyAll());
}

TEST(Shard, ChecksumCatchesABitFlipAndNamesFileAndDataset) {
  testing::TempDir tmp("shard");
  const std::string path = (tmp / "flip.h5").string();
  Drive a = MakeDrive("drive_a", 3, 16, 24, 2, 7, false);
  ShardWriterOptions o;
  o.compression_level = 0;  // raw bytes on disk: the flip lands in frame 1 for sure
  {
    ShardWriter w(path, o);
    w.AddDrive(a.meta, a.images, a.depths);
    w.Finish();
  }
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string needle(reinterpret_cast<const char*>(a.images[1].data), 64);
  const size_t at = bytes.find(needle);
  ASSERT_NE(at, std::string::npos);
  bytes[at + 10] ^= 0x04;
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  ShardReader r(path, /*verify_checksums=*/true);  // small datasets are intact
  EXPECT_NO_THROW(r.ReadImage(0, 0));
  try {
    r.ReadImage(0, 1);
    FAIL() << "bit flip not detected";
  } catch (const std::exception& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    EXPECT_NE(msg.find("/drive_0000/frames"), std::string::npos) << msg;
  }
  EXPECT_THROW(r.VerifyAll(), std::runtime_error);
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}
void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// A shard cut short (a copy interrupted, a full disk) is refused on open, naming the file.
TEST(Shard, TruncatedShardIsRefusedNamingTheFile) {
  testing::TempDir tmp("shard");
  const std::string path = (tmp / "cut.h5").string();
  Drive a = MakeDrive("drive_a", 4, 16, 24, 2, 5, true);
  {
    ShardWriter w(path, ShardWriterOptions{});
    w.AddDrive(a.meta, a.images, a.depths);
    w.Finish();
  }
  const std::string bytes = ReadBytes(path);
  for (const size_t keep : {bytes.size() - 1, bytes.size() * 9 / 10, bytes.size() / 2, size_t{100}, size_t{4}}) {
    WriteBytes(path, bytes.substr(0, keep));
    try {
      ShardReader r(path);
      r.VerifyAll();
      FAIL() << "a shard truncated to " << keep << " of " << bytes.size() << " bytes was accepted";
    } catch (const std::runtime_error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(msg.rfind(path + ": ", 0), 0u) << msg;
      EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
    }
  }
  WriteBytes(path, bytes);
  EXPECT_NO_THROW(ShardReader(path).VerifyAll());
}

// A bit flip in a small dataset (here a pose) is caught when the shard is opened, naming the dataset.
TEST(Shard, BitFlipInPosesIsCaughtOnOpenNamingTheDataset) {
  testing::TempDir tmp("shard");
  const std::string path = (tmp / "flip.h5").string();
  Drive a = MakeDrive("drive_a", 3, 16, 24, 2, 7, false);
  a.meta.T_world_cam[1](0, 3) = 1234.5678;  // a value easy to find in the file
  {
    ShardWriter w(path, ShardWriterOptions{});
    w.AddDrive(a.meta, a.images, a.depths);
    w.Finish();
  }
  std::string bytes = ReadBytes(path);
  const double v = 1234.5678;
  const size_t at = bytes.find(std::string(reinterpret_cast<const char*>(&v), sizeof(v)));
  ASSERT_NE(at, std::string::npos);
  bytes[at + 2] ^= 0x10;
  WriteBytes(path, bytes);
  for (const bool verify : {true, false}) {
    // With verification off, HDF5's own Fletcher32 filter still refuses the chunk.
    try {
      ShardReader r(path, verify);
      FAIL() << "bit flip in T_world_cam not detected (verify=" << verify << ")";
    } catch (const std::runtime_error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(path), std::string::npos) << msg;
      EXPECT_NE(msg.find("/drive_0000/T_world_cam"), std::string::npos) << msg;
    }
  }
}

// Corrupt metadata that the checksums do not cover (attributes, dataset shapes), reduced from
// fuzz/shard_fuzz findings and rebuilt here with the HDF5 API: refused with a message, never used
// for allocations or index arithmetic.
TEST(Shard, CorruptAttributesAndShapesAreRefused) {
  testing::TempDir tmp("shard");
  const std::string good = (tmp / "good.h5").string();
  Drive a = MakeDrive("drive_a", 3, 8, 12, 2, 3, false);
  {
    ShardWriter w(good, ShardWriterOptions{});
    w.AddDrive(a.meta, a.images, a.depths);
    w.Finish();
  }
  auto corrupt = [&](const std::string& name, const std::function<void(hid_t group)>& edit) {
    const std::string path = (tmp / name).string();
    fs::copy_file(good, path, fs::copy_options::overwrite_existing);
    const hid_t fapl = Hdf5FileAccess(Hdf5Access::kWrite, path);
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    EXPECT_GE(file, 0);
    const hid_t group = H5Gopen2(file, "drive_0000", H5P_DEFAULT);
    edit(group);
    H5Gclose(group);
    H5Fclose(file);
    return path;
  };
  auto set_int_attr = [](hid_t obj, const char* attr, int32_t v) {
    const hid_t a = H5Aopen(obj, attr, H5P_DEFAULT);
    EXPECT_GE(H5Awrite(a, H5T_NATIVE_INT32, &v), 0);
    H5Aclose(a);
  };
  // seq_len < 0 made the windows loop index past the data.
  for (const int32_t bad : {-1, 0, 1 << 20}) {
    const std::string path = corrupt("seq_len.h5", [&](hid_t g) { set_int_attr(g, "seq_len", bad); });
    testing::ExpectError([&] { ShardReader r(path, /*verify_checksums=*/false); },
                         path + ": attribute /drive_0000/seq_len = " + std::to_string(bad) + " is out of range");
  }
  {
    const std::string path = corrupt("width.h5", [&](hid_t g) { set_int_attr(g, "width", -12); });
    testing::ExpectError([&] { ShardReader r(path, false); }, "attribute /drive_0000/width = -12 is out of range");
  }
  // source_files with more names than frames: H5S_ALL would have written past the name buffer.
  {
    const std::string path = corrupt("names.h5", [&](hid_t g) {
      EXPECT_GE(H5Ldelete(g, "source_files", H5P_DEFAULT), 0);
      const hid_t type = H5Tcopy(H5T_C_S1);
      H5Tset_size(type, 64);
      const hsize_t dims[1] = {1000};
      const hid_t space = H5Screate_simple(1, dims, nullptr);
      const hid_t ds = H5Dcreate2(g, "source_files", type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      std::vector<char> names(64 * 1000, 'x');
      EXPECT_GE(H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, names.data()), 0);
      const hid_t aspace = H5Screate(H5S_SCALAR);
      const hid_t attr = H5Acreate2(ds, "crc32", H5T_STD_U32LE, aspace, H5P_DEFAULT, H5P_DEFAULT);
      const uint32_t crc = 0;
      H5Awrite(attr, H5T_NATIVE_UINT32, &crc);
      H5Aclose(attr);
      H5Sclose(aspace);
      H5Dclose(ds);
      H5Sclose(space);
      H5Tclose(type);
    });
    testing::ExpectError([&] { ShardReader r(path, false); },
                         "dataset /drive_0000/source_files does not hold one name per frame (3)");
  }
  EXPECT_NO_THROW(ShardReader(good).VerifyAll());
}

// Format 2: a gray drive is stored as one channel (dims [F, H, W, 1], its CRCs over those bytes) and read
// back as RGB with three equal channels; an RGB drive beside it in the same shard is unchanged.
TEST(Shard, GrayDriveIsStoredAsOneChannelAndReadAsRgb) {
  testing::TempDir tmp("shard");
  const std::string path = (tmp / "gray.h5").string();
  Drive gray = MakeDrive("gray", 4, 10, 14, 2, 11, true);
  gray.meta.channels = 1;
  for (cv::Mat& im : gray.images) cv::extractChannel(im.clone(), im, 1);
  const Drive rgb = MakeDrive("rgb", 3, 10, 14, 2, 12, false);
  ShardSummary summary;
  {
    ShardWriter w(path, ShardWriterOptions{});
    w.AddDrive(gray.meta, gray.images, gray.depths);
    w.AddDrive(rgb.meta, rgb.images, rgb.depths);
    summary = w.Finish();
  }
  ShardReader r(path);
  EXPECT_EQ(r.ContentChecksum(), summary.checksum);
  ASSERT_EQ(r.drives().size(), 2u);
  EXPECT_EQ(r.drives()[0].channels, 1);
  EXPECT_EQ(r.drives()[1].channels, 3);
  for (int f = 0; f < 4; ++f) {
    const cv::Mat im = r.ReadImage(0, f);
    ASSERT_EQ(im.type(), CV_8UC3);
    std::vector<cv::Mat> planes;
    cv::split(im, planes);
    for (const cv::Mat& p : planes) EXPECT_EQ(cv::norm(p, gray.images[f], cv::NORM_INF), 0) << f;
    EXPECT_EQ(cv::norm(r.ReadDepth(0, f), gray.depths[f], cv::NORM_INF), 0) << f;
  }
  EXPECT_EQ(cv::norm(r.ReadImage(1, 2), rgb.images[2], cv::NORM_INF), 0);
  EXPECT_NO_THROW(r.VerifyAll());
  {
    const hid_t fapl = Hdf5FileAccess(Hdf5Access::kRead, path);
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl);
    H5Pclose(fapl);
    ASSERT_GE(file, 0);
    const hid_t ds = H5Dopen2(file, "drive_0000/frames", H5P_DEFAULT);
    const hid_t space = H5Dget_space(ds);
    hsize_t dims[4] = {};
    ASSERT_EQ(H5Sget_simple_extent_ndims(space), 4);
    H5Sget_simple_extent_dims(space, dims, nullptr);
    EXPECT_EQ(dims[3], 1u);
    H5Sclose(space);
    H5Dclose(ds);
    H5Fclose(file);
  }
  // The images must match the drive's channel count.
  Drive wrong = MakeDrive("wrong", 3, 10, 14, 2, 13, false);
  wrong.meta.channels = 1;
  ShardWriter w((tmp / "wrong.h5").string(), ShardWriterOptions{});
  testing::ExpectError([&] { w.AddDrive(wrong.meta, wrong.images, wrong.depths); },
                       "drive wrong: an image has 3 channels, the drive 1");
  wrong.meta.channels = 2;
  EXPECT_THROW(w.AddDrive(wrong.meta, wrong.images, wrong.depths), std::invalid_argument);
  // Frames encoded as RGB handed over as a gray drive: refused before anything is written.
  wrong.meta.channels = 3;
  EncodedDrive encoded = EncodeDrive(wrong.meta, wrong.images, wrong.depths, ShardWriterOptions{}.filters());
  encoded.meta.channels = 1;
  testing::ExpectError([&] { w.AddEncodedDrive(encoded); }, "drive wrong: an encoded image of 420 bytes, the drive's are 140");
}

// Format 1 shards (every drive RGB) are still read; a one-channel drive in a format 1 shard and a format
// newer than this rdvo are refused.
TEST(Shard, ReadsFormatOneAndRefusesNewerOrMismatchedShapes) {
  testing::TempDir tmp("shard");
  const Drive rgb = MakeDrive("rgb", 3, 8, 12, 2, 21, false);
  Drive gray = MakeDrive("gray", 3, 8, 12, 2, 22, false);
  gray.meta.channels = 1;
  for (cv::Mat& im : gray.images) cv::extractChannel(im.clone(), im, 0);
  auto write = [&](const std::string& name, const Drive& d, int32_t version) {
    const std::string path = (tmp / name).string();
    {
      ShardWriter w(path, ShardWriterOptions{});
      w.AddDrive(d.meta, d.images, d.depths);
      w.Finish();
    }
    const hid_t fapl = Hdf5FileAccess(Hdf5Access::kWrite, path);
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    EXPECT_GE(file, 0);
    const hid_t a = H5Aopen(file, "format_version", H5P_DEFAULT);
    EXPECT_GE(H5Awrite(a, H5T_NATIVE_INT32, &version), 0);
    H5Aclose(a);
    H5Fclose(file);
    return path;
  };
  const std::string v1 = write("v1.h5", rgb, 1);
  ShardReader r(v1);
  EXPECT_EQ(r.format_version(), 1);
  EXPECT_EQ(r.drives()[0].channels, 3);
  EXPECT_EQ(cv::norm(r.ReadImage(0, 1), rgb.images[1], cv::NORM_INF), 0);
  EXPECT_NO_THROW(r.VerifyAll());
  const std::string v1_gray = write("v1_gray.h5", gray, 1);
  testing::ExpectError([&] { ShardReader bad(v1_gray); }, v1_gray + ": dataset /drive_0000/frames has an unexpected shape");
  const std::string v3 = write("v3.h5", rgb, kShardFormatVersion + 1);
  testing::ExpectError([&] { ShardReader bad(v3); },
                       v3 + ": shard format version " + std::to_string(kShardFormatVersion + 1) +
                           ", this rdvo reads versions 1 to " + std::to_string(kShardFormatVersion));
}

TEST(Shard, ManifestUsesRelativePathsAndRefusesEscapes) {
  testing::TempDir tmp("manifest");
  Manifest m;
  m.rdvo_version = "x";
  m.shard_format_version = kShardFormatVersion;
  ManifestShard s;
  s.path = (tmp / "shard_00000.h5").string();
  s.drives = {"d0", "d1"};
  s.drive_frames = {3, 4};
  s.drive_windows = {1, 2};
  s.frames = 7;
  s.windows = 3;
  s.checksum = "crc32:deadbeef";
  m.shards.push_back(s);
  WriteManifest((tmp / "manifest.json").string(), m);
  {
    std::ifstream in(tmp / "manifest.json");
    const auto j = nlohmann::json::parse(in);
    EXPECT_EQ(j["shards"][0]["path"], "shard_00000.h5");
    EXPECT_EQ(j["total_frames"], 7);
  }
  const Manifest back = ReadManifest(tmp.path().string());
  ASSERT_EQ(back.shards.size(), 1u);
  EXPECT_EQ(back.shards[0].path, s.path);
  EXPECT_EQ(back.shards[0].drive_windows[1], 2);
  EXPECT_EQ(back.total_windows(), 3);
  for (const std::string bad : {"../evil.h5", "/etc/passwd", "a/../../b.h5"}) {
    std::ifstream in(tmp / "manifest.json");
    auto j = nlohmann::json::parse(in);
    j["shards"][0]["path"] = bad;
    std::ofstream(tmp / "bad.json") << j.dump();
    try {
      ReadManifest((tmp / "bad.json").string());
      FAIL() << bad;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("refused"), std::string::npos) << e.what();
    }
  }
}

TEST(Shard, Crc32MatchesTheStandardCheckValue) {
  EXPECT_EQ(Crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(Crc32("6789", 4, Crc32("12345", 5)), 0xCBF43926u);
}

}  // namespace
}  // namespace rdvo::preprocess
