// Bad input to `rdvo preprocess` (issue #8's list): each case exits non-zero with ONE line naming the
// file and the cause, and leaves nothing (no shard, temp file or manifest) in --out. Inputs are small
// synthetic folders written here; the KITTI raw cases start from ../shared/data/kitti_raw_tiny (text
// files copied into a temp dir and broken there, images linked). The table in docs/reliability.md maps
// every bad input to its test.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "preprocess/preprocess.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using testing::CommandResult;
using testing::RunCommand;
using testing::TempDir;

constexpr int kW = 48, kH = 16;

// Non-empty lines of a command's output.
std::vector<std::string> Lines(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  std::string line;
  while (std::getline(in, line))
    if (line.find_first_not_of(" \t\r") != std::string::npos) out.push_back(line);
  return out;
}

// Every regular file under `dir` (none when it does not exist).
std::vector<std::string> FilesUnder(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.push_back(e.path().string());
  return out;
}

cv::Mat NoiseImage(int w, int h, int channels, unsigned seed) {
  cv::Mat im(h, w, channels == 1 ? CV_8UC1 : CV_8UC3);
  std::mt19937 rng(seed);
  for (size_t i = 0; i < im.total() * im.elemSize(); ++i) im.data[i] = static_cast<uint8_t>(rng() & 0xff);
  return im;
}

std::string FrameName(int i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d.png", i);
  return buf;
}

// A plain folder input: images/<6 digits>.png, calib.txt (keyed P0), poses.txt (KITTI 12, 0.5 m
// apart along z, so the 0.3 m rule keeps every frame).
struct Folder {
  fs::path root, images, calib, poses;
};
Folder MakeFolder(const fs::path& root, int frames, int channels = 3) {
  Folder f{root, root / "images", root / "calib.txt", root / "poses.txt"};
  fs::create_directories(f.images);
  for (int i = 0; i < frames; ++i) cv::imwrite((f.images / FrameName(i)).string(), NoiseImage(kW, kH, channels, i + 1));
  std::ofstream(f.calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\n";
  std::ofstream poses(f.poses);
  for (int i = 0; i < frames; ++i) poses << "1 0 0 0 0 1 0 0 0 0 1 " << 0.5 * i << "\n";
  return f;
}

std::string FolderCommand(const Folder& f, const fs::path& out, const std::string& extra = "") {
  return testing::RdvoBin() + " preprocess --progress=false --height 16 --width 48 --seq-len 3 --images " +
         f.images.string() + " --calib " + f.calib.string() + " --poses " + f.poses.string() + " --out " +
         out.string() + " " + extra;
}

// The contract of every case: exit != 0, exactly one line from rdvo, which names `file` and contains
// `cause`, and no file at all under `out`. libpng itself prints "libpng error: ..." on stderr before
// OpenCV returns an empty image for a broken PNG (not suppressible through OpenCV); that line is
// libpng's, not a second rdvo message, and is the only other line tolerated.
void ExpectRefused(const CommandResult& r, const std::string& file, const std::string& cause, const fs::path& out) {
  EXPECT_NE(r.exit_code, 0) << r.output;
  std::vector<std::string> lines;
  for (const auto& line : Lines(r.output))
    if (line.rfind("libpng error: ", 0) != 0) lines.push_back(line);
  EXPECT_EQ(lines.size(), 1u) << r.output;
  EXPECT_NE(r.output.find(file), std::string::npos) << "message does not name " << file << ":\n" << r.output;
  EXPECT_NE(r.output.find(cause), std::string::npos) << "message lacks '" << cause << "':\n" << r.output;
  EXPECT_EQ(FilesUnder(out), std::vector<std::string>{}) << "left behind in " << out;
}

#define RDVO_REQUIRE_BIN() \
  RDVO_REQUIRE_PREREQUISITE(fs::exists(testing::RdvoBin()), "the rdvo binary at " + testing::RdvoBin())

TEST(BadInput, ValidFolderIsAcceptedAsReference) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-ok");
  const Folder f = MakeFolder(tmp / "in", 5);
  const auto r = RunCommand(FolderCommand(f, tmp / "out"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(tmp / "out" / "manifest.json"));
  EXPECT_EQ(ReadManifest((tmp / "out").string()).total_windows(), 3);  // 5 keyframes, seq-len 3
}

TEST(BadInput, TruncatedPngNamesTheFrame) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-trunc");
  const Folder f = MakeFolder(tmp / "in", 5);
  const fs::path png = f.images / FrameName(3);
  fs::resize_file(png, fs::file_size(png) / 2);
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), png.string(), "cannot decode image", tmp / "out");
}

