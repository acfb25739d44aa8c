// KITTI odometry metrics on the real GT poses against perturbed copies whose errors are derived by hand,
// plus alignment, frame matching by index, ATE/RPE and error cases.
#include "eval/odom_metrics.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>

#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

using rdvo::testing::ExpectError;

using geometry::PoseFile;
using geometry::PoseFormat;


PoseFile Wrap(std::vector<Eigen::Matrix4d> poses, PoseFormat format = PoseFormat::kKitti) {
  PoseFile f;
  f.format = format;
  for (size_t i = 0; i < poses.size(); ++i) f.frame_index.push_back(static_cast<int64_t>(i));
  f.T_world_cam = std::move(poses);
  return f;
}

Eigen::Matrix4d RotY(double a) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return T;
}

// Straight line along z, 1 m per frame, 1001 frames.
std::vector<Eigen::Matrix4d> StraightLine(int n = 1001, double step = 1.0) {
  std::vector<Eigen::Matrix4d> poses;
  for (int i = 0; i < n; ++i) {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(2, 3) = step * i;
    poses.push_back(T);
  }
  return poses;
}

PoseFile LoadGt(const std::filesystem::path& data, const std::string& seq) {
  return geometry::ReadPoseFile((data / "kitti_odom_poses" / (seq + ".txt")).string());
}

// Independent enumeration of the devkit segments: (first, last) pairs, by walking the path.
struct Seg {
  size_t first, last;
  double len;
};
std::vector<Seg> Segments(const std::vector<Eigen::Matrix4d>& gt) {
  std::vector<Seg> out;
  for (size_t first = 0; first < gt.size(); first += 10)
    for (double len = 100; len <= 800; len += 100) {
      double d = 0;
      for (size_t i = first + 1; i < gt.size(); ++i) {
        d += (gt[i].block<3, 1>(0, 3) - gt[i - 1].block<3, 1>(0, 3)).norm();
        if (d > len) {
          out.push_back({first, i, len});
          break;
        }
      }
    }
  return out;
}

TEST(OdomMetrics, DevkitHelpers) {
  const std::vector<double> dist = TrajectoryDistances(StraightLine(5, 2.0));
  EXPECT_EQ(dist, (std::vector<double>{0, 2, 4, 6, 8}));
  EXPECT_EQ(LastFrameFromSegmentLength(dist, 1, 4.0), 4);  // needs dist > 6, strictly
  EXPECT_EQ(LastFrameFromSegmentLength(dist, 1, 3.0), 3);
  EXPECT_EQ(LastFrameFromSegmentLength(dist, 0, 8.0), -1);
  EXPECT_NEAR(RotationErrorRad(RotY(0.3)), 0.3, 1e-12);
}

TEST(OdomMetrics, StraightLineScaleIsExact) {
  const auto gt = StraightLine();
  auto pred = gt;
  for (auto& T : pred) T.block<3, 1>(0, 3) *= 1.05;
  const OdomResult r = EvaluateOdometry(Wrap(gt), Wrap(pred), {});
  // first frames 0, 10, ..., 990; length L ends at first + L + 1 (first frame with dist > L), which needs
  // first + L + 1 <= 1000; the error is 0.05 * (L + 1) m, so t_err = 5 % * (L + 1) / L.
  int64_t expected = 0;
  double t_err = 0;
  for (int L = 100; L <= 800; L += 100)
    for (int f = 0; f < 1001; f += 10)
      if (f + L + 1 <= 1000) {
        ++expected;
        t_err += 5.0 * (L + 1) / L;
      }
  EXPECT_EQ(r.num_segments, expected);
  EXPECT_NEAR(r.t_err_percent, t_err / expected, 1e-9);
  EXPECT_NEAR(r.t_err_percent, 5.0, 0.05);
  EXPECT_EQ(r.r_err_deg_per_100m, 0.0);
  EXPECT_NEAR(r.per_length[0].t_err_percent, 5.0 * 101 / 100, 1e-9);
  EXPECT_NEAR(r.per_length[7].t_err_percent, 5.0 * 801 / 800, 1e-9);
  EXPECT_NEAR(r.rpe_trans_m, 0.05, 1e-12);
}

TEST(OdomMetrics, StraightLineYawDriftIsExact) {
  // Pred = world rotation by k * (distance) about y: every segment's error is a rotation of k * path length;
  // on a straight line with 1 m steps, path length of a segment = len + 1 (first frame with dist > len).
  const double k = 1e-3;
  const auto gt = StraightLine();
  std::vector<Eigen::Matrix4d> pred;
  for (size_t i = 0; i < gt.size(); ++i) pred.push_back(RotY(k * static_cast<double>(i)) * gt[i]);
  const OdomResult r = EvaluateOdometry(Wrap(gt), Wrap(pred), {});
  double expected = 0;
  int n = 0;
  for (int L = 100; L <= 800; L += 100)
    for (int f = 0; f < 1001; f += 10)
      if (f + L + 1 <= 1000) {
        expected += k * (L + 1) / L;
        ++n;
      }
  EXPECT_NEAR(r.r_err_deg_per_m, expected / n * 180 / M_PI, 1e-9);
  EXPECT_NEAR(r.rpe_rot_deg, k * 180 / M_PI, 1e-9);
}

