// `rdvo inspect` of shards and manifests (InspectShard, InspectManifest, DumpWindow) on a hand-made shard
// whose every reported number is known: frames, windows, K, source indices, keyframe baselines from the
// poses, depth coverage from the zeroed rows, file size and compression ratio, checksum status (also
// after a bit flip), manifest consistency, and the PNG strip pixel by pixel.
#include "preprocess/inspect.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "preprocess/keyframes.h"
#include "preprocess/manifest.h"
#include "preprocess/shard.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using rdvo::testing::TempDir;

constexpr int kH = 6, kW = 10;

// Frame f of drive d: RGB (10 f + row, 100 + col, 200 + d).
cv::Mat Frame(int d, int f) {
  cv::Mat im(kH, kW, CV_8UC3);
  for (int r = 0; r < kH; ++r)
    for (int c = 0; c < kW; ++c) im.at<cv::Vec3b>(r, c) = cv::Vec3b(10 * f + r, 100 + c, 200 + d);
  return im;
}

struct HandDrive {
  DriveMeta meta;
  std::vector<cv::Mat> images, depths;
};

// d0: 4 frames at z = 0, 0.5, 1.5, 1.9 m (baselines 0.5, 1.0, 0.4), source frames 3, 5, 8, 9, depth
// 2 (f + 1) m with rows 0..f empty; windows of 2. d1: 3 frames, no poses, no depth.
HandDrive Drive0() {
  HandDrive d;
  d.meta.name = "seq/d0";
  d.meta.height = kH;
  d.meta.width = kW;
  d.meta.K << 20, 0, 4.5, 0, 21, 2.5, 0, 0, 1;
  d.meta.has_depth = true;
  d.meta.seq_len = 2;
  const double z[] = {0, 0.5, 1.5, 1.9};
  const int64_t source[] = {3, 5, 8, 9};
  for (int f = 0; f < 4; ++f) {
    d.images.push_back(Frame(0, f));
    cv::Mat depth(kH, kW, CV_32F, cv::Scalar(2.0f * (f + 1)));
    depth.rowRange(0, f + 1).setTo(0);
    d.depths.push_back(depth);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(2, 3) = z[f];
    d.meta.T_world_cam.push_back(T);
    d.meta.source_index.push_back(source[f]);
    d.meta.source_files.push_back("seq/d0/" + std::to_string(source[f]) + ".png");
    d.meta.timestamps.push_back(0.1 * source[f]);
  }
  d.meta.windows = MakeWindows(4, 2, 1);
  return d;
}

HandDrive Drive1() {
  HandDrive d;
  d.meta.name = "seq/d1";
  d.meta.height = kH;
  d.meta.width = kW;
  d.meta.K << 30, 0, 5, 0, 30, 3, 0, 0, 1;
  d.meta.has_poses = false;
  d.meta.seq_len = 2;
  for (int f = 0; f < 3; ++f) {
    d.images.push_back(Frame(1, f));
    d.meta.T_world_cam.push_back(Eigen::Matrix4d::Constant(std::nan("")));
    d.meta.source_index.push_back(f);
    d.meta.source_files.push_back("seq/d1/" + std::to_string(f) + ".png");
    d.meta.timestamps.push_back(std::nan(""));
  }
  d.meta.windows = MakeWindows(3, 2, 1);
  return d;
}

class InspectTest : public ::testing::Test {
 protected:
  void SetUp() override {
    d0_ = Drive0();
    d1_ = Drive1();
    ShardWriterOptions o;
    o.compression_level = 0;  // raw frames on disk (the bit flip below finds them)
    o.config = {{"seq_len", 2}};
    ShardWriter w(shard_.string(), o);
    w.AddDrive(d0_.meta, d0_.images, d0_.depths);
    w.AddDrive(d1_.meta, d1_.images, d1_.depths);
    summary_ = w.Finish();
    Manifest m;
    m.shard_format_version = kShardFormatVersion;
    m.rdvo_version = "test";
    m.shards.push_back(ManifestEntryFor(summary_));
    WriteManifest((tmp_ / "manifest.json").string(), m);
  }
  TempDir tmp_{"rdvo-inspect"};
  fs::path shard_ = tmp_ / "shard_00000.h5";
  HandDrive d0_, d1_;
  ShardSummary summary_;
};

