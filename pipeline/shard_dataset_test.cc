#include "pipeline/shard_dataset.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "pipeline/loader.h"
#include "preprocess/keyframes.h"
#include "preprocess/manifest.h"
#include "preprocess/preprocess.h"
#include "preprocess/shard.h"
#include "preprocess/synth.h"
#include "tests/test_util.h"

namespace rdvo::pipeline {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::TempDir;

class ShardDatasetTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

struct RenderedDrive {
  preprocess::DriveMeta meta;
  std::vector<cv::Mat> images, depths;
};

RenderedDrive RenderDrive(const std::string& name, uint64_t seed, int frames, int seq_len, bool with_depth) {
  preprocess::SynthOptions options;
  options.frames = frames;
  options.height = 24;
  options.width = 64;
  const preprocess::SynthScene scene(options, seed);
  RenderedDrive d;
  d.meta.name = name;
  d.meta.height = 24;
  d.meta.width = 64;
  d.meta.K = scene.K();
  d.meta.has_depth = with_depth;
  d.meta.seq_len = seq_len;
  for (int i = 0; i < frames; ++i) {
    cv::Mat rgb, depth;
    scene.Render(i, &rgb, &depth);
    d.images.push_back(rgb);
    if (with_depth) {
      // Quantise as the shard does (uint16 metres * 256) so equality is exact.
      cv::Mat q = preprocess::DepthToUint16(depth), back;
      q.convertTo(back, CV_32F, 1.0 / 256.0);
      d.depths.push_back(back);
    }
    d.meta.T_world_cam.push_back(scene.T_world_cam()[i]);
    d.meta.source_index.push_back(i);
    d.meta.source_files.push_back("synth/" + std::to_string(i) + ".png");
    d.meta.timestamps.push_back(scene.timestamps()[i]);
  }
  d.meta.windows = preprocess::MakeWindows(frames, seq_len, 1);
  return d;
}

// Writes drives into shards (a vector of drive lists) and a manifest in dir.
void WriteDataset(const fs::path& dir, const std::vector<std::vector<const RenderedDrive*>>& shards) {
  preprocess::Manifest manifest;
  manifest.root = dir.string();
  for (size_t s = 0; s < shards.size(); ++s) {
    const std::string path = (dir / ("shard_" + std::to_string(s) + ".h5")).string();
    preprocess::ShardWriter writer(path, preprocess::ShardWriterOptions());
    for (const RenderedDrive* d : shards[s]) writer.AddDrive(d->meta, d->images, d->depths);
    const preprocess::ShardSummary summary = writer.Finish();
    manifest.shards.push_back(preprocess::ManifestEntryFor(summary));
  }
  manifest.shard_format_version = preprocess::kShardFormatVersion;
  preprocess::WriteManifest((dir / "manifest.json").string(), manifest);
}

torch::Tensor ImageTensor(const cv::Mat& rgb) {
  return torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).permute({2, 0, 1}).to(torch::kFloat32).div(255.0);
}

