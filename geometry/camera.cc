#include "geometry/camera.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include "geometry/small_matmul.h"

namespace rdvo::geometry {
namespace {

void CheckFloating(const torch::Tensor& x, const char* what) {
  TORCH_CHECK(x.defined(), what, ": undefined tensor");
  TORCH_CHECK(x.scalar_type() == torch::kFloat32 || x.scalar_type() == torch::kFloat64, what,
              ": expected float32 or float64, got ", x.scalar_type());
}

void CheckK(const torch::Tensor& K, const char* what) {
  CheckFloating(K, what);
  TORCH_CHECK(K.dim() >= 2 && K.size(-1) == 3 && K.size(-2) == 3, what, ": expected K of shape [..., 3, 3], got ",
              K.sizes());
}

void CheckMap(const torch::Tensor& x, int64_t channels, const char* what) {
  CheckFloating(x, what);
  TORCH_CHECK(x.dim() == 4 && x.size(1) == channels, what, ": expected shape [B, ", channels, ", H, W], got ",
              x.sizes());
}

// [3, 3] matrix M applied on the left of K [..., 3, 3].
torch::Tensor LeftMultiply(const torch::Tensor& K, double m00, double m02, double m11, double m12) {
  torch::Tensor M = torch::eye(3, K.options());
  M[0][0] = m00;
  M[0][2] = m02;
  M[1][1] = m11;
  M[1][2] = m12;
  return torch::matmul(M, K);
}

}  // namespace

void PinholeIntrinsics::Check() const {
  if (!(std::isfinite(fx) && std::isfinite(fy) && fx > 0 && fy > 0) || !std::isfinite(cx) || !std::isfinite(cy)) {
    std::ostringstream msg;
    msg << "PinholeIntrinsics: fx, fy must be finite and > 0 and cx, cy finite; got fx=" << fx << " fy=" << fy
        << " cx=" << cx << " cy=" << cy;
    throw std::invalid_argument(msg.str());
  }
}

Eigen::Matrix3d PinholeIntrinsics::K() const {
  Eigen::Matrix3d K;
  K << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return K;
}

PinholeIntrinsics PinholeIntrinsics::FromK(const Eigen::Matrix3d& K) {
  const double scale = std::max(std::abs(K(0, 0)), std::abs(K(1, 1)));
  const double tol = 1e-9 * std::max(1.0, scale);
  if (std::abs(K(1, 0)) > tol || std::abs(K(2, 0)) > tol || std::abs(K(2, 1)) > tol || std::abs(K(2, 2) - 1.0) > 1e-9 ||
      std::abs(K(0, 1)) > tol) {
    std::ostringstream msg;
    msg << "PinholeIntrinsics::FromK: not a zero-skew pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]:\n" << K;
    throw std::invalid_argument(msg.str());
  }
  PinholeIntrinsics intr{K(0, 0), K(1, 1), K(0, 2), K(1, 2)};
  intr.Check();
  return intr;
}

PinholeIntrinsics PinholeIntrinsics::Resized(int width, int height, int new_width, int new_height) const {
  if (width <= 0 || height <= 0 || new_width <= 0 || new_height <= 0) {
    std::ostringstream msg;
    msg << "PinholeIntrinsics::Resized: sizes must be positive, got " << width << "x" << height << " -> " << new_width
        << "x" << new_height;
    throw std::invalid_argument(msg.str());
  }
  const double sx = static_cast<double>(new_width) / width;
  const double sy = static_cast<double>(new_height) / height;
  return {fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5};
}

PinholeIntrinsics PinholeIntrinsics::Cropped(double x0, double y0) const {
  return {fx, fy, cx - x0, cy - y0};
}

torch::Tensor MakeK(const PinholeIntrinsics& intr, const torch::TensorOptions& options) {
  intr.Check();
  const Eigen::Matrix3d K = intr.K();
  torch::Tensor out = torch::zeros({3, 3}, torch::TensorOptions().dtype(torch::kFloat64));
  auto acc = out.accessor<double, 2>();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) acc[r][c] = K(r, c);
  return out.to(options);
}

torch::Tensor ResizeK(const torch::Tensor& K, double scale_x, double scale_y) {
  CheckK(K, "ResizeK");
  TORCH_CHECK(scale_x > 0 && scale_y > 0, "ResizeK: scales must be > 0, got ", scale_x, ", ", scale_y);
  // u' = (u + 0.5) * s - 0.5 = s * u + 0.5 * (s - 1).
  return LeftMultiply(K, scale_x, 0.5 * (scale_x - 1.0), scale_y, 0.5 * (scale_y - 1.0));
}

torch::Tensor CropK(const torch::Tensor& K, double x0, double y0) {
  CheckK(K, "CropK");
  return LeftMultiply(K, 1.0, -x0, 1.0, -y0);
}