TEST_F(InspectTest, ShardFieldsEqualTheKnownContent) {
  const json j = InspectShard(shard_.string(), /*verify=*/true);
  EXPECT_EQ(j["path"], shard_.string());
  EXPECT_EQ(j["bytes"], static_cast<int64_t>(fs::file_size(shard_)));
  EXPECT_EQ(j["format_version"], kShardFormatVersion);
  EXPECT_EQ(j["compression_level"], 0);
  EXPECT_EQ(j["config"], (json{{"seq_len", 2}}));
  EXPECT_EQ(j["content_checksum"], summary_.checksum);
  EXPECT_EQ(j["checksum_status"], "verified");
  EXPECT_EQ(j["frames"], 7);
  EXPECT_EQ(j["windows"], 3 + 2);
  EXPECT_DOUBLE_EQ(j["compression_ratio"].get<double>(), 7.0 * kH * kW * 3 / static_cast<double>(fs::file_size(shard_)));
  ASSERT_EQ(j["drives"].size(), 2u);
  const json& a = j["drives"][0];
  EXPECT_EQ(a["name"], "seq/d0");
  EXPECT_EQ(a["frames"], 4);
  EXPECT_EQ(a["windows"], 3);
  EXPECT_EQ(a["seq_len"], 2);
  EXPECT_EQ(a["height"], kH);
  EXPECT_EQ(a["width"], kW);
  EXPECT_EQ(a["K"], (json{{20.0, 0.0, 4.5}, {0.0, 21.0, 2.5}, {0.0, 0.0, 1.0}}));
  EXPECT_EQ(a["has_poses"], true);
  EXPECT_EQ(a["has_depth"], true);
  EXPECT_EQ(a["source_index_first"], 3);
  EXPECT_EQ(a["source_index_last"], 9);
  // Baselines 0.5, 1.0, 0.4 m.
  EXPECT_NEAR(a["baseline_m"]["min"].get<double>(), 0.4, 1e-12);
  EXPECT_NEAR(a["baseline_m"]["median"].get<double>(), 0.5, 1e-12);
  EXPECT_NEAR(a["baseline_m"]["mean"].get<double>(), 1.9 / 3, 1e-12);
  EXPECT_NEAR(a["baseline_m"]["max"].get<double>(), 1.0, 1e-12);
  // Frame f has f + 1 empty rows of 10: (50 + 40 + 30 + 20) valid of 240 pixels.
  EXPECT_DOUBLE_EQ(a["depth_coverage"].get<double>(), 140.0 / 240.0);
  const json& b = j["drives"][1];
  EXPECT_EQ(b["name"], "seq/d1");
  EXPECT_EQ(b["frames"], 3);
  EXPECT_EQ(b["windows"], 2);
  EXPECT_EQ(b["has_poses"], false);
  EXPECT_TRUE(b["baseline_m"].is_null());
  EXPECT_FALSE(b.contains("depth_coverage"));
  EXPECT_EQ(b["source_index_first"], 0);
  EXPECT_EQ(b["source_index_last"], 2);
  EXPECT_EQ(InspectShard(shard_.string(), false)["checksum_status"], "not checked (use --verify)");
}

