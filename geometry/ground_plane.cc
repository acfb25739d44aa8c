#include "geometry/ground_plane.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

namespace rdvo::geometry {

void GroundPlaneOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("GroundPlaneOptions: " + m); };
  if (!(region_top >= 0 && region_top < 1)) fail("region_top must be in [0, 1)");
  if (!(region_left >= 0 && region_left < region_right && region_right <= 1))
    fail("need 0 <= region_left < region_right <= 1");
  if (stride < 1) fail("stride must be >= 1");
  if (iterations < 1) fail("iterations must be >= 1");
  if (!(inlier_threshold > 0)) fail("inlier_threshold must be > 0");
  if (!(max_tilt_deg > 0 && max_tilt_deg < 90)) fail("max_tilt_deg must be in (0, 90)");
  if (!(min_inlier_ratio > 0 && min_inlier_ratio <= 1)) fail("min_inlier_ratio must be in (0, 1]");
  if (min_points < 3) fail("min_points must be >= 3");
}

namespace {

// Least-squares plane through points (the centroid and the covariance's smallest eigenvector), its
// normal oriented towards +y; returns false when degenerate.
bool FitPlane(const std::vector<Eigen::Vector3d>& pts, const std::vector<int>& idx, Eigen::Vector3d* normal,
              double* offset) {
  if (idx.size() < 3) return false;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (int i : idx) c += pts[static_cast<size_t>(i)];
  c /= static_cast<double>(idx.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int i : idx) {
    const Eigen::Vector3d d = pts[static_cast<size_t>(i)] - c;
    cov += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  if (es.info() != Eigen::Success) return false;
  Eigen::Vector3d n = es.eigenvectors().col(0);  // eigenvalues ascending
  if (n.y() < 0) n = -n;
  *normal = n;
  *offset = n.dot(c);  // plane: n . X = offset; the camera centre's distance is |offset|
  return std::isfinite(*offset);
}

}  // namespace

GroundPlaneFit FitGroundPlane(const Eigen::Ref<const Eigen::MatrixXf>& depth, const Eigen::Matrix3d& K,
                              const GroundPlaneOptions& options) {
  options.Check();
  GroundPlaneFit fit;
  const int64_t H = depth.rows(), W = depth.cols();
  if (H < 2 || W < 2) {
    fit.failure = "depth map smaller than 2x2";
    return fit;
  }
  const Eigen::Matrix3d K_inv = K.inverse();
  std::vector<Eigen::Vector3d> pts;
  const auto r0 = static_cast<int64_t>(std::floor(options.region_top * H));
  const auto c0 = static_cast<int64_t>(std::floor(options.region_left * W));
  const auto c1 = static_cast<int64_t>(std::ceil(options.region_right * W));
  for (int64_t v = r0; v < H; v += options.stride)
    for (int64_t u = c0; u < std::min(c1, W); u += options.stride) {
      const float z = depth(v, u);
      if (!(z > 0) || !std::isfinite(z)) continue;
      pts.push_back(static_cast<double>(z) * (K_inv * Eigen::Vector3d(static_cast<double>(u), static_cast<double>(v), 1.0)));
    }
  fit.points = static_cast<int64_t>(pts.size());
  if (fit.points < options.min_points) {
    fit.failure = "only " + std::to_string(fit.points) + " valid points in the ground region (need " +
                  std::to_string(options.min_points) + ")";
    return fit;
  }
  std::vector<double> z(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) z[i] = pts[i].z();
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  const double threshold = options.inlier_threshold * z[z.size() / 2];
  const double cos_tilt = std::cos(options.max_tilt_deg * 3.14159265358979323846 / 180.0);

  std::mt19937_64 rng(options.seed);
  const auto n = static_cast<uint64_t>(pts.size());
  std::vector<int> best;
  for (int it = 0; it < options.iterations; ++it) {
    const Eigen::Vector3d& a = pts[rng() % n];
    const Eigen::Vector3d& b = pts[rng() % n];
    const Eigen::Vector3d& c = pts[rng() % n];
    Eigen::Vector3d normal = (b - a).cross(c - a);
    const double len = normal.norm();
    if (!(len > 0)) continue;
    normal /= len;
    if (normal.y() < 0) normal = -normal;
    if (normal.y() < cos_tilt) continue;  // a wall or a steep slope, not the road
    const double offset = normal.dot(a);
    if (!(offset > 0)) continue;  // the plane must lie below the camera
    std::vector<int> inliers;
    for (size_t i = 0; i < pts.size(); ++i)
      if (std::abs(normal.dot(pts[i]) - offset) < threshold) inliers.push_back(static_cast<int>(i));
    if (inliers.size() > best.size()) best.swap(inliers);
  }
  if (best.empty()) {
    fit.failure = "no plane within " + std::to_string(options.max_tilt_deg) + " degrees of level below the camera";
    return fit;
  }
  // Least squares on the inliers, then once more on the refined plane's inliers.
  Eigen::Vector3d normal;
  double offset = 0;
  for (int round = 0; round < 2; ++round) {
    if (!FitPlane(pts, best, &normal, &offset)) {
      fit.failure = "degenerate inlier set";
      return fit;
    }
    std::vector<int> again;
    for (size_t i = 0; i < pts.size(); ++i)
      if (std::abs(normal.dot(pts[i]) - offset) < threshold) again.push_back(static_cast<int>(i));
    if (again.size() < 3) break;
    best.swap(again);
  }
  fit.inliers = static_cast<int64_t>(best.size());
  fit.normal = normal;
  fit.height = offset;
  if (static_cast<double>(fit.inliers) < options.min_inlier_ratio * static_cast<double>(fit.points)) {
    fit.failure = "the best plane holds " + std::to_string(fit.inliers) + " of " + std::to_string(fit.points) +
                  " points (below min_inlier_ratio)";
    return fit;
  }
  if (!(offset > 0) || normal.y() < cos_tilt) {
    fit.failure = "the refined plane is not a ground plane below the camera";
    return fit;
  }
  fit.ok = true;
  return fit;
}

MetricScale::MetricScale(double camera_height, int window) : camera_height_(camera_height), window_(window) {
  if (!(camera_height > 0) || !std::isfinite(camera_height))
    throw std::invalid_argument("camera height must be > 0 metres");
  if (window < 1) throw std::invalid_argument("metric scale window must be >= 1 frame");
}

double MetricScale::Update(const GroundPlaneFit& fit) {
  if (fit.ok && fit.height > 0) {
    recent_.push_back(camera_height_ / fit.height);
    if (static_cast<int>(recent_.size()) > window_) recent_.pop_front();
  }
  if (recent_.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::vector<double> v(recent_.begin(), recent_.end());
  std::sort(v.begin(), v.end());
  const size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

}  // namespace rdvo::geometry
