// Seed generator for shard_fuzz and manifest_fuzz: writes a small valid shard (two drives, one with
// depth) and its manifest.json into OUT_DIR, from the first KITTI frames of ../shared/data (shrunk to
// 24x8 so that the fuzzer's inputs stay small). Used by scripts/fuzz.sh at run time only: nothing
// derived from KITTI is stored in the repository.
//   make_seeds SHARED_DATA OUT_DIR
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "preprocess/manifest.h"
#include "preprocess/shard.h"

namespace fs = std::filesystem;
using namespace rdvo::preprocess;

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s SHARED_DATA OUT_DIR\n", argv[0]);
    return 2;
  }
  try {
    const fs::path data = argv[1], out = argv[2];
    fs::create_directories(out);
    const fs::path image_dir = data / "kitti_raw_tiny" / "2011_09_26" / "2011_09_26_drive_0023_sync" / "image_02" / "data";
    std::vector<cv::Mat> images, depths;
    for (int f = 0; f < 3; ++f) {
      char name[32];
      std::snprintf(name, sizeof(name), "%010d.png", f);
      const cv::Mat bgr = cv::imread((image_dir / name).string(), cv::IMREAD_COLOR);
      if (bgr.empty()) throw std::runtime_error((image_dir / name).string() + ": cannot decode image");
      cv::Mat small, rgb;
      cv::resize(bgr, small, cv::Size(24, 8), 0, 0, cv::INTER_AREA);
      cv::cvtColor(small, rgb, cv::COLOR_BGR2RGB);
      images.push_back(rgb);
      cv::Mat depth(8, 24, CV_32F, cv::Scalar(0));
      depth.at<float>(4, 3 + f) = 10.5f + f;
      depths.push_back(depth);
    }
    ShardWriterOptions wo;
    wo.compression_level = 1;
    wo.config = {{"source", "fuzz-seed"}, {"seq_len", 2}};
    ShardWriter writer((out / "shard_00000.h5").string(), wo);
    for (int d = 0; d < 2; ++d) {
      DriveMeta m;
      m.name = "seed/drive_" + std::to_string(d);
      m.height = 8;
      m.width = 24;
      m.K << 10, 0, 12, 0, 10, 4, 0, 0, 1;
      m.has_depth = d == 0;
      m.seq_len = 2;
      for (int f = 0; f < 3; ++f) {
        Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
        T(2, 3) = 0.5 * f;
        m.T_world_cam.push_back(T);
        m.source_index.push_back(f);
        m.source_files.push_back("seed/" + std::to_string(f) + ".png");
        m.timestamps.push_back(0.1 * f);
      }
      m.windows = {{0, 1}, {1, 2}};
      writer.AddDrive(m, images, m.has_depth ? depths : std::vector<cv::Mat>{});
    }
    const ShardSummary s = writer.Finish();
    Manifest manifest;
    manifest.shard_format_version = kShardFormatVersion;
    manifest.rdvo_version = "fuzz-seed";
    manifest.config = wo.config;
    ManifestShard ms = ManifestEntryFor(s);
    ms.path = fs::absolute(s.path).string();
    manifest.shards.push_back(ms);
    WriteManifest((fs::absolute(out) / "manifest.json").string(), manifest);
    std::printf("seeds: %s (%lld bytes), %s\n", s.path.c_str(), static_cast<long long>(s.bytes),
                (out / "manifest.json").c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make_seeds: error: %s\n", e.what());
    return 1;
  }
}
