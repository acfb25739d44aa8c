// KITTI odometry metrics exactly as the devkit's evaluate_odometry.cpp (and kitti-odom-eval) define them,
// plus ATE and RPE.
//
//  - Distances are accumulated along the GT path (all GT frames, in file order).
//  - Segments: a start frame every `step` (10) GT frames, lengths 100, 200, ..., 800 m; the last frame is
//    the first one whose distance exceeds dist[first] + length. A segment counts only when the prediction
//    has both end frames (KITTI-13 predictions may skip frames).
//  - E = inv(inv(P_first) P_last) * (inv(G_first) G_last); t_err = ||t(E)|| / length,
//    r_err = acos(clamp((tr R(E) - 1) / 2, -1, 1)) / length; both averaged over all segments.
//  - Before scoring, both trajectories are re-expressed relative to the first matched frame (as
//    kitti-odom-eval does), then aligned: none | scale (least-squares scale on positions) | 6dof (Umeyama
//    R, t) | 7dof (Umeyama s, R, t). Translations are scaled, then the rigid part is applied to whole poses.
//  - ATE = RMSE over matched frames of ||t_gt - t_pred|| after alignment. RPE over consecutive GT frames
//    i, i+1 both present: E = inv(G_i^-1 G_{i+1}) (P_i^-1 P_{i+1}); mean ||t(E)|| (m) and mean angle (deg).
#pragma once

#include <Eigen/Core>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "eval/align.h"
#include "geometry/pose_io.h"

namespace rdvo::eval {

enum class Alignment { kNone, kScale, k6Dof, k7Dof };
Alignment ParseAlignment(const std::string& name);  // "none" | "scale" | "6dof" | "7dof"
std::string ToString(Alignment a);

struct OdomEvalOptions {
  Alignment align = Alignment::kNone;
  std::vector<double> lengths = {100, 200, 300, 400, 500, 600, 700, 800};
  int step = 10;

  void Check() const;
};

struct SegmentError {
  int64_t first_frame = 0;  // GT frame index
  double length = 0;        // m
  double t_err = 0;         // translation error / length (m/m)
  double r_err = 0;         // rotation angle / length (rad/m)
  double speed = 0;         // length / (0.1 s * frames), as the devkit
};

struct LengthError {
  double length = 0;
  int64_t num_segments = 0;
  double t_err_percent = 0, r_err_deg_per_100m = 0;
};

struct OdomResult {
  std::string label;
  Alignment align = Alignment::kNone;
  Sim3Transform alignment;        // applied to the (re-based) prediction
  int64_t num_gt_frames = 0, num_matched_frames = 0;
  int64_t num_segments = 0;
  double t_err_percent = 0;       // mean t_err * 100
  double r_err_deg_per_100m = 0;  // mean r_err * 180/pi * 100
  double r_err_deg_per_m = 0;     // mean r_err * 180/pi
  std::vector<LengthError> per_length;
  double ate_m = 0;
  int64_t num_rpe_pairs = 0;
  double rpe_trans_m = 0, rpe_rot_deg = 0;
  std::vector<SegmentError> segments;
  // Aligned trajectories at the matched frames (for plots).
  std::vector<int64_t> frame_index;
  std::vector<Eigen::Vector3d> gt_xyz, pred_xyz;
};

// Devkit helpers (double precision).
std::vector<double> TrajectoryDistances(const std::vector<Eigen::Matrix4d>& T_world_cam);
// First i >= first with dist[i] > dist[first] + length, or -1.
int64_t LastFrameFromSegmentLength(const std::vector<double>& dist, int64_t first, double length);
double RotationErrorRad(const Eigen::Matrix4d& E);  // acos(clamp((tr(R) - 1) / 2))
double TranslationError(const Eigen::Matrix4d& E);  // ||t||

// gt: all GT frames; pred[i] is the prediction at GT position i, present where has_pred[i].
std::vector<SegmentError> CalcSequenceErrors(const std::vector<Eigen::Matrix4d>& gt,
                                             const std::vector<Eigen::Matrix4d>& pred,
                                             const std::vector<bool>& has_pred, const OdomEvalOptions& options);

// Matches pred to gt (by frame index when the prediction has one — KITTI-13 — otherwise by position, which
// needs equal lengths), aligns and scores. Throws std::invalid_argument with a clear message on mismatched
// lengths, prediction indices absent from the GT, fewer than 2 matched frames (3 for 6/7-dof).
OdomResult EvaluateOdometry(const geometry::PoseFile& gt, const geometry::PoseFile& pred,
                            const OdomEvalOptions& options, const std::string& label = "");

// Human-readable report of one or more sequences (per-length breakdown included).
std::string FormatOdomReport(const std::vector<OdomResult>& results);
nlohmann::json ToJson(const OdomResult& result);

}  // namespace rdvo::eval