TEST_F(ShardDatasetTest, WindowsOfAllShardsInManifestOrder) {
  TempDir dir("rdvo-dataset");
  const RenderedDrive a = RenderDrive("a", 1, 7, 3, true);   // 5 windows
  const RenderedDrive b = RenderDrive("b", 2, 5, 3, false);  // 3 windows, no depth
  const RenderedDrive c = RenderDrive("c", 3, 4, 3, true);   // 2 windows
  WriteDataset(dir.path(), {{&a, &b}, {&c}});
  const ShardDataset dataset(dir.path().string());
  ASSERT_EQ(dataset.size(), 10);
  EXPECT_EQ(dataset.seq_len(), 3);
  EXPECT_EQ(dataset.height(), 24);
  EXPECT_EQ(dataset.width(), 64);
  struct Expect {
    const RenderedDrive* drive;
    int64_t window;
  };
  std::vector<Expect> expected;
  for (int64_t w = 0; w < 5; ++w) expected.push_back({&a, w});
  for (int64_t w = 0; w < 3; ++w) expected.push_back({&b, w});
  for (int64_t w = 0; w < 2; ++w) expected.push_back({&c, w});
  for (int64_t i = 0; i < dataset.size(); ++i) {
    const WindowSample s = dataset.Get(i);
    const RenderedDrive& d = *expected[static_cast<size_t>(i)].drive;
    const int64_t w = expected[static_cast<size_t>(i)].window;
    EXPECT_EQ(s.drive, d.meta.name);
    EXPECT_EQ(s.index, i);
    ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 24, 64}));
    EXPECT_EQ(s.images.scalar_type(), torch::kFloat32);
    EXPECT_EQ(s.T_world_cam.scalar_type(), torch::kFloat64);
    for (int64_t t = 0; t < 3; ++t) {
      const int64_t f = w + t;  // stride-1 windows of consecutive frames
      EXPECT_EQ(s.frames[static_cast<size_t>(t)], f);
      EXPECT_TRUE(torch::equal(s.images[t], ImageTensor(d.images[static_cast<size_t>(f)]))) << i << " " << t;
      for (int r = 0; r < 4; ++r)
        for (int col = 0; col < 4; ++col)
          EXPECT_EQ(s.T_world_cam[t][r][col].item<double>(), d.meta.T_world_cam[static_cast<size_t>(f)](r, col));
      if (d.meta.has_depth) {
        const auto ref = torch::from_blob(d.depths[static_cast<size_t>(f)].data, {1, 24, 64}, torch::kFloat32);
        EXPECT_TRUE(torch::allclose(s.depth[t], ref, 0, 1e-6)) << i << " " << t;
      }
    }
    EXPECT_EQ(s.has_depth, d.meta.has_depth);
    EXPECT_EQ(s.depth.defined(), d.meta.has_depth);
    EXPECT_NEAR(s.K[0][0].item<double>(), d.meta.K(0, 0), 1e-4);
    EXPECT_NEAR(s.K[1][2].item<double>(), d.meta.K(1, 2), 1e-4);
  }
  EXPECT_THROW(dataset.Get(10), std::out_of_range);
  EXPECT_THROW(dataset.Get(-1), std::out_of_range);
  // Without depth loading, depth stays undefined.
  DatasetOptions no_depth;
  no_depth.load_depth = false;
  const ShardDataset light(dir.path().string(), no_depth);
  EXPECT_FALSE(light.Get(0).has_depth);
}

TEST_F(ShardDatasetTest, RefusesAStaleManifest) {
  TempDir dir("rdvo-dataset");
  const RenderedDrive a = RenderDrive("a", 1, 5, 3, true);
  WriteDataset(dir.path(), {{&a}});
  // Edit the manifest's checksum: the dataset must notice the mismatch and name the shard.
  std::ifstream in(dir / "manifest.json");
  nlohmann::json j = nlohmann::json::parse(in);
  in.close();
  j["shards"][0]["checksum"] = "crc32:00000000";
  std::ofstream(dir / "manifest.json") << j.dump();
  try {
    ShardDataset dataset(dir.path().string());
    FAIL() << "expected a checksum mismatch";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("shard_0.h5"), std::string::npos) << e.what();
  }
}

