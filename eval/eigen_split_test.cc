// Eigen-split evaluation: list parsing, window frames (drive start, frames missing on disk), LiDAR ground
// truth (velodyne .bin through the preprocessing projection, PackNet .npz), missing-file handling, and the
// window runner with a fake predictor whose error encodes how many frames it saw since its last reset.
#include "eval/eigen_split.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <torch/torch.h>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include <filesystem>
#include <fstream>

#include "model/checkpoint.h"
#include "preprocess/kitti_raw.h"
#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::ExpectError;
using rdvo::testing::TempDir;

const char* kDrive = "2011_09_26/2011_09_26_drive_0099_sync";

void WriteText(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

std::string Frame10(int64_t f) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%010lld", static_cast<long long>(f));
  return buf;
}

// A KITTI raw layout in `root`: the shared 2011_09_26 calibration, drive 0099 with 8x4 images of frames
// 0..24 except 15 (pixel value = frame index) and Velodyne scans at `gt_frames` whose points all lie at
// z = 10 m in camera 02 inside the Garg crop.
void MakeLayout(const fs::path& shared, const fs::path& root, const std::vector<int64_t>& gt_frames) {
  const fs::path date = root / "2011_09_26";
  fs::create_directories(date);
  for (const char* f : {"calib_cam_to_cam.txt", "calib_imu_to_velo.txt", "calib_velo_to_cam.txt"})
    fs::copy_file(shared / "kitti_raw_tiny" / "2011_09_26" / f, date / f);
  const fs::path drive = root / kDrive;
  fs::create_directories(drive / "image_02" / "data");
  for (int64_t f = 0; f < 25; ++f) {
    if (f == 15) continue;
    cv::Mat img(4, 8, CV_8UC3, cv::Scalar(f, f, f));
    ASSERT_TRUE(cv::imwrite((drive / "image_02" / "data" / (Frame10(f) + ".png")).string(), img));
  }
  const auto calib = preprocess::ReadKittiRawCalib(date.string(), 2);
  const Eigen::Matrix4d T_velo_cam = calib.T_cam_velo.inverse();
  fs::create_directories(drive / "velodyne_points" / "data");
  for (int64_t f : gt_frames) {
    std::vector<float> raw;
    for (int v = 200; v <= 360; v += 20)
      for (int u = 100; u <= 1100; u += 50) {
        const Eigen::Vector3d p_cam = 10.0 * (calib.K.inverse() * Eigen::Vector3d(u, v, 1));
        const Eigen::Vector3d p = (T_velo_cam * p_cam.homogeneous()).head<3>();
        raw.insert(raw.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), 0.5f});
      }
    std::ofstream out(drive / "velodyne_points" / "data" / (Frame10(f) + ".bin"), std::ios::binary);
    out.write(reinterpret_cast<const char*>(raw.data()), raw.size() * sizeof(float));
  }
}

// Depth = 10 m * (1 + 0.01 n), n = frames fed since the last Reset(); checks the frames come consecutively.
// Each instance keeps its own stream (the runner makes one for the finite windows and one for "all").
class FakePredictor : public DepthStreamPredictor {
 public:
  explicit FakePredictor(int64_t* resets) : resets_(resets) {}
  void Reset() override {
    seq_.clear();
    ++*resets_;
  }
  cv::Mat Step(const cv::Mat& rgb) override {
    const int id = rgb.at<cv::Vec3b>(0, 0)[0];
    if (!seq_.empty()) {
      EXPECT_EQ(id, seq_.back() + 1) << "frames must be fed consecutively";
    }
    seq_.push_back(id);
    return cv::Mat(4, 8, CV_32F, cv::Scalar(10.0 * (1.0 + 0.01 * static_cast<double>(seq_.size()))));
  }

 private:
  int64_t* resets_;
  std::vector<int> seq_;
};

TEST(EigenSplit, ReadsTheSharedEigenTestList) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  const auto lines = ReadEigenSplitFile((shared / "splits" / "eigen_test_files.txt").string());
  ASSERT_EQ(lines.size(), 697u);
  EXPECT_EQ(lines[0].drive, "2011_09_26/2011_09_26_drive_0002_sync");
  EXPECT_EQ(lines[0].frame, 69);
  EXPECT_EQ(lines[0].camera, 2);
  EXPECT_EQ(lines[0].line, 1);
  EXPECT_EQ(EigenImagePath("/r", lines[0], 69), "/r/2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png");
}