TEST(BadInput, CorruptPngNamesTheFrame) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-corrupt");
  const Folder f = MakeFolder(tmp / "in", 5);
  // Frame 0 (probed for the size) and a later frame: garbage after the PNG signature.
  for (const int i : {0, 2}) {
    const fs::path png = f.images / FrameName(i);
    std::fstream io(png, std::ios::in | std::ios::out | std::ios::binary);
    io.seekp(16);
    io << "this is not a PNG chunk at all, just text";
  }
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), (f.images / FrameName(0)).string(),
                "cannot decode image", tmp / "out");
  cv::imwrite((f.images / FrameName(0)).string(), NoiseImage(kW, kH, 3, 1));
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), (f.images / FrameName(2)).string(),
                "cannot decode image", tmp / "out");
}

TEST(BadInput, ImageSizeDifferingWithinADrive) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-size");
  const Folder f = MakeFolder(tmp / "in", 5);
  cv::imwrite((f.images / FrameName(2)).string(), NoiseImage(kW + 2, kH, 3, 9));
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), (f.images / FrameName(2)).string(),
                "image is 50x16, the drive's other frames are 48x16", tmp / "out");
}

// Grayscale where RGB is expected is converted, not refused: OpenCV's IMREAD_COLOR replicates the
// grey value into 3 equal channels (documented in docs/shard_format.md). A drive may mix both.
TEST(BadInput, GrayscaleIsReplicatedToThreeEqualChannels) {
  TempDir tmp("bad-grey");
  const Folder f = MakeFolder(tmp / "in", 4, /*channels=*/1);
  const cv::Mat colour = NoiseImage(kW, kH, 3, 77);
  cv::imwrite((f.images / FrameName(3)).string(), colour);  // one colour frame among grey ones
  PreprocessOptions o;
  o.folder.images = f.images.string();
  o.folder.calib = f.calib.string();
  o.folder.poses = f.poses.string();
  o.out_dir = (tmp / "out").string();
  o.height = kH;
  o.width = kW;
  o.seq_len = 2;
  o.progress = false;
  const PreprocessResult r = RunPreprocess(o);
  ShardReader reader(r.manifest.shards.at(0).path);
  ASSERT_EQ(reader.drives().at(0).num_frames(), 4);
  for (int64_t i = 0; i < 3; ++i) {
    const cv::Mat grey = cv::imread((f.images / FrameName(static_cast<int>(i))).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(grey.channels(), 1);
    const cv::Mat rgb = reader.ReadImage(0, i);
    ASSERT_EQ(rgb.channels(), 3);
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x) {
        const cv::Vec3b p = rgb.at<cv::Vec3b>(y, x);
        const uint8_t g = grey.at<uint8_t>(y, x);
        ASSERT_TRUE(p[0] == g && p[1] == g && p[2] == g) << "frame " << i << " pixel " << x << "," << y;
      }
  }
  // The colour frame keeps its colours (BGR file -> RGB in the shard).
  const cv::Mat rgb = reader.ReadImage(0, 3);
  EXPECT_EQ(rgb.at<cv::Vec3b>(5, 7)[0], colour.at<cv::Vec3b>(5, 7)[2]);
  EXPECT_EQ(rgb.at<cv::Vec3b>(5, 7)[2], colour.at<cv::Vec3b>(5, 7)[0]);
}

