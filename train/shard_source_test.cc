// OpenShardSource: the training windows of hand-made shards (every frame a known constant colour, every
// depth a known constant), in manifest order, with K and depth per drive, and the windows each of three
// ranks reads through the DistributedSampler the trainer uses; plus the errors it reports.
#include "train/shard_source.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "pipeline/sampler.h"
#include "preprocess/manifest.h"
#include "preprocess/shard.h"
#include "tests/test_util.h"

namespace rdvo::train {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::ExpectError;
using rdvo::testing::TempDir;

constexpr int kH = 8, kW = 12;

// Frame f of drive d: every pixel RGB = (10 + f, 100 + d, 200), depth (f + 1) * 1.5 m except pixel
// (0, 0) which has none. K: fx = 50 + d.
struct HandDrive {
  preprocess::DriveMeta meta;
  std::vector<cv::Mat> images, depths;
};

HandDrive MakeDrive(int id, int frames, const std::vector<std::vector<int32_t>>& windows, bool depth) {
  HandDrive d;
  d.meta.name = "drive" + std::to_string(id);
  d.meta.height = kH;
  d.meta.width = kW;
  d.meta.K << 50 + id, 0, 5.5, 0, 60, 3.5, 0, 0, 1;
  d.meta.has_depth = depth;
  d.meta.seq_len = static_cast<int>(windows.front().size());
  d.meta.windows = windows;
  for (int f = 0; f < frames; ++f) {
    d.images.emplace_back(kH, kW, CV_8UC3, cv::Scalar(10 + f, 100 + id, 200));
    if (depth) {
      cv::Mat z(kH, kW, CV_32F, cv::Scalar(1.5f * (f + 1)));
      z.at<float>(0, 0) = 0.f;
      d.depths.push_back(z);
    }
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(2, 3) = 0.5 * f;
    d.meta.T_world_cam.push_back(T);
    d.meta.source_index.push_back(f);
    d.meta.source_files.push_back(d.meta.name + "/" + std::to_string(f) + ".png");
    d.meta.timestamps.push_back(0.1 * f);
  }
  return d;
}

// Shards (each a list of drives) + manifest.json in dir.
void WriteDataset(const fs::path& dir, const std::vector<std::vector<const HandDrive*>>& shards) {
  preprocess::Manifest manifest;
  manifest.shard_format_version = preprocess::kShardFormatVersion;
  for (size_t s = 0; s < shards.size(); ++s) {
    preprocess::ShardWriter writer((dir / ("shard_" + std::to_string(s) + ".h5")).string(),
                                   preprocess::ShardWriterOptions());
    for (const HandDrive* d : shards[s]) writer.AddDrive(d->meta, d->images, d->depths);
    manifest.shards.push_back(preprocess::ManifestEntryFor(writer.Finish()));
  }
  preprocess::WriteManifest((dir / "manifest.json").string(), manifest);
}

// What window i must hold: drive id and its frame indices.
struct Expected {
  int drive;
  std::vector<int> frames;
  bool depth;
};

class ShardSourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    a_ = MakeDrive(0, 6, {{0, 1, 2}, {1, 2, 3}, {2, 3, 4}, {3, 4, 5}}, true);
    b_ = MakeDrive(1, 5, {{0, 1, 2}, {2, 3, 4}}, false);  // stride 2, no depth
    c_ = MakeDrive(2, 4, {{0, 2, 3}, {1, 2, 3}}, true);   // a hand-made table with a gap
    WriteDataset(tmp_.path(), {{&a_, &b_}, {&c_}});
    // Manifest order: shard 0 (drive0 then drive1), then shard 1.
    expected_ = {{0, {0, 1, 2}, true}, {0, {1, 2, 3}, true}, {0, {2, 3, 4}, true}, {0, {3, 4, 5}, true},
                 {1, {0, 1, 2}, false}, {1, {2, 3, 4}, false}, {2, {0, 2, 3}, true}, {2, {1, 2, 3}, true}};
  }

  // Checks one window's tensors against the hand-made content of `e`.
  static void ExpectWindow(const TrainWindow& w, const Expected& e, const std::string& what) {
    ASSERT_EQ(w.images.sizes(), (at::IntArrayRef{3, 3, kH, kW})) << what;
    for (int t = 0; t < 3; ++t) {
      const int f = e.frames[t];
      EXPECT_TRUE(torch::allclose(w.images[t][0], torch::full({kH, kW}, (10 + f) / 255.0f))) << what << " t=" << t;
      EXPECT_TRUE(torch::allclose(w.images[t][1], torch::full({kH, kW}, (100 + e.drive) / 255.0f))) << what;
      EXPECT_TRUE(torch::allclose(w.images[t][2], torch::full({kH, kW}, 200 / 255.0f))) << what;
    }
    ASSERT_EQ(w.K.sizes(), (at::IntArrayRef{3, 3})) << what;
    EXPECT_FLOAT_EQ(w.K[0][0].item<float>(), 50.0f + e.drive) << what;
    EXPECT_FLOAT_EQ(w.K[1][1].item<float>(), 60.0f) << what;
    EXPECT_FLOAT_EQ(w.K[0][2].item<float>(), 5.5f) << what;
    EXPECT_FLOAT_EQ(w.K[1][2].item<float>(), 3.5f) << what;
    ASSERT_EQ(w.depth.defined(), e.depth) << what;
    if (!e.depth) return;
    ASSERT_EQ(w.depth.sizes(), (at::IntArrayRef{3, 1, kH, kW})) << what;
    for (int t = 0; t < 3; ++t) {
      EXPECT_EQ(w.depth[t][0][0][0].item<float>(), 0.0f) << what;  // the missing pixel
      EXPECT_EQ(w.depth[t][0][kH - 1][kW - 1].item<float>(), 1.5f * (e.frames[t] + 1)) << what;
      EXPECT_EQ(w.depth[t].sum().item<double>(), 1.5 * (e.frames[t] + 1) * (kH * kW - 1)) << what;
    }
  }

  TempDir tmp_{"rdvo-shardsrc"};
  HandDrive a_, b_, c_;
  std::vector<Expected> expected_;
};