TEST(EigenSplit, ParsesUnpaddedFramesRightCameraAndRejectsBadLines) {
  TempDir tmp("eigen");
  WriteText(tmp / "a.txt", "2011_09_26/2011_09_26_drive_0001_sync 42 r\n\n2011_09_26/x 0000000007 l\r\n");
  const auto lines = ReadEigenSplitFile((tmp / "a.txt").string());
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0].frame, 42);
  EXPECT_EQ(lines[0].camera, 3);
  EXPECT_EQ(lines[1].frame, 7);
  EXPECT_EQ(lines[1].line, 3);
  const std::string bad = (tmp / "bad.txt").string();
  WriteText(bad, "2011_09_26/d 1 l\n2011_09_26/d 1 x\n");
  ExpectError([&] { ReadEigenSplitFile(bad); }, bad + ":2: side must be l");
  WriteText(bad, "2011_09_26/d -3 l\n");
  ExpectError([&] { ReadEigenSplitFile(bad); }, bad + ":1: frame must be a non-negative integer");
  WriteText(bad, "2011_09_26/d 3\n");
  ExpectError([&] { ReadEigenSplitFile(bad); }, bad + ":1: expected");
  WriteText(bad, "nodate 3 l\n");
  ExpectError([&] { ReadEigenSplitFile(bad); }, bad + ":1: drive must be");
  WriteText(bad, "\n\n");
  ExpectError([&] { ReadEigenSplitFile(bad); }, "holds no test frame");
  ExpectError([&] { ReadEigenSplitFile((tmp / "none.txt").string()); }, "none.txt: split file does not exist");
}

TEST(EigenSplit, WindowList) {
  EXPECT_EQ(ParseWindowList("1,3,5,10,20,all"), (std::vector<int>{1, 3, 5, 10, 20, 0}));
  EXPECT_EQ(ParseWindowList(" 10 "), (std::vector<int>{10}));
  EXPECT_EQ(WindowName(0), "all");
  ExpectError([] { ParseWindowList("0"); }, "not a positive window size");
  ExpectError([] { ParseWindowList("3,x"); }, "\"x\" is not a positive");
  ExpectError([] { ParseWindowList("3,3"); }, "given twice");
  ExpectError([] { ParseWindowList("3,,4"); }, "empty entry");
}

TEST(EigenSplit, WindowFramesStopAtDriveStartAndMissingFrames) {
  EigenSplitLine l;
  l.frame = 20;
  auto all_exist = [](int64_t) { return true; };
  auto gap = [](int64_t f) { return f != 15; };
  auto range = [](int64_t a, int64_t b) {
    std::vector<int64_t> v;
    for (int64_t f = a; f <= b; ++f) v.push_back(f);
    return v;
  };
  EXPECT_EQ(WindowFrames("", l, 1, all_exist), range(20, 20));
  EXPECT_EQ(WindowFrames("", l, 10, all_exist), range(11, 20));
  EXPECT_EQ(WindowFrames("", l, 0, all_exist), range(0, 20));
  EXPECT_EQ(WindowFrames("", l, 10, gap), range(16, 20));
  EXPECT_EQ(WindowFrames("", l, 0, gap), range(16, 20));
  EXPECT_EQ(WindowFrames("", l, 5, gap), range(16, 20));
  l.frame = 4;
  EXPECT_EQ(WindowFrames("", l, 10, all_exist), range(0, 4));
}

TEST(EigenSplit, GroundTruthFromVelodyneAndNpz) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  TempDir tmp("eigen");
  MakeLayout(shared, tmp.path(), {5});
  EigenSplitLine l;
  l.drive = kDrive;
  l.frame = 5;
  // A PackNet .npz beside the scan: the Velodyne scan wins.
  const fs::path npz_dir = tmp.path() / kDrive / "proj_depth" / "velodyne" / "image_02";
  fs::create_directories(npz_dir);
  fs::copy_file(shared / "kitti_raw_tiny" / "2011_09_26" / "2011_09_26_drive_0023_sync" / "proj_depth" / "velodyne" /
                    "image_02" / "0000000003.npz",
                npz_dir / "0000000005.npz");
  const auto gt = LoadEigenGroundTruth(tmp.path().string(), l, "list:1");
  EXPECT_EQ(gt.source, EigenGtSource::kVelodyne);
  ASSERT_EQ(gt.depth.cols, 1242);
  ASSERT_EQ(gt.depth.rows, 375);
  EXPECT_EQ(cv::countNonZero(gt.depth), 9 * 21);
  for (int v = 200; v <= 360; v += 20)
    for (int u = 100; u <= 1100; u += 50) EXPECT_NEAR(gt.depth.at<float>(v, u), 10.0, 1e-4) << u << "," << v;
  // Without the scan the .npz is read as it is.
  fs::remove(tmp.path() / kDrive / "velodyne_points" / "data" / "0000000005.bin");
  const auto gt2 = LoadEigenGroundTruth(tmp.path().string(), l, "list:1");
  EXPECT_EQ(gt2.source, EigenGtSource::kNpz);
  const cv::Mat ref = preprocess::ReadNpzArray((npz_dir / "0000000005.npz").string(), "velodyne_depth");
  EXPECT_EQ(cv::norm(gt2.depth, ref, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::countNonZero(gt2.depth), 10000);
  fs::remove(npz_dir / "0000000005.npz");
  ExpectError([&] { LoadEigenGroundTruth(tmp.path().string(), l, "list:1"); }, "list:1: no ground truth");
}