TEST(BadInput, CalibWithWrongCountOrNoCamera) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-calib");
  const Folder f = MakeFolder(tmp / "in", 5);
  std::ofstream(f.calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1\n";  // 11 numbers
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.calib.string() + ":1:", "got 11", tmp / "out");
  std::ofstream(f.calib) << "# only a comment\nTr: 1 0 0 0 0 1 0 0 0 0 1 0\n";
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.calib.string(), "no camera matrix found", tmp / "out");
  std::ofstream(f.calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\n";
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out", "--calib-row 1")), f.calib.string(),
                "camera line 1 requested but the file has 1", tmp / "out");
}

// KITTI odometry layout (keyed calib.txt): sequences/00/{calib.txt,image_2}, poses/00.txt.
fs::path MakeOdom(const fs::path& root, const std::vector<int>& frames_per_seq) {
  for (size_t s = 0; s < frames_per_seq.size(); ++s) {
    const std::string nn = (s < 10 ? "0" : "") + std::to_string(s);
    const Folder f = MakeFolder(root / "src" / nn, frames_per_seq[s]);
    fs::create_directories(root / "sequences" / nn);
    fs::create_directories(root / "poses");
    fs::rename(f.images, root / "sequences" / nn / "image_2");
    fs::rename(f.poses, root / "poses" / (nn + ".txt"));
    std::ofstream(root / "sequences" / nn / "calib.txt")
        << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\nP1: 40 0 24 -20 0 40 8 0 0 0 1 0\n"
           "P2: 40 0 24 1 0 40 8 0 0 0 1 0\nP3: 40 0 24 -19 0 40 8 0 0 0 1 0\n";
  }
  return root;
}

std::string OdomCommand(const fs::path& root, const fs::path& out, const std::string& extra = "") {
  return testing::RdvoBin() + " preprocess --progress=false --height 16 --width 48 --seq-len 3 --kitti-odom " +
         root.string() + " --out " + out.string() + " " + extra;
}

TEST(BadInput, OdometryCalibMissingKeyOrWrongCount) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-odomcalib");
  const fs::path root = MakeOdom(tmp / "odom", {5});
  const fs::path calib = root / "sequences" / "00" / "calib.txt";
  ASSERT_EQ(RunCommand(OdomCommand(root, tmp / "ok")).exit_code, 0);
  std::ofstream(calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\nP1: 40 0 24 -20 0 40 8 0 0 0 1 0\n";
  ExpectRefused(RunCommand(OdomCommand(root, tmp / "out")), calib.string(), "missing key 'P2'", tmp / "out");
  std::ofstream(calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\nP2: 40 0 24 1 0 40 8 0 0 0 1 0 5\n";
  ExpectRefused(RunCommand(OdomCommand(root, tmp / "out")), calib.string() + ":2:",
                "key 'P2' has 13 numbers, expected 12", tmp / "out");
  std::ofstream(calib) << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\nP0: 40 0 24 0 0 40 8 0 0 0 1 0\n";
  ExpectRefused(RunCommand(OdomCommand(root, tmp / "out")), calib.string() + ":2:", "duplicate key 'P0'", tmp / "out");
}

TEST(BadInput, PoseLinesWithWrongCountNanOrBadRotation) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-poses");
  const Folder f = MakeFolder(tmp / "in", 5);
  auto write_line3 = [&](const std::string& line3) {
    std::ofstream poses(f.poses);
    for (int i = 0; i < 5; ++i)
      poses << (i == 2 ? line3 : "1 0 0 0 0 1 0 0 0 0 1 " + std::to_string(0.5 * i)) << "\n";
  };
  write_line3("1 0 0 0 0 1 0 0 0 0 1");  // 11 numbers
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string() + ":3:", "got 11 numbers", tmp / "out");
  write_line3("1 0 0 0 0 1 0 0 0 0 1 1.0 7");  // 13 on line 3 of a 12-number file
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string() + ":3:", "got 13 numbers; expected 12",
                tmp / "out");
  write_line3("1 0 0 0 0 1 0 0 0 0 1 1.0 7 8");  // 14
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string() + ":3:", "got 14 numbers", tmp / "out");
  write_line3("1 0 0 0 0 1 0 0 0 0 1 nan");
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string() + ":3:", "non-finite", tmp / "out");
  write_line3("1 0 0 0 0 2 0 0 0 0 1 1.0");  // R has a 2 on the diagonal
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string() + ":3:", "rotation is not orthonormal",
                tmp / "out");
}

