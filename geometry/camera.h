// Pinhole camera: intrinsics, their change under resize/crop, backprojection and projection.
//
// Pixel convention (used everywhere in rdvo): pixel (u, v) = (column, row) with the origin at the
// centre of the top-left pixel. Resizing W x H -> W' x H' maps u' = (u + 0.5) * W'/W - 0.5, so
// fx' = fx * sx and cx' = (cx + 0.5) * sx - 0.5 (exact for cv::resize). (SfMLearner uses cx * sx,
// which differs by 0.5 * (sx - 1) px.)
#pragma once

#include <torch/types.h>

#include <Eigen/Core>

namespace rdvo::geometry {

struct PinholeIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;

  void Check() const;  // fx, fy > 0 and finite
  Eigen::Matrix3d K() const;
  static PinholeIntrinsics FromK(const Eigen::Matrix3d& K);
  // Intrinsics of the image resized from (width, height) to (new_width, new_height).
  PinholeIntrinsics Resized(int width, int height, int new_width, int new_height) const;
  // Intrinsics of the crop whose top-left pixel is (x0, y0) in this image.
  PinholeIntrinsics Cropped(double x0, double y0) const;
};

// K [3, 3] from intrinsics.
torch::Tensor MakeK(const PinholeIntrinsics& intr, const torch::TensorOptions& options = torch::kFloat32);
// Torch forms of Resized/Cropped for batched K [..., 3, 3].
torch::Tensor ResizeK(const torch::Tensor& K, double scale_x, double scale_y);
torch::Tensor CropK(const torch::Tensor& K, double x0, double y0);
// Closed-form inverse of a pinhole K [..., 3, 3].
torch::Tensor InvertK(const torch::Tensor& K);

// Homogeneous pixel grid [3, H, W]: (u, v, 1).
torch::Tensor PixelGrid(int64_t height, int64_t width, const torch::TensorOptions& options);
// depth [B, 1, H, W], K_inv [B, 3, 3] -> points in the camera frame [B, 3, H, W].
torch::Tensor Backproject(const torch::Tensor& depth, const torch::Tensor& K_inv);
// T_b_a [B, 4, 4], points_a [B, 3, H, W] -> points_b [B, 3, H, W].
torch::Tensor TransformPoints(const torch::Tensor& T_b_a, const torch::Tensor& points_a);

struct Projection {
  torch::Tensor pixels;       // [B, 2, H, W] (u, v)
  torch::Tensor depth;        // [B, 1, H, W] z in the projecting camera
  torch::Tensor in_front;     // [B, 1, H, W] bool, z > min_depth
};
// points [B, 3, H, W], K [B, 3, 3] -> pixels. Points with z <= min_depth are flagged and their
// division is guarded (z clamped) so gradients stay finite.
Projection Project(const torch::Tensor& points, const torch::Tensor& K, double min_depth = 1e-3);

}  // namespace rdvo::geometry
