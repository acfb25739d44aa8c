// `rdvo demo` reduced to seconds (2 short training sequences, 2 steps on 2 ranks, a 20-frame held-out
// sequence, all at 32x104): the report's numbers against independent computations from the files the
// demo left behind — the depth metrics recomputed here from pred/depth and the held-out ground truth,
// the shard's frame and window counts from the 0.3 m keyframe rule applied here to the pose files, the
// checkpoint's step and parameter counts, the trajectory's frame count.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "tests/test_util.h"

namespace rdvo::testing {
namespace {

namespace fs = std::filesystem;

std::string ReadText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Camera centres of a KITTI pose file (12 numbers a line: the 3x4 [R | t]).
std::vector<std::array<double, 3>> Centres(const fs::path& path) {
  std::vector<std::array<double, 3>> c;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    std::istringstream ss(line);
    double v[12];
    for (double& x : v) ss >> x;
    c.push_back({v[3], v[7], v[11]});
  }
  return c;
}

// The keyframe rule: the first frame, then every frame at least `baseline` from the last kept one.
int KeptFrames(const std::vector<std::array<double, 3>>& c, double baseline) {
  if (c.empty()) return 0;
  int kept = 1;
  std::array<double, 3> last = c[0];
  for (size_t i = 1; i < c.size(); ++i) {
    const double d = std::sqrt(std::pow(c[i][0] - last[0], 2) + std::pow(c[i][1] - last[1], 2) +
                               std::pow(c[i][2] - last[2], 2));
    if (d >= baseline) {
      ++kept;
      last = c[i];
    }
  }
  return kept;
}

struct Metrics {
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0, a2 = 0, a3 = 0;
  int64_t pixels = 0;
};

// Eigen-protocol metrics of same-size uint16 depth PNGs (value / 256 m), no crop, 1e-3 < gt < 80 m,
// prediction clamped to [1e-3, 80], per-image metrics averaged over images.
Metrics DepthMetrics(const fs::path& pred_dir, const fs::path& gt_dir, int* images) {
  Metrics mean;
  *images = 0;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(gt_dir)) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const auto& gt_path : files) {
    const cv::Mat gt = cv::imread(gt_path.string(), cv::IMREAD_UNCHANGED);
    const cv::Mat pred = cv::imread((pred_dir / gt_path.filename()).string(), cv::IMREAD_UNCHANGED);
    EXPECT_EQ(gt.type(), CV_16U) << gt_path;
    EXPECT_EQ(pred.size(), gt.size()) << gt_path;
    if (gt.type() != CV_16U || pred.size() != gt.size()) continue;
    double n = 0, abs_rel = 0, sq_rel = 0, sq = 0, sq_log = 0, a1 = 0, a2 = 0, a3 = 0;
    for (int r = 0; r < gt.rows; ++r)
      for (int c = 0; c < gt.cols; ++c) {
        const double g = gt.at<uint16_t>(r, c) / 256.0;
        if (!(g > 1e-3 && g < 80)) continue;
        const double p = std::clamp(pred.at<uint16_t>(r, c) / 256.0, 1e-3, 80.0);
        const double t = std::max(g / p, p / g);
        n += 1;
        abs_rel += std::abs(p - g) / g;
        sq_rel += (p - g) * (p - g) / g;
        sq += (p - g) * (p - g);
        sq_log += std::pow(std::log(p) - std::log(g), 2);
        a1 += t < 1.25;
        a2 += t < 1.25 * 1.25;
        a3 += t < 1.25 * 1.25 * 1.25;
      }
    mean.abs_rel += abs_rel / n;
    mean.sq_rel += sq_rel / n;
    mean.rmse += std::sqrt(sq / n);
    mean.rmse_log += std::sqrt(sq_log / n);
    mean.a1 += a1 / n;
    mean.a2 += a2 / n;
    mean.a3 += a3 / n;
    mean.pixels += static_cast<int64_t>(n);
    ++*images;
  }
  for (double* m : {&mean.abs_rel, &mean.sq_rel, &mean.rmse, &mean.rmse_log, &mean.a1, &mean.a2, &mean.a3})
    *m /= *images;
  return mean;
}