// 13 numbers = leading frame index + 12 floats: valid, and the index must be the image's frame number.
TEST(BadInput, KittiThirteenWithFrameIndexIsValidAndMatchedToImages) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-k13");
  const Folder f = MakeFolder(tmp / "in", 5);
  auto write = [&](int first_index) {
    std::ofstream poses(f.poses);
    for (int i = 0; i < 5; ++i) poses << first_index + i << " 1 0 0 0 0 1 0 0 0 0 1 " << 0.5 * i << "\n";
  };
  write(0);
  const auto ok = RunCommand(FolderCommand(f, tmp / "ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_EQ(ReadManifest((tmp / "ok").string()).total_windows(), 3);
  write(10);  // same count, other frames: refused instead of pairing pose 10 with image 0
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string(), "pose 0 is for frame 10", tmp / "out");
}

TEST(BadInput, FewerOrMoreImagesThanPoses) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-count");
  const Folder f = MakeFolder(tmp / "in", 5);
  fs::remove(f.images / FrameName(4));
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string(), "5 poses but", tmp / "out");
  EXPECT_NE(RunCommand(FolderCommand(f, tmp / "out")).output.find("has 4 images"), std::string::npos);
  cv::imwrite((f.images / FrameName(4)).string(), NoiseImage(kW, kH, 3, 5));
  cv::imwrite((f.images / FrameName(5)).string(), NoiseImage(kW, kH, 3, 6));
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.poses.string(), "5 poses but", tmp / "out");
}

TEST(BadInput, EmptyInputFolder) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-empty");
  const Folder f = MakeFolder(tmp / "in", 0);
  ExpectRefused(RunCommand(FolderCommand(f, tmp / "out")), f.images.string(), "no image files", tmp / "out");
  fs::create_directories(tmp / "odom" / "sequences");
  ExpectRefused(RunCommand(OdomCommand(tmp / "odom", tmp / "out")), (tmp / "odom" / "sequences").string(),
                "no input drives found", tmp / "out");
  fs::create_directories(tmp / "odom" / "sequences" / "00" / "image_2");
  std::ofstream(tmp / "odom" / "sequences" / "00" / "calib.txt") << "P0: 40 0 24 0 0 40 8 0 0 0 1 0\n"
                                                                     "P2: 40 0 24 1 0 40 8 0 0 0 1 0\n";
  ExpectRefused(RunCommand(OdomCommand(tmp / "odom", tmp / "out")),
                (tmp / "odom" / "sequences" / "00" / "image_2").string(), "no image files", tmp / "out");
  fs::create_directories(tmp / "raw");
  ExpectRefused(RunCommand(testing::RdvoBin() + " preprocess --progress=false --kitti-raw " + (tmp / "raw").string() +
                           " --out " + (tmp / "out").string()),
                (tmp / "raw").string(), "no <date>/<date>_drive_XXXX_sync folders", tmp / "out");
}

