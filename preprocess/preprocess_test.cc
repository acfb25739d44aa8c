// End-to-end preprocessing of ../shared/data/kitti_odom_seq with the folder and odometry readers:
// the 0.3 m keyframe rule against an independent computation, the flow rule on a texture sliding by
// known pixel offsets, windows, stored pixels, K scaling,
// task splits, reruns and input errors.
#include "preprocess/preprocess.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "geometry/camera.h"
#include "preprocess/keyframes.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

// Independent, simple version of the rule: parse tx ty tz of each KITTI pose line.
std::vector<int> KeptByBaseline(const fs::path& poses, double min_baseline) {
  std::ifstream in(poses);
  std::string line;
  std::vector<std::array<double, 3>> c;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    double v[12];
    for (double& x : v) s >> x;
    c.push_back({v[3], v[7], v[11]});
  }
  std::vector<int> kept = {0};
  for (size_t j = 1; j < c.size(); ++j) {
    const auto& a = c[kept.back()];
    const double d = std::sqrt((c[j][0] - a[0]) * (c[j][0] - a[0]) + (c[j][1] - a[1]) * (c[j][1] - a[1]) +
                               (c[j][2] - a[2]) * (c[j][2] - a[2]));
    if (d >= min_baseline) kept.push_back(static_cast<int>(j));
  }
  return kept;
}

// "000042.png" for frame 42.
std::string FrameFile(int64_t index) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06d.png", static_cast<int>(index));
  return name;
}

