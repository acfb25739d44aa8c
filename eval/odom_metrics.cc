#include "eval/odom_metrics.h"

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>

namespace rdvo::eval {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// A general 4x4 inverse, as the devkit (Matrix::inv) and kitti-odom-eval (np.linalg.inv) use: pose files
// carry ~1e-7 non-orthonormality, and the transpose-based SE(3) inverse would turn that into spurious
// rotation errors of ~1e-4 rad (acos is steep near 1), e.g. for a trajectory scored against itself.
Eigen::Matrix4d InvertSE3(const Eigen::Matrix4d& T) { return T.inverse(); }

}  // namespace

Alignment ParseAlignment(const std::string& name) {
  if (name == "none") return Alignment::kNone;
  if (name == "scale") return Alignment::kScale;
  if (name == "6dof") return Alignment::k6Dof;
  if (name == "7dof") return Alignment::k7Dof;
  throw std::invalid_argument("unknown alignment '" + name + "' (expected none|scale|6dof|7dof)");
}

std::string ToString(Alignment a) {
  switch (a) {
    case Alignment::kNone: return "none";
    case Alignment::kScale: return "scale";
    case Alignment::k6Dof: return "6dof";
    case Alignment::k7Dof: return "7dof";
  }
  return "?";
}

void OdomEvalOptions::Check() const {
  if (step < 1) throw std::invalid_argument("odometry evaluation: step must be >= 1");
  if (lengths.empty()) throw std::invalid_argument("odometry evaluation: no segment lengths");
  for (double l : lengths)
    if (!(l > 0) || !std::isfinite(l)) throw std::invalid_argument("odometry evaluation: segment lengths must be > 0");
}

std::vector<double> TrajectoryDistances(const std::vector<Eigen::Matrix4d>& poses) {
  std::vector<double> dist;
  if (poses.empty()) return dist;
  dist.push_back(0.0);
  for (size_t i = 1; i < poses.size(); ++i)
    dist.push_back(dist.back() + (poses[i].topRightCorner<3, 1>() - poses[i - 1].topRightCorner<3, 1>()).norm());
  return dist;
}

int64_t LastFrameFromSegmentLength(const std::vector<double>& dist, int64_t first, double length) {
  for (int64_t i = first; i < static_cast<int64_t>(dist.size()); ++i)
    if (dist[i] > dist[first] + length) return i;
  return -1;
}

double RotationErrorRad(const Eigen::Matrix4d& E) {
  const double d = 0.5 * (E(0, 0) + E(1, 1) + E(2, 2) - 1.0);
  return std::acos(std::max(std::min(d, 1.0), -1.0));
}

double TranslationError(const Eigen::Matrix4d& E) { return E.topRightCorner<3, 1>().norm(); }

std::vector<SegmentError> CalcSequenceErrors(const std::vector<Eigen::Matrix4d>& gt,
                                             const std::vector<Eigen::Matrix4d>& pred,
                                             const std::vector<bool>& has_pred, const OdomEvalOptions& options) {
  options.Check();
  if (gt.size() != pred.size() || gt.size() != has_pred.size())
    throw std::invalid_argument("CalcSequenceErrors: gt, pred and has_pred sizes differ");
  const std::vector<double> dist = TrajectoryDistances(gt);
  std::vector<SegmentError> errors;
  for (int64_t first = 0; first < static_cast<int64_t>(gt.size()); first += options.step) {
    for (double len : options.lengths) {
      const int64_t last = LastFrameFromSegmentLength(dist, first, len);
      if (last < 0 || !has_pred[first] || !has_pred[last]) continue;
      const Eigen::Matrix4d delta_gt = InvertSE3(gt[first]) * gt[last];
      const Eigen::Matrix4d delta_pred = InvertSE3(pred[first]) * pred[last];
      const Eigen::Matrix4d E = InvertSE3(delta_pred) * delta_gt;
      SegmentError e;
      e.first_frame = first;
      e.length = len;
      e.r_err = RotationErrorRad(E) / len;
      e.t_err = TranslationError(E) / len;
      e.speed = len / (0.1 * static_cast<double>(last - first + 1));
      errors.push_back(e);
    }
  }
  return errors;
}