torch::Tensor InvertK(const torch::Tensor& K) {
  CheckK(K, "InvertK");
  // Upper-triangular [[fx, s, cx], [0, fy, cy], [0, 0, 1]].
  const torch::Tensor fx = K.select(-2, 0).select(-1, 0);
  const torch::Tensor s = K.select(-2, 0).select(-1, 1);
  const torch::Tensor cx = K.select(-2, 0).select(-1, 2);
  const torch::Tensor fy = K.select(-2, 1).select(-1, 1);
  const torch::Tensor cy = K.select(-2, 1).select(-1, 2);
  const torch::Tensor zero = torch::zeros_like(fx);
  const torch::Tensor one = torch::ones_like(fx);
  const torch::Tensor fxfy = fx * fy;
  auto sizes = K.sizes().vec();
  return torch::stack({1.0 / fx, -s / fxfy, (s * cy - cx * fy) / fxfy, zero, 1.0 / fy, -cy / fy, zero, zero, one}, -1)
      .view(sizes);
}

torch::Tensor PixelGrid(int64_t height, int64_t width, const torch::TensorOptions& options) {
  TORCH_CHECK(height > 0 && width > 0, "PixelGrid: size must be positive, got ", height, "x", width);
  const torch::Tensor v = torch::arange(height, options).view({height, 1}).expand({height, width});
  const torch::Tensor u = torch::arange(width, options).view({1, width}).expand({height, width});
  return torch::stack({u, v, torch::ones({height, width}, options)}, 0);
}

torch::Tensor Backproject(const torch::Tensor& depth, const torch::Tensor& K_inv) {
  CheckMap(depth, 1, "Backproject(depth)");
  CheckK(K_inv, "Backproject(K_inv)");
  TORCH_CHECK(K_inv.dim() == 3 && K_inv.size(0) == depth.size(0), "Backproject: K_inv must be [B, 3, 3] with B = ",
              depth.size(0), ", got ", K_inv.sizes());
  TORCH_CHECK(depth.scalar_type() == K_inv.scalar_type(), "Backproject: dtype mismatch ", depth.scalar_type(), " vs ",
              K_inv.scalar_type());
  const int64_t B = depth.size(0), H = depth.size(2), W = depth.size(3);
  const torch::Tensor grid = PixelGrid(H, W, depth.options()).view({1, 3, H * W});
  const torch::Tensor rays = torch::matmul(K_inv, grid);  // [B, 3, HW]
  return rays.view({B, 3, H, W}) * depth;
}

torch::Tensor TransformPoints(const torch::Tensor& T_b_a, const torch::Tensor& points_a) {
  CheckMap(points_a, 3, "TransformPoints(points_a)");
  CheckFloating(T_b_a, "TransformPoints(T_b_a)");
  TORCH_CHECK(T_b_a.dim() == 3 && T_b_a.size(0) == points_a.size(0) && T_b_a.size(1) == 4 && T_b_a.size(2) == 4,
              "TransformPoints: T_b_a must be [B, 4, 4] with B = ", points_a.size(0), ", got ", T_b_a.sizes());
  TORCH_CHECK(T_b_a.scalar_type() == points_a.scalar_type(), "TransformPoints: dtype mismatch ",
              T_b_a.scalar_type(), " vs ", points_a.scalar_type());
  const int64_t B = points_a.size(0), H = points_a.size(2), W = points_a.size(3);
  const torch::Tensor R = T_b_a.narrow(1, 0, 3).narrow(2, 0, 3);
  const torch::Tensor t = T_b_a.narrow(1, 0, 3).narrow(2, 3, 1);  // [B, 3, 1]
  return (SmallMatmul(R, points_a.reshape({B, 3, H * W})) + t).view({B, 3, H, W});
}

Projection Project(const torch::Tensor& points, const torch::Tensor& K, double min_depth) {
  CheckMap(points, 3, "Project(points)");
  CheckK(K, "Project(K)");
  TORCH_CHECK(K.dim() == 3 && K.size(0) == points.size(0), "Project: K must be [B, 3, 3] with B = ", points.size(0),
              ", got ", K.sizes());
  TORCH_CHECK(K.scalar_type() == points.scalar_type(), "Project: dtype mismatch ", K.scalar_type(), " vs ",
              points.scalar_type());
  TORCH_CHECK(min_depth > 0, "Project: min_depth must be > 0, got ", min_depth);
  const int64_t B = points.size(0), H = points.size(2), W = points.size(3);
  const torch::Tensor p = SmallMatmul(K, points.reshape({B, 3, H * W})).view({B, 3, H, W});
  Projection out;
  out.depth = points.narrow(1, 2, 1);
  out.in_front = out.depth > min_depth;
  // Clamp for the division only: flagged points keep finite pixels and gradients.
  const torch::Tensor z_safe = p.narrow(1, 2, 1).clamp_min(min_depth);
  out.pixels = p.narrow(1, 0, 2) / z_safe;
  return out;
}

}  // namespace rdvo::geometry