// The reference pixels of a stored frame: OpenCV's colour decode, INTER_AREA to `size`, RGB order.
cv::Mat DecodedResizedRgb(const fs::path& png, cv::Size size) {
  cv::Mat small, rgb;
  cv::resize(cv::imread(png.string(), cv::IMREAD_COLOR), small, size, 0, 0, cv::INTER_AREA);
  cv::cvtColor(small, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

PreprocessOptions FolderOptions(const fs::path& seq, const fs::path& out) {
  PreprocessOptions o;
  o.folder.images = (seq / "image_l").string();
  o.folder.calib = (seq / "calib.txt").string();
  o.folder.poses = (seq / "poses.txt").string();
  o.out_dir = out.string();
  o.progress = false;
  return o;
}

class KittiOdomSeq : public ::testing::TestWithParam<std::string> {};

TEST_P(KittiOdomSeq, FolderReaderKeyframesWindowsPixelsAndK) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const fs::path seq = data / "kitti_odom_seq" / GetParam();
  testing::TempDir tmp("odomseq");
  const PreprocessResult r = RunPreprocess(FolderOptions(seq, tmp / "out"));
  ASSERT_EQ(r.manifest.shards.size(), 1u);
  ShardReader reader(r.manifest.shards[0].path);
  ASSERT_EQ(reader.drives().size(), 1u);
  const DriveMeta& m = reader.drives()[0];
  const std::vector<int> expect = KeptByBaseline(seq / "poses.txt", 0.3);
  std::vector<int> kept(m.source_index.begin(), m.source_index.end());
  EXPECT_EQ(kept, expect);
  EXPECT_GT(expect.size(), 12u);
  EXPECT_EQ(static_cast<int64_t>(m.windows.size()), m.num_frames() - 9);
  EXPECT_EQ(m.name, GetParam() + "/image_l");
  EXPECT_EQ(m.channels, 1);  // gray PNGs: stored as one channel (shard format 2)
  // Pixels: cv::imread (grayscale -> 3 equal channels) + INTER_AREA resize, RGB order.
  const cv::Mat first = cv::imread((seq / "image_l" / "000000.png").string(), cv::IMREAD_COLOR);
  for (int64_t f : {int64_t{0}, m.num_frames() / 2, m.num_frames() - 1}) {
    const std::string name = FrameFile(m.source_index[f]);
    EXPECT_EQ(cv::norm(reader.ReadImage(0, f), DecodedResizedRgb(seq / "image_l" / name, {416, 128}), cv::NORM_INF), 0)
        << f;
    EXPECT_EQ(m.source_files[f], "image_l/" + name);
  }
  // K: fx' = fx·sx, cx' = (cx + 0.5)·sx − 0.5 (pixel-centre rule) from the first calib line.
  std::ifstream in(seq / "calib.txt");
  double P[12];
  for (double& x : P) in >> x;
  const double sx = 416.0 / first.cols, sy = 128.0 / first.rows;
  EXPECT_NEAR(m.K(0, 0), P[0] * sx, 1e-9);
  EXPECT_NEAR(m.K(1, 1), P[5] * sy, 1e-9);
  EXPECT_NEAR(m.K(0, 2), (P[2] + 0.5) * sx - 0.5, 1e-9);
  EXPECT_NEAR(m.K(1, 2), (P[6] + 0.5) * sy - 0.5, 1e-9);
  EXPECT_EQ(m.K(2, 2), 1.0);
}

INSTANTIATE_TEST_SUITE_P(Sequences, KittiOdomSeq, ::testing::Values("KITTI_sequence_1", "KITTI_sequence_2"));

// Builds a KITTI odometry layout (sequences/NN/image_2, keyed calib.txt, poses/NN.txt) from the two
// kitti_odom_seq folders by symlinks.
fs::path MakeOdomLayout(const fs::path& data, const fs::path& root) {
  for (const auto& [nn, folder] : std::vector<std::pair<std::string, std::string>>{{"06", "KITTI_sequence_1"},
                                                                                     {"01", "KITTI_sequence_2"}}) {
    const fs::path src = data / "kitti_odom_seq" / folder;
    fs::create_directories(root / "sequences" / nn);
    fs::create_directories(root / "poses");
    fs::create_directory_symlink(src / "image_l", root / "sequences" / nn / "image_0");
    fs::create_symlink(src / "poses.txt", root / "poses" / (nn + ".txt"));
    std::ifstream in(src / "calib.txt");
    std::ofstream out(root / "sequences" / nn / "calib.txt");
    std::string line;
    int i = 0;
    while (std::getline(in, line))
      if (!line.empty()) out << "P" << i++ << ": " << line << "\n";
    // P2, P3 absent in the source: the odometry reader only needs the camera asked for (0 here).
  }
  return root;
}

TEST(Preprocess, TaskSplitIsByteIdenticalToOneJobAndRerunSkips) {
  RDVO_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp("split");
  const fs::path root = MakeOdomLayout(data, tmp / "odom");
  PreprocessOptions o;
  o.kitti_odom = root.string();
  o.odom_cameras = {0};
  o.height = 64;
  o.width = 208;
  o.seq_len = 5;
  o.shard_size_mb = 0.5;  // 51 x 64 x 208 x 3 = 2 MB per drive: one drive per shard
  o.progress = false;
  o.out_dir = (tmp / "one").string();
  const PreprocessResult one = RunPreprocess(o);
  ASSERT_EQ(one.manifest.shards.size(), 2u);
  EXPECT_EQ(one.manifest.shards[0].drives[0], "01/image_0");  // sorted sequence order
  // The same job as two tasks, then merged.
  o.out_dir = (tmp / "two").string();
  o.task_count = 2;
  o.jobs = 2;
  for (int t = 0; t < 2; ++t) {
    o.task_index = t;
    const PreprocessResult part = RunPreprocess(o);
    EXPECT_EQ(part.manifest.shards.size(), 1u);
    EXPECT_TRUE(fs::exists(tmp / "two" / TaskManifestName(t, 2)));
  }
  const Manifest merged = MergeTaskManifests((tmp / "two").string());
  ASSERT_EQ(merged.shards.size(), 2u);
  for (size_t s = 0; s < 2; ++s) {
    EXPECT_EQ(merged.shards[s].checksum, one.manifest.shards[s].checksum);
    EXPECT_EQ(merged.shards[s].windows, one.manifest.shards[s].windows);
    ShardReader a(one.manifest.shards[s].path), b(merged.shards[s].path);
    ASSERT_EQ(a.drives().size(), 1u);
    ASSERT_EQ(b.drives().size(), 1u);
    EXPECT_EQ(a.drives()[0].windows, b.drives()[0].windows);
    EXPECT_EQ(a.drives()[0].source_index, b.drives()[0].source_index);
    for (int64_t f = 0; f < a.drives()[0].num_frames(); ++f)
      ASSERT_EQ(cv::norm(a.ReadImage(0, f), b.ReadImage(0, f), cv::NORM_INF), 0);
    // Whole files are byte-identical (no HDF5 timestamps are stored).
    std::ifstream fa(one.manifest.shards[s].path, std::ios::binary), fb(merged.shards[s].path, std::ios::binary);
    const std::string ba((std::istreambuf_iterator<char>(fa)), {}), bb((std::istreambuf_iterator<char>(fb)), {});
    EXPECT_TRUE(ba == bb) << "shard " << s << " differs in bytes";
  }
  const Manifest read_back = ReadManifest((tmp / "two").string());
  EXPECT_EQ(read_back.total_windows(), one.manifest.total_windows());
  // Rerun: both shards complete -> skipped.
  o.out_dir = (tmp / "one").string();
  o.task_count = 1;
  o.task_index = 0;
  const PreprocessResult again = RunPreprocess(o);
  EXPECT_EQ(again.shards_skipped, 2);
  EXPECT_EQ(again.shards_written, 0);
  EXPECT_EQ(again.manifest.shards[1].checksum, one.manifest.shards[1].checksum);
}

// A smooth random texture seen through a 416 x 128 window that slides by a known number of pixels:
// frame i is the crop starting at column offsets[i], so the image motion between frames a and b is
// |offsets[b] - offsets[a]| pixels, at the output resolution (nothing is resized).
cv::Mat SlidingTexture(int max_offset) {
  cv::Mat noise(128, 416 + max_offset, CV_8UC3), smooth;
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 2.0);
  cv::normalize(smooth, smooth, 0, 255, cv::NORM_MINMAX);
  return smooth;
}