// A drive with fewer keyframes than --seq-len is skipped with a warning and counted; the other drives
// are written, and a rerun reuses the shard (the skip is recorded in it).
TEST(BadInput, DriveWithTooFewKeyframesIsSkippedWarnedAndCounted) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-short");
  const fs::path root = MakeOdom(tmp / "odom", {6, 2});  // seq 01 has 2 frames < seq-len 3
  const std::string cmd = OdomCommand(root, tmp / "out");
  const auto r = RunCommand(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("warning: drive 01/image_2 has 2 keyframes (of 2 frames), fewer than --seq-len 3: skipped"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("1 drive(s) skipped"), std::string::npos) << r.output;
  const Manifest m = ReadManifest((tmp / "out").string());
  ASSERT_EQ(m.shards.size(), 1u);
  EXPECT_EQ(m.shards[0].drives, std::vector<std::string>{"00/image_2"});
  EXPECT_EQ(m.total_windows(), 4);
  EXPECT_EQ(ShardReader(m.shards[0].path).skipped_drives(), std::vector<std::string>{"01/image_2"});
  const auto again = RunCommand(cmd);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find("0 shards written, 1 reused"), std::string::npos) << again.output;
  EXPECT_NE(again.output.find("1 drive(s) skipped"), std::string::npos) << again.output;
  // Library level: the count and the names.
  PreprocessOptions o;
  o.kitti_odom = root.string();
  o.odom_cameras = {2};
  o.height = kH;
  o.width = kW;
  o.seq_len = 3;
  o.progress = false;
  o.out_dir = (tmp / "lib").string();
  const PreprocessResult lib = RunPreprocess(o);
  EXPECT_EQ(lib.drives_skipped, 1);
  EXPECT_EQ(lib.skipped_drives, std::vector<std::string>{"01/image_2"});
  EXPECT_EQ(lib.kept_frames, 6);
}

TEST(BadInput, FlagsOutOfRange) {
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-flags");
  const Folder f = MakeFolder(tmp / "in", 5);
  const fs::path out = tmp / "out";
  ExpectRefused(RunCommand(FolderCommand(f, out, "--min-baseline -0.5")), "--min-baseline", "must be a finite number >= 0",
                out);
  ExpectRefused(RunCommand(FolderCommand(f, out, "--seq-len 1")), "--seq-len", "must be >= 2 (got 1)", out);
  ExpectRefused(RunCommand(FolderCommand(f, out, "--seq-len 0")), "--seq-len", "must be >= 2 (got 0)", out);
  ExpectRefused(RunCommand(FolderCommand(f, out, "--jobs 0")), "--jobs", "must be >= 1 (got 0)", out);
  ExpectRefused(RunCommand(FolderCommand(f, out, "--compression 12")), "--compression", "0..9", out);
  ExpectRefused(RunCommand(FolderCommand(f, out, "--task-index 2 --task-count 2")), "--task-index", "got 2 of 2", out);
  // --threads (every LibTorch command): negative is refused with one line, not a glog abort.
  const auto threads = RunCommand(testing::RdvoBin() + " synth --threads -1 --frames 2 --out " + out.string());
  ExpectRefused(threads, "--threads", "must be >= 0", out);
  EXPECT_EQ(threads.exit_code, 1);
}

// ---- KITTI raw: OXTS and calibration -----------------------------------------------------------------

// A copy of kitti_raw_tiny's drive 0023 whose text files (calib, OXTS, timestamps) can be broken;
// images and depth are symlinks to the shared data.
fs::path MakeRaw(const fs::path& data, const fs::path& root) {
  const fs::path src_date = data / "kitti_raw_tiny" / "2011_09_26";
  const fs::path src = src_date / "2011_09_26_drive_0023_sync";
  const fs::path date = root / "2011_09_26", drive = date / "2011_09_26_drive_0023_sync";
  fs::create_directories(drive / "oxts");
  for (const char* c : {"calib_cam_to_cam.txt", "calib_imu_to_velo.txt", "calib_velo_to_cam.txt"})
    fs::copy_file(src_date / c, date / c);
  fs::copy(src / "oxts", drive / "oxts", fs::copy_options::recursive);
  fs::create_directory_symlink(src / "image_02", drive / "image_02");
  fs::create_directories(drive / "proj_depth");
  fs::create_directory_symlink(src / "proj_depth" / "velodyne", drive / "proj_depth" / "velodyne");
  return root;
}

std::string RawCommand(const fs::path& root, const fs::path& out) {
  return testing::RdvoBin() + " preprocess --progress=false --height 16 --width 48 --seq-len 3 --kitti-raw " +
         root.string() + " --out " + out.string();
}