TEST(OdomMetrics, GroundTruthAgainstItselfIsZero) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile gt = LoadGt(data, "07");
  const OdomResult r = EvaluateOdometry(gt, gt, {}, "07");
  EXPECT_GT(r.num_segments, 300);
  // Rounding only: acos(1 - 1e-16) ~ 1.5e-8 rad.
  EXPECT_LT(r.t_err_percent, 1e-9);
  EXPECT_LT(r.r_err_deg_per_100m, 1e-5);
  EXPECT_EQ(r.ate_m, 0.0);
  EXPECT_LT(r.rpe_trans_m, 1e-12);
  EXPECT_LT(r.rpe_rot_deg, 1e-5);
}

TEST(OdomMetrics, ConstantScaleOnRealGroundTruth) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile gt = LoadGt(data, "07");
  const double s = 1.1;
  PoseFile pred = gt;
  for (auto& T : pred.T_world_cam) T.block<3, 1>(0, 3) *= s;
  const OdomResult r = EvaluateOdometry(gt, pred, {}, "07");
  // E = [I, (1 - s) R_first^T (t_last - t_first)]: t_err = |s - 1| * chord / len, r_err = 0.
  const auto segs = Segments(gt.T_world_cam);
  ASSERT_EQ(static_cast<int64_t>(segs.size()), r.num_segments);
  double expected = 0;
  for (const Seg& g : segs)
    expected += std::abs(s - 1) *
                (gt.T_world_cam[g.last].block<3, 1>(0, 3) - gt.T_world_cam[g.first].block<3, 1>(0, 3)).norm() / g.len;
  expected = expected / segs.size() * 100;
  EXPECT_NEAR(r.t_err_percent, expected, 1e-4 * expected);
  EXPECT_LT(r.t_err_percent, std::abs(s - 1) * 100);  // chord < path; = |s - 1| * 100 % on straight roads
  EXPECT_GT(r.t_err_percent, 0.5 * std::abs(s - 1) * 100);
  EXPECT_LT(r.r_err_deg_per_100m, 1e-4);
  // Scale alignment recovers s exactly.
  OdomEvalOptions o;
  o.align = Alignment::kScale;
  const OdomResult a = EvaluateOdometry(gt, pred, o, "07");
  EXPECT_NEAR(a.alignment.scale, 1 / s, 1e-9);
  EXPECT_LT(a.t_err_percent, 1e-6);
  EXPECT_LT(a.ate_m, 1e-6);
}

TEST(OdomMetrics, YawDriftOnRealGroundTruth) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile gt = LoadGt(data, "07");
  const double k = 2e-4;  // rad per metre of GT path
  PoseFile pred = gt;
  double d = 0;
  for (size_t i = 0; i < gt.size(); ++i) {
    if (i) d += (gt.T_world_cam[i].block<3, 1>(0, 3) - gt.T_world_cam[i - 1].block<3, 1>(0, 3)).norm();
    pred.T_world_cam[i] = RotY(k * d) * gt.T_world_cam[i];
  }
  const OdomResult r = EvaluateOdometry(gt, pred, {}, "07");
  // Error rotation = R_last^T Ry(-k * path) R_last: angle k * path, so r_err = k * path / len.
  const auto segs = Segments(gt.T_world_cam);
  double expected = 0;
  for (const Seg& g : segs) {
    double path = 0;
    for (size_t i = g.first + 1; i <= g.last; ++i)
      path += (gt.T_world_cam[i].block<3, 1>(0, 3) - gt.T_world_cam[i - 1].block<3, 1>(0, 3)).norm();
    expected += k * path / g.len;
  }
  expected = expected / segs.size() * 180 / M_PI;
  EXPECT_NEAR(r.r_err_deg_per_m, expected, 1e-4 * expected);
  EXPECT_NEAR(r.r_err_deg_per_m, k * 180 / M_PI, 0.02 * k * 180 / M_PI);
  EXPECT_GT(r.t_err_percent, 0.1);
}

TEST(OdomMetrics, Sim3TransformedGroundTruthWith7DofAlignment) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile gt = LoadGt(data, "05");
  Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(5, -3, 12);
  const double s = 0.37;
  PoseFile pred = gt;
  for (auto& T : pred.T_world_cam) {
    Eigen::Matrix4d P = Eigen::Matrix4d::Identity();
    P.topLeftCorner<3, 3>() = R * T.topLeftCorner<3, 3>();
    P.topRightCorner<3, 1>() = s * R * T.topRightCorner<3, 1>() + t;
    T = P;
  }
  OdomEvalOptions o;
  o.align = Alignment::k7Dof;
  const OdomResult r = EvaluateOdometry(gt, pred, o, "05");
  EXPECT_NEAR(r.alignment.scale, 1 / s, 1e-9);
  EXPECT_LT(r.t_err_percent, 1e-6);
  EXPECT_LT(r.r_err_deg_per_100m, 1e-4);
  EXPECT_LT(r.ate_m, 1e-6);
  // Without alignment the scale error remains (re-basing on frame 0 removes the rigid part only).
  const OdomResult n = EvaluateOdometry(gt, pred, {}, "05");
  EXPECT_GT(n.t_err_percent, 20.0);
  EXPECT_LT(n.r_err_deg_per_100m, 1e-4);
}