TEST(EigenSplit, SharedSampleGroundTruthIsThePackNetNpz) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  const std::string root = (shared / "kitti_raw_tiny").string();
  EigenSplitLine l;
  l.drive = "2011_09_26/2011_09_26_drive_0023_sync";
  l.frame = 6;
  l.camera = 3;
  const auto gt = LoadEigenGroundTruth(root, l, "x");
  EXPECT_EQ(gt.source, EigenGtSource::kNpz);
  EXPECT_NE(gt.path.find("image_03/0000000006.npz"), std::string::npos) << gt.path;
  EXPECT_EQ(gt.depth.size(), cv::Size(1242, 375));
}

class EigenRunner : public ::testing::Test {
 protected:
  void SetUp() override {
    shared_ = rdvo::testing::SharedData();
    RDVO_REQUIRE_PREREQUISITE(!shared_.empty(), "../shared/data (the calibration comes from it)");
    MakeLayout(shared_, tmp_.path(), {3, 5, 12, 20, 24});
    options_.kitti_raw = tmp_.path().string();
    options_.split_file = (tmp_ / "list.txt").string();
    factory_ = [this]() -> std::unique_ptr<DepthStreamPredictor> { return std::make_unique<FakePredictor>(&resets_); };
  }
  void WriteList(const std::vector<int64_t>& frames) {
    std::string s;
    for (int64_t f : frames) s += std::string(kDrive) + " " + Frame10(f) + " l\n";
    WriteText(options_.split_file, s);
  }
  fs::path shared_;
  TempDir tmp_{"eigen"};
  EigenEvalOptions options_;
  int64_t resets_ = 0;
  DepthPredictorFactory factory_;
};

TEST_F(EigenRunner, WindowsTruncationAndTheAllStream) {
  WriteList({5, 12, 20, 24, 12});
  options_.windows = {1, 10, 0};
  const EigenEvalResult r = EvaluateEigenSplit(options_, factory_);
  EXPECT_EQ(r.num_lines, 5);
  EXPECT_EQ(r.num_evaluated, 5);
  EXPECT_EQ(r.gt_velodyne, 5);
  ASSERT_EQ(r.windows.size(), 3u);
  // Frames seen per test frame (abs_rel = 0.01 * frames seen).
  const std::vector<std::vector<int>> seen = {{1, 1, 1, 1, 1}, {6, 10, 5, 9, 10}, {6, 13, 5, 9, 13}};
  const std::vector<int64_t> truncated = {0, 3, 2};
  for (size_t k = 0; k < 3; ++k) {
    const auto& w = r.windows[k];
    EXPECT_EQ(w.truncated, truncated[k]) << WindowName(w.window);
    ASSERT_EQ(w.summary.images.size(), 5u);
    double sum = 0;
    for (size_t i = 0; i < 5; ++i) {
      EXPECT_NEAR(w.summary.images[i].metrics.abs_rel, 0.01 * seen[k][i], 1e-5) << WindowName(w.window) << " " << i;
      EXPECT_EQ(w.summary.images[i].valid_pixels, 9 * 21);
      sum += seen[k][i];
    }
    EXPECT_NEAR(w.mean_frames, sum / 5, 1e-12);
    EXPECT_NEAR(w.summary.mean.abs_rel, 0.01 * sum / 5, 1e-5);
  }
  // The "all" stream continues 5 -> 12 (7 new frames), restarts at 16 for 20 (run after the missing 15),
  // continues to 24, and restarts from 0 for the repeated 12: 6 + 7 + 5 + 4 + 13 steps.
  EXPECT_EQ(r.frames_run, 5 + (6 + 10 + 5 + 9 + 10) + (6 + 7 + 5 + 4 + 13));
  EXPECT_EQ(resets_, 5 + 5 + 3);  // finite windows: one per window; all: at 5, 20 and the repeated 12
  const std::string text = FormatEigenReport(r, options_.depth);
  EXPECT_NE(text.find("window-size ablation"), std::string::npos) << text;
  const auto j = ToJson(r);
  EXPECT_EQ(j["windows"][1]["truncated"], 3);
  EXPECT_EQ(j["windows"][2]["window"], "all");
  EXPECT_NEAR(j["single_view"]["metrics"]["abs_rel"].get<double>(), 0.01, 1e-5);
}