TEST_F(ShardSourceTest, WindowsInManifestOrderWithTheirFramesKAndDepth) {
  // A folder and its manifest.json open the same source.
  for (const fs::path& p : {tmp_.path(), tmp_.path() / "manifest.json"}) {
    const auto source = OpenShardSource(p.string(), kH, kW);
    ASSERT_EQ(source->size(), 8) << p;
    for (int64_t i = 0; i < source->size(); ++i)
      ExpectWindow(source->Get(i), expected_[static_cast<size_t>(i)], p.string() + " window " + std::to_string(i));
    // What goes into a checkpoint's config.json as "data": the shards' window sampling rule.
    const auto d = source->Describe();
    EXPECT_EQ(d.at("window_sampling").get<std::string>(), "keyframes") << d;
    EXPECT_NE(d.at("window_rule").get<std::string>().find("keyframe"), std::string::npos) << d;
    EXPECT_TRUE(d.contains("preprocess"));
  }
}

TEST_F(ShardSourceTest, EachRankReadsItsStridedShareOfTheWindows) {
  const auto source = OpenShardSource(tmp_.path().string(), kH, kW);
  // 8 windows over 3 ranks without shuffle: padded by wrap-around to 9 = [0..7, 0]; rank r takes r, r+3, r+6.
  const std::vector<std::vector<int64_t>> share = {{0, 3, 6}, {1, 4, 7}, {2, 5, 0}};
  std::vector<int> seen(8, 0);
  for (int rank = 0; rank < 3; ++rank) {
    pipeline::DistributedSampler sampler(source->size(), rank, 3, /*seed=*/5, /*shuffle=*/false);
    sampler.SetEpoch(0);
    ASSERT_EQ(sampler.Indices(), share[rank]) << rank;
    // Batches of 2 as the trainer draws them (pipeline/sampler.h): global steps of 6 windows. Step 0 =
    // entries 0, 1 of the rank's share; step 1 = positions 6 + r and 9 + r of the epoch, those past
    // the end padded from its start (window (p % 8)).
    ASSERT_EQ(sampler.StepsPerEpoch(2), 2);
    const std::vector<std::vector<int64_t>> batches = {{share[rank][0], share[rank][1]}, {(6 + rank) % 8, (9 + rank) % 8}};
    for (int64_t step = 0; step < 2; ++step) {
      const auto indices = sampler.BatchIndices(step, 2);
      ASSERT_EQ(indices, batches[step]) << rank << " " << step;
      std::vector<TrainWindow> windows;
      for (int64_t i : indices) windows.push_back(source->Get(i));
      const TrainBatch batch = MakeBatch(windows);
      ASSERT_EQ(batch.images.sizes(), (at::IntArrayRef{2, 3, 3, kH, kW}));
      for (int k = 0; k < 2; ++k) {
        const Expected& e = expected_[static_cast<size_t>(indices[k])];
        ExpectWindow({batch.images[k], batch.K[k], e.depth && batch.depth.defined() ? batch.depth[k] : torch::Tensor()},
                     {e.drive, e.frames, e.depth && batch.depth.defined()},
                     "rank " + std::to_string(rank) + " step " + std::to_string(step));
      }
      // A batch mixing a window without depth (drive1) carries no depth at all (MakeBatch's contract).
      const bool all_depth = expected_[indices[0]].depth && expected_[indices[1]].depth;
      EXPECT_EQ(batch.depth.defined(), all_depth) << rank << " " << step;
    }
    for (int64_t i : sampler.Indices()) ++seen[static_cast<size_t>(i)];
  }
  // Together the ranks cover every window; only window 0 (the padding) is read twice.
  EXPECT_EQ(seen, (std::vector<int>{2, 1, 1, 1, 1, 1, 1, 1}));
}

TEST_F(ShardSourceTest, RefusesAnotherResolutionAnEmptyDatasetAndAMissingPath) {
  ExpectError([&] { OpenShardSource(tmp_.path().string(), 32, 104); },
              "frames are 8x12 but the model config expects 32x104");
  ExpectError([&] { OpenShardSource((tmp_ / "nothing").string(), kH, kW); }, (tmp_ / "nothing").string());
  // A manifest listing no shard, and one whose only shard holds no drive (every drive was shorter than
  // the window: preprocess records it as skipped): nothing to train on.
  TempDir empty("rdvo-shardsrc-empty");
  preprocess::Manifest m;
  m.shard_format_version = preprocess::kShardFormatVersion;
  preprocess::WriteManifest((empty / "manifest.json").string(), m);
  ExpectError([&] { OpenShardSource(empty.path().string(), kH, kW); }, "lists no shards");
  {
    preprocess::ShardWriter writer((empty / "shard_0.h5").string(), preprocess::ShardWriterOptions());
    writer.AddSkippedDrive("too_short");
    m.shards.push_back(preprocess::ManifestEntryFor(writer.Finish()));
  }
  preprocess::WriteManifest((empty / "manifest.json").string(), m);
  ExpectError([&] { OpenShardSource(empty.path().string(), kH, kW); }, empty.path().string() + " has no windows");
}

}  // namespace
}  // namespace rdvo::train