// The intrinsics rule of geometry/camera.h (u' = (u + 1/2) s - 1/2) is the one the image resize of
// preprocessing follows: a smooth blob drawn where a 3D point projects at 1242 x 375 has, after
// ResizeImage to 416 x 128, its centroid where the resized K projects the point. The rule without the
// half-pixel terms (u' = u s) would be off by (1 - s) / 2 = 0.33 px.
TEST(Preprocess, ResizedIntrinsicsFollowTheImageResize) {
  const geometry::PinholeIntrinsics intr{721.5, 721.5, 609.6, 172.9};
  const geometry::PinholeIntrinsics small = intr.Resized(1242, 375, 416, 128);
  for (const Eigen::Vector3d& X : {Eigen::Vector3d(-1.3, 0.4, 9.0), Eigen::Vector3d(4.1, -0.7, 23.0)}) {
    const double u = intr.fx * X.x() / X.z() + intr.cx, v = intr.fy * X.y() / X.z() + intr.cy;
    cv::Mat blob(375, 1242, CV_32FC3);
    for (int r = 0; r < blob.rows; ++r)
      for (int c = 0; c < blob.cols; ++c) {
        const float g = static_cast<float>(std::exp(-((c - u) * (c - u) + (r - v) * (r - v)) / (2 * 9.0 * 9.0)));
        blob.at<cv::Vec3f>(r, c) = cv::Vec3f(g, g, g);
      }
    const cv::Mat resized = ResizeImage(blob, 416, 128);
    ASSERT_EQ(resized.size(), cv::Size(416, 128));
    double mass = 0, mu = 0, mv = 0;
    for (int r = 0; r < resized.rows; ++r)
      for (int c = 0; c < resized.cols; ++c) {
        const double g = resized.at<cv::Vec3f>(r, c)[0];
        mass += g;
        mu += g * c;
        mv += g * r;
      }
    EXPECT_NEAR(mu / mass, small.fx * X.x() / X.z() + small.cx, 0.02);
    EXPECT_NEAR(mv / mass, small.fy * X.y() / X.z() + small.cy, 0.02);
  }
}