TEST_F(ShardDatasetTest, BatchesAreDeterministicResumableAndPrefetched) {
  TempDir dir("rdvo-dataset");
  const RenderedDrive a = RenderDrive("a", 1, 8, 3, true);   // 6 windows
  const RenderedDrive b = RenderDrive("b", 2, 6, 3, false);  // 4 windows
  WriteDataset(dir.path(), {{&a, &b}});
  const ShardDataset dataset(dir.path().string());
  ASSERT_EQ(dataset.size(), 10);
  DistributedSampler sampler(dataset.size(), 1, 2, 11, true);
  LoaderOptions options;
  options.batch_size = 2;
  options.augment.color_jitter = true;
  options.augment.flip_probability = 0.5;
  options.augment_seed = 3;
  const BatchLoader loader(dataset, sampler, options);
  EXPECT_EQ(loader.StepsPerEpoch(), 3);  // 5 per rank, batches of 2

  const Batch first = loader.Load({0, 0});
  EXPECT_EQ(first.images.sizes(), (at::IntArrayRef{2, 3, 3, 24, 64}));
  EXPECT_EQ(first.K.sizes(), (at::IntArrayRef{2, 3, 3}));
  EXPECT_EQ(first.T_world_cam.sizes(), (at::IntArrayRef{2, 3, 4, 4}));
  EXPECT_EQ(first.depth.sizes(), (at::IntArrayRef{2, 3, 1, 24, 64}));
  EXPECT_EQ(first.has_depth.sizes(), (at::IntArrayRef{2}));
  for (int64_t r = 0; r < 2; ++r) {
    const bool from_a = first.indices[static_cast<size_t>(r)] < 6;
    EXPECT_EQ(first.has_depth[r].item<bool>(), from_a);
    if (!from_a) {
      EXPECT_EQ(first.depth[r].abs().max().item<double>(), 0.0);
    }
  }
  EXPECT_EQ(first.indices, sampler.BatchIndices(0, 2));

  // Uninterrupted: 7 batches from (0, 0) through the prefetcher (crosses into epochs 1 and 2).
  std::vector<Batch> run;
  {
    Prefetcher prefetcher(loader, {0, 0}, 7);
    while (auto batch = prefetcher.Next()) run.push_back(std::move(*batch));
  }
  ASSERT_EQ(run.size(), 7u);
  EXPECT_EQ(run[3].position, (SamplerPosition{1, 0}));
  EXPECT_EQ(run[6].position, (SamplerPosition{2, 0}));
  EXPECT_TRUE(torch::equal(run[0].images, first.images));
  // Resumed at (1, 1) with a fresh loader: identical batches, augmentation included.
  const BatchLoader resumed_loader(dataset, DistributedSampler(dataset.size(), 1, 2, 11, true), options);
  Prefetcher resumed(resumed_loader, {1, 1}, 3);
  for (size_t k = 4; k < 7; ++k) {
    auto batch = resumed.Next();
    ASSERT_TRUE(batch.has_value());
    EXPECT_EQ(batch->indices, run[k].indices);
    EXPECT_TRUE(torch::equal(batch->images, run[k].images)) << k;
    EXPECT_TRUE(torch::equal(batch->K, run[k].K)) << k;
    EXPECT_TRUE(torch::equal(batch->T_world_cam, run[k].T_world_cam)) << k;
  }
  EXPECT_FALSE(resumed.Next().has_value());
  // Augmentation did something: the jittered images differ from the raw window.
  const WindowSample raw = dataset.Get(first.indices[0]);
  EXPECT_GT((first.images[0] - raw.images).abs().max().item<double>(), 0.01);
  // Each row is either untouched geometry or mirrored depth + poses (S T S), never half of it.
  int flipped = 0, kept = 0;
  for (const Batch& batch : run) {
    for (int64_t r = 0; r < 2; ++r) {
      const WindowSample w = dataset.Get(batch.indices[static_cast<size_t>(r)]);
      if (torch::equal(batch.T_world_cam[r], w.T_world_cam)) {
        ++kept;
        if (w.has_depth) {
          EXPECT_TRUE(torch::equal(batch.depth[r], w.depth));
        }
      } else {
        ++flipped;
        EXPECT_TRUE(torch::equal(batch.T_world_cam[r], FlipPoses(w.T_world_cam)));
        if (w.has_depth) {
          EXPECT_TRUE(torch::equal(batch.depth[r], w.depth.flip({-1})));
        }
      }
    }
  }
  EXPECT_GT(flipped, 0);
  EXPECT_GT(kept, 0);
}

