// Pose files: KITTI 12 / KITTI 13 / TUM read, auto-detection, round trips and clear errors.
#include "geometry/pose_io.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <fstream>

#include "tests/test_util.h"

namespace rdvo::geometry {
namespace {

using rdvo::testing::TempDir;
using rdvo::testing::ExpectError;

void WriteText(const std::filesystem::path& p, const std::string& s) {
  std::ofstream(p) << s;
}

std::vector<Eigen::Matrix4d> RandomPoses(int n, unsigned seed) {
  std::srand(seed);
  std::vector<Eigen::Matrix4d> poses;
  for (int i = 0; i < n; ++i) {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = Eigen::Quaterniond(Eigen::Vector4d::Random()).normalized().toRotationMatrix();
    T.topRightCorner<3, 1>() = 50.0 * Eigen::Vector3d::Random();
    poses.push_back(T);
  }
  return poses;
}


TEST(PoseIo, ReadsKittiGroundTruth) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile f = ReadPoseFile((data / "kitti_odom_poses" / "04.txt").string());
  EXPECT_EQ(f.format, PoseFormat::kKitti);
  ASSERT_EQ(f.size(), 271u);
  EXPECT_TRUE(f.timestamps.empty());
  EXPECT_EQ(f.frame_index.back(), 270);
  EXPECT_NEAR((f.T_world_cam[0] - Eigen::Matrix4d::Identity()).norm(), 0.0, 1e-6);
  // Line 2 of sequence 00 has tz = 8.586941e-01.
  const PoseFile f0 = ReadPoseFile((data / "kitti_odom_poses" / "00.txt").string());
  EXPECT_DOUBLE_EQ(f0.T_world_cam[1](2, 3), 8.586941e-01);
  EXPECT_DOUBLE_EQ(f0.T_world_cam[1](0, 1), 5.272628e-04);
}

TEST(PoseIo, KittiRoundTripIsExact) {
  TempDir tmp("pose_io");
  const auto poses = RandomPoses(20, 1);
  const std::string p = (tmp / "a.txt").string();
  WritePosesKitti(p, poses);
  const PoseFile f = ReadPoseFile(p);
  EXPECT_EQ(f.format, PoseFormat::kKitti);
  ASSERT_EQ(f.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) EXPECT_EQ((f.T_world_cam[i] - poses[i]).norm(), 0.0) << i;
  EXPECT_FALSE(std::filesystem::exists(p + ".tmp." + std::to_string(::getpid())));
}

TEST(PoseIo, KittiIndexedRoundTripKeepsSkippedIndices) {
  TempDir tmp("pose_io");
  const auto poses = RandomPoses(5, 2);
  const std::vector<int64_t> index = {0, 2, 3, 7, 100};
  const std::string p = (tmp / "b.txt").string();
  WritePosesKittiIndexed(p, poses, index);
  const PoseFile f = ReadPoseFile(p);
  EXPECT_EQ(f.format, PoseFormat::kKittiIndexed);
  EXPECT_EQ(f.frame_index, index);
  for (size_t i = 0; i < poses.size(); ++i) EXPECT_EQ((f.T_world_cam[i] - poses[i]).norm(), 0.0);
}

TEST(PoseIo, TumRoundTrip) {
  TempDir tmp("pose_io");
  const auto poses = RandomPoses(10, 3);
  std::vector<double> ts;
  for (int i = 0; i < 10; ++i) ts.push_back(1317384500.123456 + 0.1 * i);
  const std::string p = (tmp / "c.txt").string();
  WritePosesTum(p, poses, ts);
  const PoseFile f = ReadPoseFile(p);
  EXPECT_EQ(f.format, PoseFormat::kTum);
  ASSERT_EQ(f.size(), 10u);
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_LT((f.T_world_cam[i] - poses[i]).norm(), 1e-12) << i;
    EXPECT_DOUBLE_EQ(f.timestamps[i], ts[i]);
  }
}