OdomResult EvaluateOdometry(const geometry::PoseFile& gt, const geometry::PoseFile& pred,
                            const OdomEvalOptions& options, const std::string& label) {
  options.Check();
  const std::string where = label.empty() ? std::string("odometry") : label;
  if (gt.T_world_cam.empty()) throw std::invalid_argument(where + ": ground truth has no poses");
  if (pred.T_world_cam.empty()) throw std::invalid_argument(where + ": prediction has no poses");
  for (const auto* f : {&gt, &pred})
    for (size_t i = 0; i < f->T_world_cam.size(); ++i)
      if (!f->T_world_cam[i].allFinite())
        throw std::invalid_argument(where + ": " + (f == &gt ? "ground-truth" : "predicted") + " pose " +
                                    std::to_string(i) + " is not finite");
  const size_t n_gt = gt.T_world_cam.size();
  // pos[i]: prediction row for GT position i (or -1).
  std::vector<int64_t> pred_row(n_gt, -1);
  if (pred.format == geometry::PoseFormat::kKittiIndexed) {
    if (pred.frame_index.size() != pred.T_world_cam.size())
      throw std::invalid_argument(where + ": prediction frame indices do not match its poses");
    std::map<int64_t, size_t> gt_pos;
    for (size_t i = 0; i < n_gt; ++i)
      gt_pos[gt.frame_index.size() == n_gt ? gt.frame_index[i] : static_cast<int64_t>(i)] = i;
    for (size_t r = 0; r < pred.frame_index.size(); ++r) {
      const auto it = gt_pos.find(pred.frame_index[r]);
      if (it == gt_pos.end())
        throw std::invalid_argument(where + ": predicted frame " + std::to_string(pred.frame_index[r]) +
                                    " is not in the ground truth (" + std::to_string(n_gt) + " frames)");
      pred_row[it->second] = static_cast<int64_t>(r);
    }
  } else {
    if (pred.T_world_cam.size() != n_gt)
      throw std::invalid_argument(where + ": mismatched lengths: ground truth has " + std::to_string(n_gt) +
                                  " poses, prediction has " + std::to_string(pred.T_world_cam.size()) +
                                  " (use KITTI lines with a leading frame index to skip frames)");
    for (size_t i = 0; i < n_gt; ++i) pred_row[i] = static_cast<int64_t>(i);
  }
  std::vector<size_t> matched;
  for (size_t i = 0; i < n_gt; ++i)
    if (pred_row[i] >= 0) matched.push_back(i);
  const size_t min_frames = (options.align == Alignment::k6Dof || options.align == Alignment::k7Dof) ? 3 : 2;
  if (matched.size() < min_frames)
    throw std::invalid_argument(where + ": only " + std::to_string(matched.size()) +
                                " matched frames (need at least " + std::to_string(min_frames) + ")");

  // Re-express both relative to the first matched frame.
  const size_t f0 = matched.front();
  const Eigen::Matrix4d gt0_inv = InvertSE3(gt.T_world_cam[f0]);
  const Eigen::Matrix4d pred0_inv = InvertSE3(pred.T_world_cam[pred_row[f0]]);
  std::vector<Eigen::Matrix4d> G(n_gt), P(n_gt, Eigen::Matrix4d::Identity());
  std::vector<bool> has(n_gt, false);
  for (size_t i = 0; i < n_gt; ++i) {
    G[i] = gt0_inv * gt.T_world_cam[i];
    if (pred_row[i] >= 0) {
      P[i] = pred0_inv * pred.T_world_cam[pred_row[i]];
      has[i] = true;
    }
  }

  OdomResult res;
  res.label = label;
  res.align = options.align;
  res.num_gt_frames = static_cast<int64_t>(n_gt);
  res.num_matched_frames = static_cast<int64_t>(matched.size());
  std::vector<Eigen::Vector3d> xyz_gt, xyz_pred;
  for (size_t i : matched) {
    xyz_gt.push_back(G[i].topRightCorner<3, 1>());
    xyz_pred.push_back(P[i].topRightCorner<3, 1>());
  }
  if (options.align == Alignment::kScale) {
    res.alignment.scale = LeastSquaresScale(xyz_pred, xyz_gt);
  } else if (options.align == Alignment::k6Dof || options.align == Alignment::k7Dof) {
    res.alignment = UmeyamaAlignment(xyz_pred, xyz_gt, options.align == Alignment::k7Dof);
  }
  if (options.align != Alignment::kNone) {
    Eigen::Matrix4d A = Eigen::Matrix4d::Identity();
    A.topLeftCorner<3, 3>() = res.alignment.R;
    A.topRightCorner<3, 1>() = res.alignment.t;
    for (size_t i : matched) {
      P[i].topRightCorner<3, 1>() *= res.alignment.scale;
      P[i] = A * P[i];
    }
  }

  res.segments = CalcSequenceErrors(G, P, has, options);
  res.num_segments = static_cast<int64_t>(res.segments.size());
  if (!res.segments.empty()) {
    double t = 0, r = 0;
    for (const auto& e : res.segments) {
      t += e.t_err;
      r += e.r_err;
    }
    t /= res.segments.size();
    r /= res.segments.size();
    res.t_err_percent = t * 100.0;
    res.r_err_deg_per_m = r * kRadToDeg;
    res.r_err_deg_per_100m = r * kRadToDeg * 100.0;
  }
  for (double len : options.lengths) {
    LengthError le;
    le.length = len;
    double t = 0, r = 0;
    for (const auto& e : res.segments)
      if (e.length == len) {
        ++le.num_segments;
        t += e.t_err;
        r += e.r_err;
      }
    if (le.num_segments) {
      le.t_err_percent = 100.0 * t / le.num_segments;
      le.r_err_deg_per_100m = 100.0 * kRadToDeg * r / le.num_segments;
    }
    res.per_length.push_back(le);
  }

  double se = 0;
  for (size_t i : matched) {
    res.frame_index.push_back(gt.frame_index.size() == n_gt ? gt.frame_index[i] : static_cast<int64_t>(i));
    res.gt_xyz.push_back(G[i].topRightCorner<3, 1>());
    res.pred_xyz.push_back(P[i].topRightCorner<3, 1>());
    se += (res.gt_xyz.back() - res.pred_xyz.back()).squaredNorm();
  }
  res.ate_m = std::sqrt(se / matched.size());

  double rt = 0, rr = 0;
  for (size_t i = 0; i + 1 < n_gt; ++i) {
    if (!has[i] || !has[i + 1]) continue;
    const Eigen::Matrix4d E = InvertSE3(InvertSE3(G[i]) * G[i + 1]) * (InvertSE3(P[i]) * P[i + 1]);
    rt += TranslationError(E);
    rr += RotationErrorRad(E);
    ++res.num_rpe_pairs;
  }
  if (res.num_rpe_pairs) {
    res.rpe_trans_m = rt / res.num_rpe_pairs;
    res.rpe_rot_deg = rr / res.num_rpe_pairs * kRadToDeg;
  }
  return res;
}