// End to end: rdvo synth files -> RunPreprocess (folder reader, with depth) -> ShardDataset equals
// the PNGs, poses and calib, with the 0.3 m keyframe rule applied.
TEST_F(ShardDatasetTest, EqualsThePngsThroughPreprocessing) {
  TempDir dir("rdvo-dataset");
  preprocess::SynthOptions synth;
  synth.frames = 40;
  synth.height = 32;
  synth.width = 96;
  synth.stops = true;
  synth.stop_every_frames = 40;
  preprocess::SynthesiseScene(synth, (dir / "raw").string());
  const fs::path seq = dir / "raw/sequences/00";

  preprocess::PreprocessOptions options;
  options.folder.images = (seq / "image_2").string();
  options.folder.calib = (seq / "calib.txt").string();
  options.folder.poses = (dir / "raw/poses/00.txt").string();
  options.folder.depth = (seq / "depth").string();
  options.out_dir = (dir / "shards").string();
  options.seq_len = 5;
  options.height = 32;
  options.width = 96;
  options.progress = false;
  preprocess::RunPreprocess(options);

  // Independent keyframe rule on the written poses.
  std::vector<Eigen::Matrix4d> poses;
  {
    std::ifstream in(dir / "raw/poses/00.txt");
    std::string line;
    while (std::getline(in, line)) {
      std::istringstream ss(line);
      Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) ss >> T(r, c);
      poses.push_back(T);
    }
  }
  ASSERT_EQ(poses.size(), 40u);
  std::vector<int> kept = {0};
  for (int i = 1; i < 40; ++i)
    if ((poses[i].topRightCorner<3, 1>() - poses[kept.back()].topRightCorner<3, 1>()).norm() >= 0.3) kept.push_back(i);
  ASSERT_LT(kept.size(), 36u) << "the stop should drop frames";

  const ShardDataset dataset((dir / "shards").string());
  ASSERT_EQ(dataset.size(), static_cast<int64_t>(kept.size()) - 4);
  for (int64_t i : {int64_t{0}, dataset.size() / 2, dataset.size() - 1}) {
    const WindowSample s = dataset.Get(i);
    ASSERT_TRUE(s.has_depth);
    for (int64_t t = 0; t < 5; ++t) {
      const int src = kept[static_cast<size_t>(i + t)];
      char name[16];
      std::snprintf(name, sizeof(name), "%06d.png", src);
      cv::Mat bgr = cv::imread((seq / "image_2" / name).string(), cv::IMREAD_COLOR), rgb;
      cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
      EXPECT_TRUE(torch::equal(s.images[t], ImageTensor(rgb))) << "window " << i << " frame " << src;
      cv::Mat d16 = cv::imread((seq / "depth" / name).string(), cv::IMREAD_UNCHANGED), d;
      d16.convertTo(d, CV_32F, 1.0 / 256.0);
      EXPECT_TRUE(torch::allclose(s.depth[t], torch::from_blob(d.data, {1, 32, 96}, torch::kFloat32), 0, 1e-5))
          << "window " << i << " frame " << src;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c)
          EXPECT_NEAR(s.T_world_cam[t][r][c].item<double>(), poses[static_cast<size_t>(src)](r, c), 1e-9);
    }
    const preprocess::SynthScene scene(synth, 0);
    EXPECT_NEAR(s.K[0][0].item<double>(), scene.K()(0, 0), 1e-4);
    EXPECT_NEAR(s.K[0][2].item<double>(), scene.K()(0, 2), 1e-4);
    EXPECT_NEAR(s.K[1][2].item<double>(), scene.K()(1, 2), 1e-4);
  }
}

// The synthetic layout also reads as KITTI odometry (P0 = P2, so the camera-0 poses are image_2's).
TEST_F(ShardDatasetTest, SynthLayoutReadsAsKittiOdometry) {
  TempDir dir("rdvo-dataset");
  preprocess::SynthOptions synth;
  synth.frames = 12;
  synth.height = 32;
  synth.width = 96;
  synth.sequences = 2;
  synth.turns = true;
  preprocess::SynthesiseScene(synth, (dir / "raw").string());
  preprocess::PreprocessOptions options;
  options.kitti_odom = (dir / "raw").string();
  options.sequences = {"00", "01"};
  options.out_dir = (dir / "shards").string();
  options.seq_len = 5;
  options.height = 32;
  options.width = 96;
  options.progress = false;
  preprocess::RunPreprocess(options);
  const ShardDataset dataset((dir / "shards").string());
  ASSERT_EQ(dataset.size(), 2 * (12 - 4));  // 1 m per frame: every frame is a keyframe
  const WindowSample last = dataset.Get(dataset.size() - 1);  // sequence 01, frames 7..11
  const preprocess::SynthScene scene(synth, 1);
  for (int64_t t = 0; t < 5; ++t) {
    cv::Mat rgb;
    scene.Render(static_cast<int>(7 + t), &rgb, nullptr);
    EXPECT_TRUE(torch::equal(last.images[t], ImageTensor(rgb))) << t;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c)
        EXPECT_NEAR(last.T_world_cam[t][r][c].item<double>(), scene.T_world_cam()[static_cast<size_t>(7 + t)](r, c), 1e-9);
  }
  EXPECT_NEAR(last.K[0][0].item<double>(), scene.K()(0, 0), 1e-4);
  EXPECT_NEAR(last.K[0][2].item<double>(), scene.K()(0, 2), 1e-4);
}

}  // namespace
}  // namespace rdvo::pipeline