TEST(Preprocess, MedianSparseFlowOfAKnownShift) {
  const cv::Mat texture = SlidingTexture(8);
  cv::Mat a, b;
  cv::cvtColor(texture(cv::Rect(0, 0, 416, 128)), a, cv::COLOR_BGR2GRAY);
  cv::cvtColor(texture(cv::Rect(5, 0, 416, 128)), b, cv::COLOR_BGR2GRAY);
  EXPECT_NEAR(MedianSparseFlow(a, b), 5.0, 0.1);
  EXPECT_NEAR(MedianSparseFlow(a, a), 0.0, 1e-6);
}

TEST(Preprocess, RefusesBaselineWithoutPosesAndOffersFlowRule) {
  RDVO_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp("noposes");
  PreprocessOptions o = FolderOptions(data / "kitti_odom_seq" / "KITTI_sequence_1", tmp / "out");
  o.folder.poses.clear();
  o.min_baseline_explicit = true;
  try {
    RunPreprocess(o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("--min-baseline needs camera poses"), std::string::npos) << e.what();
  }
  // The flow rule on frames with known motion: cumulative offsets in pixels, threshold 5 px measured
  // from the last kept frame. Kept by hand: 0; 3 (7 px); 6 (15 - 7 = 8 px); 10 (25 - 15 = 10 px). The
  // nearest misses are 4 px (frames 2 and 5) and 3 px (frame 9), the nearest hit 7 px.
  const std::vector<int> offsets = {0, 2, 4, 7, 8, 9, 15, 16, 17, 18, 25, 26};
  const cv::Mat texture = SlidingTexture(offsets.back());
  const fs::path seq = tmp / "sliding";
  fs::create_directories(seq / "image_l");
  for (size_t i = 0; i < offsets.size(); ++i)
    ASSERT_TRUE(cv::imwrite((seq / "image_l" / FrameFile(static_cast<int64_t>(i))).string(),
                            texture(cv::Rect(offsets[i], 0, 416, 128))));
  std::ofstream(seq / "calib.txt") << "200 0 207.5 0 0 200 63.5 0 0 0 1 0\n";
  o = FolderOptions(seq, tmp / "out_flow");
  o.folder.poses.clear();
  o.min_flow_px = 5;
  o.seq_len = 3;
  const PreprocessResult r = RunPreprocess(o);
  ShardReader reader(r.manifest.shards[0].path);
  const DriveMeta& m = reader.drives()[0];
  EXPECT_FALSE(m.has_poses);
  EXPECT_EQ(std::vector<int64_t>(m.source_index.begin(), m.source_index.end()), (std::vector<int64_t>{0, 3, 6, 10}));
  EXPECT_EQ(m.windows.size(), 2u);
  EXPECT_TRUE(std::isnan(m.T_world_cam[0](0, 0)));
  // The stored frame is the source crop (RGB order), untouched by a resize.
  cv::Mat rgb;
  cv::cvtColor(texture(cv::Rect(offsets[6], 0, 416, 128)), rgb, cv::COLOR_BGR2RGB);
  EXPECT_EQ(cv::norm(reader.ReadImage(0, 2), rgb, cv::NORM_INF), 0);
}

TEST(Preprocess, BadInputsGiveOneClearError) {
  RDVO_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp("badin");
  const fs::path seq = data / "kitti_odom_seq" / "KITTI_sequence_1";
  // Pose file with 11 numbers on line 3 (via geometry/pose_io.h).
  {
    std::ifstream in(seq / "poses.txt");
    std::ofstream out(tmp / "poses.txt");
    std::string line;
    int i = 0;
    while (std::getline(in, line)) {
      if (++i == 3) line = line.substr(0, line.find_last_of(' '));
      out << line << "\n";
    }
  }
  PreprocessOptions o = FolderOptions(seq, tmp / "out");
  o.folder.poses = (tmp / "poses.txt").string();
  try {
    RunPreprocess(o);
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("poses.txt:3"), std::string::npos) << e.what();
  }
  // Image/pose count mismatch (image_r has 11 frames, poses.txt 51).
  o = FolderOptions(seq, tmp / "out");
  o.folder.images = (seq / "image_r").string();
  try {
    RunPreprocess(o);
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("51 poses"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(tmp / "out" / "manifest.json"));
}