TEST(Demo, ReducedRunReportsWhatItsFilesSay) {
  RDVO_REQUIRE_PREREQUISITE(fs::exists(RdvoBin()), "the rdvo binary at " + RdvoBin());
  RDVO_REQUIRE_PREREQUISITE(RunCommand("command -v mpirun").exit_code == 0, "mpirun (openmpi-bin)");
  TempDir tmp("rdvo-demo");
  const fs::path out = tmp / "demo";
  const CommandResult r =
      RunCommand("(OMP_NUM_THREADS=1 " + RdvoBin() + " demo --out " + out.string() +
                 " --synth-sequences 2 --synth-frames 20 --test-frames 20 --train-steps 2 --ranks 2 --threads 2"
                 " --synth-height 32 --synth-width 104 > " + (tmp / "stdout.txt").string() + ")");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string report = ReadText(out / "report.md");
  ASSERT_FALSE(report.empty());
  EXPECT_EQ(ReadText(tmp / "stdout.txt"), report);  // printed as well as written
  EXPECT_NE(report.find("2 training sequences"), std::string::npos) << report;
  EXPECT_NE(report.find("2 MPI ranks, 2 steps"), std::string::npos) << report;

  // Depth: the report's table, and its target rows, against the metrics computed here.
  int images = 0;
  const Metrics m = DepthMetrics(out / "pred" / "depth", out / "heldout" / "sequences" / "00" / "depth", &images);
  EXPECT_EQ(images, 20);
  const size_t table = report.find("   abs_rel     sq_rel");
  ASSERT_NE(table, std::string::npos) << report;
  double v[7];
  ASSERT_EQ(std::sscanf(report.c_str() + report.find('\n', table) + 1, "%lf %lf %lf %lf %lf %lf %lf", &v[0], &v[1], &v[2],
                        &v[3], &v[4], &v[5], &v[6]),
            7)
      << report;
  const double expected[7] = {m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3};
  for (int k = 0; k < 7; ++k) EXPECT_NEAR(v[k], expected[k], 0.6e-4) << k << "\n" << report;
  EXPECT_NE(report.find("(20 images, " + std::to_string(m.pixels) + " valid pixels)"), std::string::npos) << report;
  char row[128];
  std::snprintf(row, sizeof(row), "| AbsRel | %.4g | <= 0.12 | %s |", m.abs_rel, m.abs_rel <= 0.12 ? "met" : "**missed**");
  EXPECT_NE(report.find(row), std::string::npos) << row << "\n" << report;
  std::snprintf(row, sizeof(row), "| δ < 1.25 | %.4g | >= 0.85 | %s |", m.a1, m.a1 >= 0.85 ? "met" : "**missed**");
  EXPECT_NE(report.find(row), std::string::npos) << row << "\n" << report;
  // 20 frames are far below the 100 m devkit segment: t_err cannot be measured, and the report says so.
  EXPECT_NE(report.find("| t_err (%, 7-DoF) | n/a | <= 20 | **not measured** |"), std::string::npos) << report;

  // Odometry: one pose per held-out frame, all of them matched.
  std::ifstream poses(out / "pred" / "poses_kitti.txt");
  int lines = 0;
  for (std::string line; std::getline(poses, line);) ++lines;
  EXPECT_EQ(lines, 20);
  const size_t odom = report.find(" 7dof ", report.find("\n00 "));
  ASSERT_NE(odom, std::string::npos) << report;
  double col[9];
  ASSERT_EQ(std::sscanf(report.c_str() + odom + 6, "%lf %lf %lf %lf %lf %lf %lf %lf", &col[0], &col[1], &col[2], &col[3],
                        &col[4], &col[5], &col[6], &col[7]),
            8)
      << report;
  EXPECT_EQ(col[6], 0);   // segments
  EXPECT_EQ(col[7], 20);  // matched frames

  // Shard: keyframes of each training sequence by the 0.3 m rule, 3-frame windows, drives with fewer than
  // 3 keyframes left out.
  int frames = 0, windows = 0, shards_drives = 0;
  for (const char* seq : {"00", "01"}) {
    const int kept = KeptFrames(Centres(out / "synth" / "poses" / (std::string(seq) + ".txt")), 0.3);
    if (kept < 3) continue;
    frames += kept;
    windows += kept - 2;
    ++shards_drives;
  }
  ASSERT_GT(shards_drives, 0);
  const std::string manifest_line = "frames, " + std::to_string(windows) + " windows, checksums: verified";
  EXPECT_NE(report.find(", " + std::to_string(frames) + " " + manifest_line), std::string::npos)
      << frames << " " << manifest_line << "\n" << report;

  // Checkpoint: the last of 2 steps on 2 ranks; the tiny nets' parameter counts from their layer shapes
  // (model/summary_test.cc).
  EXPECT_NE(report.find("checkpoint " + (out / "run" / "ckpt-00000002").string()), std::string::npos) << report;
  EXPECT_NE(report.find("parameters: depth 2605909  pose 2336118  total 4942027"), std::string::npos) << report;
  EXPECT_NE(report.find("global step 2  skipped steps 0\n"), std::string::npos) << report;
  EXPECT_NE(report.find("world size 2  global batch 2 (world 2 x batch 1 x accumulate 1)"), std::string::npos) << report;
  // Every stage is listed with its command.
  for (const char* stage : {"| synthesise scenes |", "| synthesise held-out scene |", "| preprocess |", "| inspect shard |",
                            "| train (2 ranks) |", "| inspect checkpoint |", "| infer |", "| evaluate depth |",
                            "| depth metrics (json) |", "| evaluate odometry |", "| odometry metrics (json) |"})
    EXPECT_NE(report.find(stage), std::string::npos) << stage;
}

}  // namespace
}  // namespace rdvo::testing