TEST(BadInput, KittiRawOxtsMissingOrShort) {
  RDVO_REQUIRE_SHARED_DATA(data);
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-oxts");
  const fs::path root = MakeRaw(data, tmp / "raw");
  const fs::path oxts = root / "2011_09_26" / "2011_09_26_drive_0023_sync" / "oxts";
  // Reference: the intact copy preprocesses (drive 0023 moves > 0.3 m per frame: 7 keyframes).
  const auto ok = RunCommand(RawCommand(root, tmp / "ok"));
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  // A packet with only 20 of its 30 values.
  {
    std::ifstream in(oxts / "data" / "0000000004.txt");
    std::string line;
    std::getline(in, line);
    std::istringstream s(line);
    std::ostringstream cut;
    std::string v;
    for (int i = 0; i < 20 && s >> v; ++i) cut << v << " ";
    in.close();
    std::ofstream(oxts / "data" / "0000000004.txt") << cut.str() << "\n";
  }
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), (oxts / "data" / "0000000004.txt").string() + ":1:",
                "expected 30 OXTS values, got 20", tmp / "out");
  // An empty packet file.
  std::ofstream(oxts / "data" / "0000000004.txt").close();
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), (oxts / "data" / "0000000004.txt").string(),
                "empty OXTS file", tmp / "out");
  // A packet missing: fewer OXTS files than images.
  fs::remove(oxts / "data" / "0000000004.txt");
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), (oxts / "data").string(), "6 files but", tmp / "out");
  // timestamps.txt shorter than the frame numbers.
  fs::copy_file(data / "kitti_raw_tiny/2011_09_26/2011_09_26_drive_0023_sync/oxts/data/0000000004.txt",
                oxts / "data" / "0000000004.txt");
  {
    std::ofstream(oxts / "timestamps.txt") << "2011-09-26 13:17:59.293761040\n2011-09-26 13:17:59.397090912\n";
  }
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), (oxts / "timestamps.txt").string(),
                "2 lines, but frame 6 exists", tmp / "out");
  // No OXTS at all.
  fs::remove_all(oxts);
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), (oxts / "data").string(), "OXTS folder does not exist",
                tmp / "out");
}

TEST(BadInput, KittiRawCalibMissingKeyOrWrongCount) {
  RDVO_REQUIRE_SHARED_DATA(data);
  RDVO_REQUIRE_BIN();
  TempDir tmp("bad-rawcalib");
  const fs::path root = MakeRaw(data, tmp / "raw");
  const fs::path cam = root / "2011_09_26" / "calib_cam_to_cam.txt";
  std::string text;
  {
    std::ifstream in(cam);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto rewrite = [&](const std::string& key, const std::string& replacement) {
    std::istringstream in(text);
    std::ofstream out(cam);
    std::string line;
    while (std::getline(in, line)) {
      if (line.rfind(key + ":", 0) != 0)
        out << line << "\n";
      else if (!replacement.empty())
        out << replacement << "\n";  // an empty replacement drops the key
    }
  };
  rewrite("S_rect_02", "");
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), cam.string(), "missing key 'S_rect_02'", tmp / "out");
  rewrite("S_rect_02", "S_rect_02: 1.242000e+03");
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), cam.string(), "key 'S_rect_02' has 1 numbers, expected 2",
                tmp / "out");
  rewrite("P_rect_02", "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02");
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), cam.string(), "key 'P_rect_02' has 3 numbers, expected 12",
                tmp / "out");
  rewrite("S_rect_02", "S_rect_02: 1.000000e+03 3.750000e+02");  // disagrees with the 1242x375 images
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), "0000000000.png",
                "image is 1242x375 but the calibration says 1000x375", tmp / "out");
  rewrite("S_rect_02", "S_rect_02: 1.242000e+03 3.750000e+02");
  const fs::path velo = root / "2011_09_26" / "calib_velo_to_cam.txt";
  std::ofstream(velo) << "calib_time: 15-Mar-2012 11:37:16\nR: 1 0 0 0 1 0 0 0 1\n";  // no T
  ExpectRefused(RunCommand(RawCommand(root, tmp / "out")), velo.string(), "missing key 'T'", tmp / "out");
}

}  // namespace
}  // namespace rdvo::preprocess