TEST_F(EigenRunner, PaperTableByDefault) {
  WriteList({5, 12});
  const EigenEvalResult r = EvaluateEigenSplit(options_, factory_);
  const std::string text = FormatEigenReport(r, options_.depth);
  EXPECT_NE(text.find("single-view (window 1"), std::string::npos) << text;
  EXPECT_NE(text.find("multi-view (window 10"), std::string::npos) << text;
  EXPECT_NE(text.find("1 of 2 windows truncated"), std::string::npos) << text;
  EXPECT_NEAR(r.windows[1].summary.mean.abs_rel, 0.01 * (6 + 10) / 2.0, 1e-5);
}

TEST_F(EigenRunner, MissingFilesFailNamingTheLineUnlessSkipped) {
  WriteList({5, 15, 3, 7});  // 15: no image; 7: image but no ground truth; 3: fine
  ExpectError([&] { EvaluateEigenSplit(options_, factory_); },
              options_.split_file + ":2: test image " + options_.kitti_raw + "/" + kDrive +
                  "/image_02/data/0000000015.png does not exist");
  WriteList({5, 7});
  ExpectError([&] { EvaluateEigenSplit(options_, factory_); }, options_.split_file + ":2: no ground truth");
  WriteList({5, 15, 3, 7});
  options_.skip_missing = true;
  const EigenEvalResult r = EvaluateEigenSplit(options_, factory_);
  EXPECT_EQ(r.num_lines, 4);
  EXPECT_EQ(r.num_evaluated, 2);
  ASSERT_EQ(r.skipped.size(), 2u);
  EXPECT_NE(r.skipped[0].find(":2: test image"), std::string::npos) << r.skipped[0];
  EXPECT_NE(r.skipped[1].find(":4: no ground truth"), std::string::npos) << r.skipped[1];
  EXPECT_NE(FormatEigenReport(r, options_.depth).find("2 skipped (missing files)"), std::string::npos);
  WriteList({15});
  ExpectError([&] { EvaluateEigenSplit(options_, factory_); }, "no test frame could be evaluated (1 skipped");
  options_.kitti_raw = (tmp_ / "nope").string();
  ExpectError([&] { EvaluateEigenSplit(options_, factory_); }, "nope: KITTI raw root does not exist");
}

TEST_F(EigenRunner, GroundTruthWithoutValidPixelIsRejectedNamingTheLine) {
  WriteList({5});
  std::ofstream out(tmp_.path() / kDrive / "velodyne_points" / "data" / "0000000005.bin", std::ios::binary | std::ios::trunc);
  const float nan_point[4] = {NAN, 0.f, 0.f, 0.f};
  out.write(reinterpret_cast<const char*>(nan_point), sizeof(nan_point));
  out.close();
  // A NaN point projects nowhere; the frame then has no valid pixel, which the metrics reject by name.
  ExpectError([&] { EvaluateEigenSplit(options_, factory_); }, options_.split_file + ":1: " + std::string(kDrive));
}

// The real checkpoint runner on the 7 shared frames: window 10 and "all" both start at frame 0 there, so
// they must agree exactly (the resumed "all" stream equals fresh windows), and the carried state matters.
TEST(EigenSplitCheckpoint, TinyModelOnTheSharedSample) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  torch::set_num_threads(1);
  TempDir tmp("eigen");
  torch::manual_seed(5);
  const auto cfg = model::ModelConfig::Preset("tiny");
  model::SaveModel((tmp / "ckpt").string(), cfg, model::DepthNet(cfg), model::PoseNet(cfg));
  std::string list;
  for (int f = 0; f < 7; ++f) list += "2011_09_26/2011_09_26_drive_0023_sync " + Frame10(f) + " l\n";
  WriteText(tmp / "list.txt", list);
  EigenEvalOptions o;
  o.kitti_raw = (shared / "kitti_raw_tiny").string();
  o.split_file = (tmp / "list.txt").string();
  o.windows = {1, 10, 0};
  o.depth.median_scaling = true;
  const auto r = EvaluateEigenSplit(o, CheckpointPredictorFactory((tmp / "ckpt").string()));
  EXPECT_EQ(r.gt_npz, 7);
  EXPECT_EQ(r.windows[1].truncated, 7);
  EXPECT_EQ(r.windows[2].truncated, 0);
  EXPECT_EQ(r.frames_run, 7 + 28 + 7);
  for (size_t i = 0; i < 7; ++i) {
    const auto& w10 = r.windows[1].summary.images[i].metrics;
    const auto& all = r.windows[2].summary.images[i].metrics;
    EXPECT_EQ(w10.Values(), all.Values()) << i;
  }
  EXPECT_EQ(r.windows[0].summary.images[0].metrics.Values(), r.windows[1].summary.images[0].metrics.Values());
  EXPECT_NE(r.windows[0].summary.images[6].metrics.abs_rel, r.windows[1].summary.images[6].metrics.abs_rel);
  EXPECT_EQ(CheckpointTrainMode((tmp / "ckpt").string()), "");
}

}  // namespace
}  // namespace rdvo::eval