TEST(Keyframes, BaselineRuleAndWindows) {
  std::vector<Eigen::Vector3d> c = {{0, 0, 0}, {0, 0, 0.2}, {0, 0, 0.31}, {0, 0, 0.5}, {0, 0, 0.61}, {0, 0, 0.61}};
  EXPECT_EQ(SelectKeyframesByBaseline(c, 0.3), (std::vector<int>{0, 2, 4}));
  const auto w = MakeWindows(7, 3, 2);
  ASSERT_EQ(w.size(), 3u);
  EXPECT_EQ(w[2], (std::vector<int32_t>{4, 5, 6}));
  EXPECT_TRUE(MakeWindows(2, 3, 1).empty());
}

// The decode-as-stored fast path (gray resized as one channel, colour converted after the resize)
// against the plain one: OpenCV's colour decode, BGR->RGB, then INTER_AREA. Pixel for pixel.
TEST(LoadFrameImageResized, EqualsDecodingInColourThenResizing) {
  testing::TempDir tmp("resized");
  auto noise = [&](int type) {
    cv::Mat m(61, 203, type);
    cv::randu(m, 0, 255);
    cv::GaussianBlur(m, m, cv::Size(5, 5), 0);
    return m;
  };
  cv::Mat gray = noise(CV_8UC1), bgr = noise(CV_8UC3), bgra = noise(CV_8UC4), deep;
  noise(CV_8UC3).convertTo(deep, CV_16UC3, 257.0);
  const std::vector<std::pair<std::string, cv::Mat>> files = {
      {"gray.png", gray}, {"bgr.png", bgr}, {"bgra.png", bgra}, {"deep16.png", deep}, {"bgr.jpg", bgr}, {"gray.jpg", gray}};
  for (const auto& [name, image] : files) {
    SCOPED_TRACE(name);
    const std::string path = (tmp / name).string();
    ASSERT_TRUE(cv::imwrite(path, image));
    DriveSource drive;
    drive.width = image.cols;
    drive.height = image.rows;
    SourceFrame frame;
    frame.image_path = path;
    cv::Mat reference;
    cv::cvtColor(cv::imread(path, cv::IMREAD_COLOR), reference, cv::COLOR_BGR2RGB);
    EXPECT_EQ(cv::norm(LoadFrameImage(drive, frame), reference, cv::NORM_INF), 0);
    for (const cv::Size out : {cv::Size(64, 20), cv::Size(image.cols, image.rows)}) {
      const cv::Mat fast = LoadFrameImageResized(drive, frame, out.width, out.height);
      ASSERT_EQ(fast.type(), CV_8UC3);
      ASSERT_EQ(fast.size(), out);
      EXPECT_EQ(cv::norm(fast, ResizeImage(reference, out.width, out.height), cv::NORM_INF), 0);
    }
  }
}

// The drive's size comes from the first PNG's IHDR chunk, not a decode: a first frame whose pixel data is
// damaged still lists with its size (and fails when decoded, naming it); a damaged IHDR is decoded instead,
// which names the frame.
TEST(ReadFolder, ProbesThePngSizeFromItsHeader) {
  testing::TempDir tmp("probe");
  fs::create_directories(tmp / "images");
  cv::Mat gray(61, 203, CV_8UC1);
  cv::randu(gray, 0, 255);
  const fs::path png = tmp / "images" / "000000.png";
  ASSERT_TRUE(cv::imwrite(png.string(), gray));
  std::ofstream(tmp / "calib.txt") << "100 100 101 30\n";
  FolderReaderOptions o;
  o.images = (tmp / "images").string();
  o.calib = (tmp / "calib.txt").string();
  {
    std::fstream io(png, std::ios::in | std::ios::out | std::ios::binary);
    io.seekp(static_cast<std::streamoff>(fs::file_size(png)) - 40);
    io << "damaged pixel data damaged pixel data!!";
  }
  const DriveSource d = ReadFolder(o);
  EXPECT_EQ(d.width, 203);
  EXPECT_EQ(d.height, 61);
  ASSERT_EQ(d.frames.size(), 1u);
  try {
    LoadFrameImage(d, d.frames[0]);
    ADD_FAILURE() << "a damaged PNG decoded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(png.string() + ": cannot decode image"), std::string::npos) << e.what();
  }
  {
    std::fstream io(png, std::ios::in | std::ios::out | std::ios::binary);
    io.seekp(17);  // inside IHDR's width: its CRC no longer matches
    io.put('\x7f');
  }
  try {
    ReadFolder(o);
    ADD_FAILURE() << "a PNG with a damaged IHDR was listed";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(png.string() + ": cannot decode image"), std::string::npos) << e.what();
  }
}