TEST(OdomMetrics, UmeyamaRecoversAKnownSim3) {
  std::vector<Eigen::Vector3d> src, dst;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(-1.2, Eigen::Vector3d(0, 1, 1).normalized()).toRotationMatrix();
  for (int i = 0; i < 20; ++i) {
    src.push_back(Eigen::Vector3d(std::sin(i), 0.1 * i * i, std::cos(3 * i)));
    dst.push_back(2.5 * R * src.back() + Eigen::Vector3d(1, 2, 3));
  }
  const Sim3Transform a = UmeyamaAlignment(src, dst, true);
  EXPECT_NEAR(a.scale, 2.5, 1e-12);
  EXPECT_LT((a.R - R).norm(), 1e-12);
  EXPECT_LT((a.t - Eigen::Vector3d(1, 2, 3)).norm(), 1e-11);
  const Sim3Transform b = UmeyamaAlignment(src, dst, false);
  EXPECT_EQ(b.scale, 1.0);
  EXPECT_NEAR(LeastSquaresScale({{1, 0, 0}, {0, 2, 0}}, {{3, 0, 0}, {0, 6, 0}}), 3.0, 1e-15);
}

TEST(OdomMetrics, KittiIndexedPredictionIsMatchedByIndex) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const PoseFile gt = LoadGt(data, "07");
  PoseFile pred;
  pred.format = PoseFormat::kKittiIndexed;
  for (size_t i = 0; i < gt.size(); ++i) {
    if (i % 3 == 1) continue;  // skip every third frame
    Eigen::Matrix4d T = gt.T_world_cam[i];
    T.block<3, 1>(0, 3) *= 1.1;
    pred.T_world_cam.push_back(T);
    pred.frame_index.push_back(static_cast<int64_t>(i));
  }
  const OdomResult r = EvaluateOdometry(gt, pred, {}, "07");
  EXPECT_EQ(r.num_matched_frames, static_cast<int64_t>(pred.size()));
  // Only segments whose both ends exist in the prediction count.
  int64_t expected_segments = 0;
  double t_err = 0;
  for (const Seg& g : Segments(gt.T_world_cam))
    if (g.first % 3 != 1 && g.last % 3 != 1) {
      ++expected_segments;
      t_err += 0.1 * (gt.T_world_cam[g.last].block<3, 1>(0, 3) - gt.T_world_cam[g.first].block<3, 1>(0, 3)).norm() /
               g.len;
    }
  EXPECT_EQ(r.num_segments, expected_segments);
  EXPECT_LT(r.r_err_deg_per_100m, 1e-4);
  EXPECT_NEAR(r.t_err_percent, 100 * t_err / expected_segments, 1e-6);
  // RPE only over consecutive pairs present in both: (i, i+1) with neither == 1 mod 3.
  int64_t pairs = 0;
  for (size_t i = 0; i + 1 < gt.size(); ++i) pairs += (i % 3 != 1 && (i + 1) % 3 != 1);
  EXPECT_EQ(r.num_rpe_pairs, pairs);
  pred.frame_index.back() = 100000;
  ExpectError([&] { EvaluateOdometry(gt, pred, {}, "07"); }, "predicted frame 100000 is not in the ground truth");
}

TEST(OdomMetrics, RejectsBadInput) {
  const auto gt = StraightLine(50);
  ExpectError([&] { EvaluateOdometry(Wrap(gt), Wrap(StraightLine(49)), {}, "s"); },
              "s: mismatched lengths: ground truth has 50 poses, prediction has 49");
  ExpectError([&] { EvaluateOdometry(Wrap(gt), Wrap({}), {}, "s"); }, "prediction has no poses");
  ExpectError([&] { EvaluateOdometry(Wrap({}), Wrap(gt), {}, "s"); }, "ground truth has no poses");
  auto nan = gt;
  nan[7](0, 3) = std::nan("");
  ExpectError([&] { EvaluateOdometry(Wrap(gt), Wrap(nan), {}, "s"); }, "predicted pose 7 is not finite");
  ExpectError([&] { ParseAlignment("sim3"); }, "unknown alignment 'sim3'");
  // A trajectory shorter than 100 m has no devkit segments but still ATE/RPE.
  const OdomResult r = EvaluateOdometry(Wrap(gt), Wrap(gt), {}, "s");
  EXPECT_EQ(r.num_segments, 0);
  EXPECT_EQ(r.num_rpe_pairs, 49);
}

}  // namespace
}  // namespace rdvo::eval