TEST(PoseIo, TumKnownQuaternion) {
  TempDir tmp("pose_io");
  // 90 degrees about z: q = (0, 0, sin45, cos45).
  WriteText(tmp / "q.txt", "# comment\n0.5 1 2 3 0 0 0.70710678118654752 0.70710678118654752\n");
  const PoseFile f = ReadPoseFile((tmp / "q.txt").string());
  EXPECT_NEAR(f.T_world_cam[0](0, 1), -1.0, 1e-12);
  EXPECT_NEAR(f.T_world_cam[0](1, 0), 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(f.T_world_cam[0](2, 3), 3.0);
  EXPECT_DOUBLE_EQ(f.timestamps[0], 0.5);
}

TEST(PoseIo, ErrorsNameFileAndLine) {
  TempDir tmp("pose_io");
  const std::string id = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  WriteText(tmp / "11.txt", id + "1 0 0 0 0 1 0 0 0 0 1\n");
  ExpectError([&] { ReadPoseFile((tmp / "11.txt").string()); }, "11.txt:2: got 11 numbers; expected 12");
  WriteText(tmp / "14.txt", "1 1 0 0 0 0 1 0 0 0 0 1 0 5\n");
  ExpectError([&] { ReadPoseFile((tmp / "14.txt").string()); }, "14.txt:1: got 14 numbers");
  WriteText(tmp / "nan.txt", id + id + "1 0 0 nan 0 1 0 0 0 0 1 0\n");
  ExpectError([&] { ReadPoseFile((tmp / "nan.txt").string()); }, "nan.txt:3: non-finite");
  WriteText(tmp / "inf.txt", "1 0 0 inf 0 1 0 0 0 0 1 0\n");
  ExpectError([&] { ReadPoseFile((tmp / "inf.txt").string()); }, "inf.txt:1: non-finite");
  WriteText(tmp / "rot.txt", id + "1.01 0 0 0 0 1 0 0 0 0 1 0\n");
  ExpectError([&] { ReadPoseFile((tmp / "rot.txt").string()); }, "rot.txt:2: rotation is not orthonormal");
  WriteText(tmp / "refl.txt", "-1 0 0 0 0 1 0 0 0 0 1 0\n");
  ExpectError([&] { ReadPoseFile((tmp / "refl.txt").string()); }, "refl.txt:1: rotation has det(R) <= 0");
  WriteText(tmp / "word.txt", "1 0 0 x 0 1 0 0 0 0 1 0\n");
  ExpectError([&] { ReadPoseFile((tmp / "word.txt").string()); }, "word.txt:1: 'x' is not a number");
  WriteText(tmp / "empty.txt", "\n# nothing\n");
  ExpectError([&] { ReadPoseFile((tmp / "empty.txt").string()); }, "empty.txt: no poses");
  ExpectError([&] { ReadPoseFile((tmp / "missing.txt").string()); }, "missing.txt: cannot open");
  WriteText(tmp / "dec.txt", "5 " + id + "3 " + id);
  ExpectError([&] { ReadPoseFile((tmp / "dec.txt").string()); }, "dec.txt:2: frame index 3 does not increase");
  WriteText(tmp / "q.txt", "0 1 2 3 0 0 0 0.9\n");
  ExpectError([&] { ReadPoseFile((tmp / "q.txt").string()); }, "q.txt:1: quaternion norm");
  // Frame index too large for int64_t (fuzz/pose_fuzz finding: was undefined behaviour in the cast).
  WriteText(tmp / "huge.txt", "1e+80 " + id);
  ExpectError([&] { ReadPoseFile((tmp / "huge.txt").string()); }, "huge.txt:1: frame index");
  WriteText(tmp / "frac.txt", "2.5 " + id);
  ExpectError([&] { ReadPoseFile((tmp / "frac.txt").string()); }, "is not an integer in [0, 2^53]");
  WriteText(tmp / "max.txt", "9007199254740992 " + id);
  EXPECT_EQ(ReadPoseFile((tmp / "max.txt").string()).frame_index.at(0), int64_t{1} << 53);
  // Explicit format disagreeing with the content.
  ExpectError([&] { ReadPoseFile((tmp / "11.txt").string(), PoseFormat::kTum); }, "11.txt:1: got 12 numbers; expected 8");
}

TEST(PoseIo, SmallRotationNoiseIsAccepted) {
  TempDir tmp("pose_io");
  // ||R^T R - I||_F ~ 2e-4 < 1e-3 (KITTI's 7-digit printing gives ~1e-6).
  WriteText(tmp / "ok.txt", "1.0001 0 0 0 0 1 0 0 0 0 1 0\n");
  EXPECT_EQ(ReadPoseFile((tmp / "ok.txt").string()).size(), 1u);
}

TEST(PoseIo, WritersRejectBadInput) {
  TempDir tmp("pose_io");
  auto poses = RandomPoses(2, 4);
  ExpectError([&] { WritePosesTum((tmp / "t.txt").string(), poses, {0.0}); }, "2 poses but 1 timestamps");
  poses[1](0, 3) = std::nan("");
  ExpectError([&] { WritePosesKitti((tmp / "k.txt").string(), poses); }, "pose 1 has non-finite");
  ExpectError([&] { WritePosesKitti((tmp / "no_dir" / "k.txt").string(), RandomPoses(1, 5)); }, "does not exist");
}

TEST(PoseIo, ParseFormatNames) {
  EXPECT_EQ(ParsePoseFormat("kitti13"), PoseFormat::kKittiIndexed);
  EXPECT_EQ(ParsePoseFormat("tum"), PoseFormat::kTum);
  EXPECT_THROW(ParsePoseFormat("euroc"), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::geometry