std::string FormatOdomReport(const std::vector<OdomResult>& results) {
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof(buf), "%-10s %6s %8s %10s %10s %10s %8s %9s %9s %8s\n", "seq", "align", "t_err%",
                "r_deg/100m", "r_deg/m", "ATE_m", "RPE_m", "RPE_deg", "segments", "frames");
  out += buf;
  for (const auto& r : results) {
    std::snprintf(buf, sizeof(buf), "%-10s %6s %8.4f %10.4f %10.6f %10.4f %8.4f %9.4f %9lld %8lld\n",
                  r.label.empty() ? "-" : r.label.c_str(), ToString(r.align).c_str(), r.t_err_percent,
                  r.r_err_deg_per_100m, r.r_err_deg_per_m, r.ate_m, r.rpe_trans_m, r.rpe_rot_deg,
                  static_cast<long long>(r.num_segments), static_cast<long long>(r.num_matched_frames));
    out += buf;
  }
  for (const auto& r : results) {
    std::snprintf(buf, sizeof(buf), "\nper length (%s): %8s %10s %10s\n", r.label.empty() ? "-" : r.label.c_str(),
                  "t_err%", "r_deg/100m", "segments");
    out += buf;
    for (const auto& le : r.per_length) {
      std::snprintf(buf, sizeof(buf), "  %6.0f m %8.4f %10.4f %10lld\n", le.length, le.t_err_percent,
                    le.r_err_deg_per_100m, static_cast<long long>(le.num_segments));
      out += buf;
    }
    if (r.align != Alignment::kNone) {
      std::snprintf(buf, sizeof(buf), "  alignment scale %.6f\n", r.alignment.scale);
      out += buf;
    }
    if (r.num_segments == 0) out += "  (trajectory shorter than the shortest segment: no devkit segments)\n";
  }
  return out;
}

nlohmann::json ToJson(const OdomResult& r) {
  nlohmann::json j;
  j["seq"] = r.label;
  j["align"] = ToString(r.align);
  j["t_err_percent"] = r.t_err_percent;
  j["r_err_deg_per_100m"] = r.r_err_deg_per_100m;
  j["r_err_deg_per_m"] = r.r_err_deg_per_m;
  j["ate_m"] = r.ate_m;
  j["rpe_trans_m"] = r.rpe_trans_m;
  j["rpe_rot_deg"] = r.rpe_rot_deg;
  j["num_segments"] = r.num_segments;
  j["num_rpe_pairs"] = r.num_rpe_pairs;
  j["num_gt_frames"] = r.num_gt_frames;
  j["num_matched_frames"] = r.num_matched_frames;
  j["alignment"] = {{"scale", r.alignment.scale},
                    {"R", {r.alignment.R(0, 0), r.alignment.R(0, 1), r.alignment.R(0, 2), r.alignment.R(1, 0),
                           r.alignment.R(1, 1), r.alignment.R(1, 2), r.alignment.R(2, 0), r.alignment.R(2, 1),
                           r.alignment.R(2, 2)}},
                    {"t", {r.alignment.t.x(), r.alignment.t.y(), r.alignment.t.z()}}};
  j["per_length"] = nlohmann::json::array();
  for (const auto& le : r.per_length)
    j["per_length"].push_back({{"length", le.length},
                               {"num_segments", le.num_segments},
                               {"t_err_percent", le.t_err_percent},
                               {"r_err_deg_per_100m", le.r_err_deg_per_100m}});
  return j;
}

}  // namespace rdvo::eval
