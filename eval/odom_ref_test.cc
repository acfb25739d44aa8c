// `rdvo eval-odom` against an independent NumPy re-implementation of kitti-odom-eval
// (eval/kitti_odom_eval_ref.py, run through /usr/bin/python3) on KITTI ground truth and perturbed copies:
// the identical trajectory, a constant scale, a yaw drift about the start, a noisy monocular-like VO chain
// at another scale, and a frame-indexed (KITTI-13) prediction that keeps every other frame; every alignment.
// t_err, r_err, per-length errors, ATE, RPE and the alignment scale must agree to 4 significant digits.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <random>

#include "geometry/pose_io.h"
#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

namespace fs = std::filesystem;
using rdvo::testing::CommandResult;
using rdvo::testing::RdvoBin;
using rdvo::testing::RunCommand;
using rdvo::testing::TempDir;

bool HaveNumpy() {
  return fs::exists("/usr/bin/python3") && RunCommand("/usr/bin/python3 -c 'import numpy'").exit_code == 0;
}

nlohmann::json RunJson(const std::string& cmd, const fs::path& out) { return rdvo::testing::RunJsonCommand(cmd, out); }

// 4 significant digits: |a - b| <= 5e-5 max(|a|, |b|); values below `floor` (round-off, e.g. acos near 1
// for identical trajectories) count as zero.
void ExpectAgree(double rdvo, double ref, const std::string& what, double floor = 1e-5) {
  if (std::abs(rdvo) < floor && std::abs(ref) < floor) return;
  EXPECT_LE(std::abs(rdvo - ref), 5e-5 * std::max(std::abs(rdvo), std::abs(ref))) << what << ": rdvo " << rdvo
                                                                                    << " vs reference " << ref;
}

std::vector<Eigen::Matrix4d> Scaled(const std::vector<Eigen::Matrix4d>& gt, double s) {
  auto out = gt;
  for (auto& T : out) T.topRightCorner<3, 1>() *= s;
  return out;
}

// Frame i rotated about the world y axis (KITTI's vertical) by i * rate: a heading drift.
std::vector<Eigen::Matrix4d> YawDrift(const std::vector<Eigen::Matrix4d>& gt, double rate) {
  auto out = gt;
  for (size_t i = 0; i < gt.size(); ++i) {
    Eigen::Matrix4d A = Eigen::Matrix4d::Identity();
    A.topLeftCorner<3, 3>() = Eigen::AngleAxisd(rate * i, Eigen::Vector3d::UnitY()).toRotationMatrix();
    out[i] = A * gt[i];
  }
  return out;
}

// Relative motions with 2% translation noise and 2 mrad rotation noise, chained, at scale 0.7.
std::vector<Eigen::Matrix4d> NoisyVo(const std::vector<Eigen::Matrix4d>& gt) {
  std::mt19937 rng(42);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Eigen::Matrix4d> out = {gt[0]};
  for (size_t i = 1; i < gt.size(); ++i) {
    Eigen::Matrix4d rel = gt[i - 1].inverse() * gt[i];
    // Re-orthonormalise (pose files carry ~1e-7 round-off) and perturb.
    Eigen::Matrix3d R = Eigen::Quaterniond(rel.topLeftCorner<3, 3>()).normalized().toRotationMatrix();
    const Eigen::Vector3d w(0.002 * n(rng), 0.002 * n(rng), 0.002 * n(rng));
    R = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() * R;
    rel.topLeftCorner<3, 3>() = R;
    rel.topRightCorner<3, 1>() *= 0.7 * (1.0 + 0.02 * n(rng));
    out.push_back(out.back() * rel);
  }
  return out;
}