TEST_F(InspectTest, ABitFlipInAFrameFailsTheVerifyNamingTheDataset) {
  std::string bytes;
  {
    std::ifstream in(shard_, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string needle(reinterpret_cast<const char*>(d0_.images[2].data), 3 * kW);
  const size_t at = bytes.find(needle);
  ASSERT_NE(at, std::string::npos);
  bytes[at + 4] ^= 0x10;
  std::ofstream(shard_, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  const json j = InspectShard(shard_.string(), true);
  const std::string status = j["checksum_status"];
  EXPECT_EQ(status.rfind("FAILED: ", 0), 0u) << status;
  EXPECT_NE(status.find("frames"), std::string::npos) << status;
  EXPECT_EQ(InspectShard(shard_.string(), false)["checksum_status"], "not checked (use --verify)");
  EXPECT_EQ(InspectManifest(tmp_.path().string(), true)["checksum_status"], "FAILED");
}

TEST_F(InspectTest, ManifestTotalsAndConsistencyWithItsShards) {
  json j = InspectManifest(tmp_.path().string(), true);
  EXPECT_EQ(j["manifest"], (tmp_ / "manifest.json").string());
  EXPECT_EQ(j["rdvo_version"], "test");
  EXPECT_EQ(j["total_frames"], 7);
  EXPECT_EQ(j["total_windows"], 5);
  EXPECT_EQ(j["task_index"], 0);
  EXPECT_EQ(j["task_count"], 1);
  ASSERT_EQ(j["shards"].size(), 1u);
  EXPECT_EQ(j["shards"][0]["matches_manifest"], true);
  EXPECT_EQ(j["shards"][0]["manifest_checksum"], summary_.checksum);
  EXPECT_EQ(j["checksum_status"], "verified");
  EXPECT_EQ(InspectManifest(tmp_.path().string(), false)["checksum_status"], "manifest consistent (use --verify)");

  // A manifest whose window count or checksum disagrees with the shard, and one naming a missing shard.
  json m = json::parse(std::ifstream(tmp_ / "manifest.json"));
  m["shards"][0]["windows"] = 6;
  std::ofstream(tmp_ / "wrong.json") << m.dump();
  j = InspectManifest((tmp_ / "wrong.json").string(), false);
  EXPECT_EQ(j["total_windows"], 6);
  EXPECT_EQ(j["shards"][0]["matches_manifest"], false);
  EXPECT_EQ(j["checksum_status"], "FAILED");
  m["shards"][0]["windows"] = 5;
  m["shards"][0]["checksum"] = "crc32:00000000";
  std::ofstream(tmp_ / "wrong.json", std::ios::trunc) << m.dump();
  EXPECT_EQ(InspectManifest((tmp_ / "wrong.json").string(), false)["shards"][0]["matches_manifest"], false);
  m["shards"][0]["path"] = "gone.h5";
  std::ofstream(tmp_ / "wrong.json", std::ios::trunc) << m.dump();
  j = InspectManifest((tmp_ / "wrong.json").string(), false);
  EXPECT_EQ(j["shards"][0]["path"], (tmp_ / "gone.h5").string());
  EXPECT_NE(j["shards"][0]["error"].get<std::string>().find("gone.h5"), std::string::npos) << j;
  EXPECT_EQ(j["checksum_status"], "FAILED");
}

TEST_F(InspectTest, DumpWindowStripsTheFramesAndTheirDepth) {
  const fs::path out = tmp_ / "png";
  // Window 1 = d0's frames 1, 2: frames on top (BGR on disk), depth below: a constant depth has one
  // inverse depth, the maximum, so MAGMA's top colour where depth exists and black where it does not.
  const std::string png = DumpWindow((tmp_ / "manifest.json").string(), 1, out.string());
  EXPECT_EQ(png, (out / "window_1.png").string());
  const cv::Mat strip = cv::imread(png, cv::IMREAD_COLOR);
  ASSERT_EQ(strip.size(), cv::Size(2 * kW, 2 * kH));
  cv::Mat top_colour;
  cv::applyColorMap(cv::Mat(1, 1, CV_8U, cv::Scalar(255)), top_colour, cv::COLORMAP_MAGMA);
  const cv::Vec3b magma_max = top_colour.at<cv::Vec3b>(0, 0);
  for (int k = 0; k < 2; ++k) {
    const int f = 1 + k;
    for (int r = 0; r < kH; ++r)
      for (int c = 0; c < kW; ++c) {
        EXPECT_EQ(strip.at<cv::Vec3b>(r, k * kW + c), cv::Vec3b(200, 100 + c, 10 * f + r)) << f << " " << r << " " << c;
        const cv::Vec3b expected_depth = r <= f ? cv::Vec3b(0, 0, 0) : magma_max;
        EXPECT_EQ(strip.at<cv::Vec3b>(kH + r, k * kW + c), expected_depth) << f << " " << r << " " << c;
      }
  }
  // Window 4 = d1's second window (frames 1, 2): no depth row. Counting goes on across drives.
  const cv::Mat no_depth = cv::imread(DumpWindow(shard_.string(), 4, out.string()), cv::IMREAD_COLOR);
  ASSERT_EQ(no_depth.size(), cv::Size(2 * kW, kH));
  EXPECT_EQ(no_depth.at<cv::Vec3b>(2, kW + 3), cv::Vec3b(201, 103, 22));
  rdvo::testing::ExpectError([&] { DumpWindow(shard_.string(), 5, out.string()); }, "window 5 out of range (5 windows)");
}

}  // namespace
}  // namespace rdvo::preprocess