// A drive is stored as one channel only when its frames are gray: a colour frame after a gray first
// frame makes the whole drive RGB (the gray frames replicated), pixel for pixel the plain decode + resize.
TEST(ProcessDrive, GrayDriveWithAColourFrameIsStoredAsRgb) {
  testing::TempDir tmp("mixed");
  fs::create_directories(tmp / "images");
  std::vector<cv::Mat> written;
  for (int i = 0; i < 4; ++i) {
    cv::Mat m(60, 200, i == 2 ? CV_8UC3 : CV_8UC1);
    cv::randu(m, 0, 255);
    ASSERT_TRUE(cv::imwrite((tmp / "images" / FrameFile(i)).string(), m));
    written.push_back(m);
  }
  std::ofstream(tmp / "calib.txt") << "100 100 99.5 29.5\n";
  for (const bool colour : {false, true}) {
    SCOPED_TRACE(colour ? "one colour frame" : "all gray");
    if (!colour) fs::remove(tmp / "images" / "000002.png");
    else ASSERT_TRUE(cv::imwrite((tmp / "images" / "000002.png").string(), written[2]));
    PreprocessOptions o;
    o.folder.images = (tmp / "images").string();
    o.folder.calib = (tmp / "calib.txt").string();
    o.out_dir = (tmp / (colour ? "out_colour" : "out_gray")).string();
    o.progress = false;
    o.min_flow_px = 0;
    o.seq_len = 2;
    o.width = 64;
    o.height = 20;
    const PreprocessResult r = RunPreprocess(o);
    ShardReader reader(r.manifest.shards.at(0).path);
    const DriveMeta& m = reader.drives().at(0);
    EXPECT_EQ(m.channels, colour ? 3 : 1);
    for (int64_t f = 0; f < m.num_frames(); ++f)
      EXPECT_EQ(cv::norm(reader.ReadImage(0, f), DecodedResizedRgb(tmp / "images" / FrameFile(m.source_index[f]), {64, 20}),
                         cv::NORM_INF),
                0)
          << f;
  }
}

TEST(ParallelFor, RunsEveryIndexOnceAndRethrowsTheFirstError) {
  for (int threads : {1, 2, 5}) {
    std::vector<std::atomic<int>> hits(1000);
    ParallelFor(hits.size(), threads, [&](size_t i) { ++hits[i]; });
    for (const auto& h : hits) ASSERT_EQ(h.load(), 1) << threads << " threads";
    std::vector<std::atomic<int>> runs(1000);
    EXPECT_THROW(ParallelFor(runs.size(), threads,
                             [&](size_t i) {
                               ++runs[i];
                               if (i == 10) throw std::runtime_error("frame 10");
                             }),
                 std::runtime_error);
    int started = 0;
    for (const auto& r : runs) {
      ASSERT_LE(r.load(), 1);
      started += r.load();
    }
    // One thread stops right at the error; with more, the others finish what they hold (how far they got
    // before index 10 threw depends on the scheduler, so only the single-thread case is exact).
    if (threads == 1) EXPECT_EQ(started, 11);
  }
  ParallelFor(0, 4, [](size_t) { FAIL(); });
}

}  // namespace
}  // namespace rdvo::preprocess