void CompareOnSequence(const std::string& seq) {
  const fs::path shared = rdvo::testing::SharedData();
  const fs::path gt_path = shared / "kitti_odom_poses" / (seq + ".txt");
  const auto gt = geometry::ReadPoseFile(gt_path.string()).T_world_cam;
  TempDir tmp("odomref");
  struct Case {
    std::string name;
    std::vector<std::string> aligns;
  };
  std::vector<Case> cases = {{"same", {"none", "7dof"}},
                             {"scale105", {"none", "scale", "6dof", "7dof"}},
                             {"yaw", {"none", "scale", "6dof", "7dof"}},
                             {"noisy", {"none", "scale", "6dof", "7dof"}},
                             {"every2nd", {"none", "scale", "7dof"}}};
  geometry::WritePosesKitti((tmp / "same.txt").string(), gt);
  geometry::WritePosesKitti((tmp / "scale105.txt").string(), Scaled(gt, 1.05));
  geometry::WritePosesKitti((tmp / "yaw.txt").string(), YawDrift(gt, 2e-5));
  const auto noisy = NoisyVo(gt);
  geometry::WritePosesKitti((tmp / "noisy.txt").string(), noisy);
  std::vector<Eigen::Matrix4d> half;
  std::vector<int64_t> idx;
  for (size_t i = 0; i < noisy.size(); i += 2) {
    half.push_back(noisy[i]);
    idx.push_back(static_cast<int64_t>(i));
  }
  geometry::WritePosesKittiIndexed((tmp / "every2nd.txt").string(), half, idx);

  for (const auto& c : cases) {
    for (const auto& align : c.aligns) {
      const std::string what = seq + "/" + c.name + "/" + align;
      const std::string pred = (tmp / (c.name + ".txt")).string();
      const nlohmann::json mine = RunJson(RdvoBin() + " eval-odom --json --align " + align + " --gt '" +
                                              gt_path.string() + "' --pred '" + pred + "'",
                                          tmp / "rdvo.json");
      const nlohmann::json ref = RunJson("/usr/bin/python3 '" + (rdvo::testing::SourceDir() / "eval").string() +
                                             "/kitti_odom_eval_ref.py' --align " + align + " --gt '" +
                                             gt_path.string() + "' --pred '" + pred + "'",
                                         tmp / "ref.json");
      ASSERT_TRUE(mine.contains("sequences") && mine["sequences"].size() == 1) << what << mine.dump();
      const auto& m = mine["sequences"][0];
      ASSERT_TRUE(ref.contains("t_err_percent")) << what << ref.dump();
      EXPECT_EQ(m["num_segments"], ref["num_segments"]) << what;
      EXPECT_EQ(m["num_matched_frames"], ref["num_matched_frames"]) << what;
      EXPECT_EQ(m["num_rpe_pairs"], ref["num_rpe_pairs"]) << what;
      EXPECT_GT(ref["num_segments"].get<int>(), 10) << what;
      for (const char* key : {"t_err_percent", "r_err_deg_per_100m", "ate_m", "rpe_trans_m", "rpe_rot_deg"})
        ExpectAgree(m[key].get<double>(), ref[key].get<double>(), what + " " + key);
      ExpectAgree(m["alignment"]["scale"].get<double>(), ref["scale"].get<double>(), what + " scale");
      ASSERT_EQ(m["per_length"].size(), ref["per_length"].size()) << what;
      for (size_t k = 0; k < ref["per_length"].size(); ++k) {
        const auto &a = m["per_length"][k], &b = ref["per_length"][k];
        EXPECT_EQ(a["num_segments"], b["num_segments"]) << what << " length " << b["length"];
        ExpectAgree(a["t_err_percent"].get<double>(), b["t_err_percent"].get<double>(),
                    what + " t_err at " + b["length"].dump());
        ExpectAgree(a["r_err_deg_per_100m"].get<double>(), b["r_err_deg_per_100m"].get<double>(),
                    what + " r_err at " + b["length"].dump());
      }
      // Sanity of the perturbations themselves (so that the comparison is not between two zeros).
      const double t_ref = ref["t_err_percent"].get<double>(), r_ref = ref["r_err_deg_per_100m"].get<double>();
      // 5% of the chord; the chord is at most the GT path, which overshoots the length by < 1 frame's motion.
      if (c.name == "scale105" && align == "none") {
        EXPECT_GT(t_ref, 3.0) << what;
        EXPECT_LT(t_ref, 5.1) << what;
      }
      if (c.name == "scale105" && (align == "scale" || align == "7dof")) {
        EXPECT_LT(t_ref, 1e-6) << what;
      }
      if (c.name == "noisy" && align != "none") {
        EXPECT_GT(t_ref, 0.1) << what;
      }
      if (c.name == "yaw") {
        EXPECT_GT(r_ref, 0.01) << what;
      }
    }
  }
}

TEST(KittiOdomEvalReference, Sequence04) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  RDVO_REQUIRE_PREREQUISITE(HaveNumpy(), "/usr/bin/python3 with numpy (the kitti-odom-eval cross-check)");
  CompareOnSequence("04");
}

TEST(KittiOdomEvalReference, Sequence10) {
  RDVO_REQUIRE_SHARED_DATA(shared);
  RDVO_REQUIRE_PREREQUISITE(HaveNumpy(), "/usr/bin/python3 with numpy (the kitti-odom-eval cross-check)");
  CompareOnSequence("10");
}

}  // namespace
}  // namespace rdvo::eval
