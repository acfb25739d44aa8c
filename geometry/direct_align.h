// Direct (photometric) pose refinement: Gauss-Newton on SE(3) over the warp of geometry/warp.h.
//
// Given a source image I_src, a target image I_tgt with its depth Z_tgt and an initial T_src_tgt
// (the network's P_{t->t-1} when src = t-1, tgt = t), minimise over T
//     E(T) = sum_p sum_c huber( I_src,c( pi(K T Z_tgt(p) K^-1 p) ) - I_tgt,c(p) )
// over the pixels p that project inside I_src and in front of the camera, by iteratively reweighted
// Gauss-Newton with a left perturbation T <- SE3Exp(delta) T, delta = [rho, omega], coarse to fine over
// an image pyramid. This is classical direct image alignment (as in DSO / LSD-SLAM) with the depth held
// fixed; rdvo's `rdvo` preset runs it on top of the pose network (see model/README.md, "Pose
// refinement"): the network's pose is the initial value and the refined pose is what training losses
// and inference use.
//
// Jacobian (analytic): with X' = T X (X = Z_tgt K^-1 p), u = fx x'/z' + cx, v = fy y'/z' + cy,
//   d(u, v)/dX' = [[fx/z', 0, -fx x'/z'^2], [0, fy/z', -fy y'/z'^2]],   dX'/d delta = [I | -[X']x],
// so the row of u is [a, X' x a] with a = du/dX'; J_c = gx_c * row_u + gy_c * row_v, where gx, gy are
// the central-difference gradients of I_src sampled at the warped pixels.
//
// Everything runs without autograd (the result is meant to be used as a constant) in float64 for the
// 6x6 normal equations. Batched: any number of independent pairs.
#pragma once

#include <torch/types.h>

#include <vector>

namespace rdvo::geometry {

struct DirectAlignOptions {
  // Pyramid levels as downsampling factors, coarse to fine (each a power of two). Empty = automatic:
  // factors 2^k, ..., 2, 1 with the coarsest level at least `min_coarse_width` pixels wide.
  std::vector<int> levels;
  int min_coarse_width = 24;
  int iterations = 8;        // Gauss-Newton iterations per level
  double huber = 0.05;       // Huber threshold on the per-channel residual (image values in [0, 1])
  double damping = 1e-4;     // Levenberg-Marquardt style: H + damping * diag(H) + 1e-9 I
  double min_depth = 1e-3;   // points closer than this (in either camera) are ignored
  double max_step = 0.5;     // a step whose translation (m) or rotation (rad) exceeds this is scaled down
  void Check() const;        // throws std::invalid_argument naming the bad field
};

// The pyramid factors used for an image `width` pixels wide (options.levels, or the automatic ones).
std::vector<int> PyramidLevels(const DirectAlignOptions& options, int64_t width);

struct DirectAlignResult {
  torch::Tensor T_src_tgt;   // [B, 4, 4] refined, dtype of T_init
  torch::Tensor cost;        // [B] mean robust cost over the valid pixels at the finest level, after
  torch::Tensor valid;       // [B] fraction of target pixels used at the finest level
};

// I_src, I_tgt [B, C, H, W] (C >= 1); depth_tgt [B, 1, H, W] metres (<= 0 or non-finite = unknown);
// T_init [B, 4, 4] = T_src_tgt; K [B, 3, 3] at H x W. Returns the refined T_src_tgt.
DirectAlignResult RefinePoseDirect(const torch::Tensor& I_src, const torch::Tensor& I_tgt,
                                   const torch::Tensor& depth_tgt, const torch::Tensor& T_init,
                                   const torch::Tensor& K, const DirectAlignOptions& options);

// A sequence's consecutive poses refined pair by pair: images [B, T, C, H, W], depth [B, T, 1, H, W],
// P_rel [B, T, 4, 4] with P_rel[:, t] = P_{t->t-1} = T_{t-1}_t (row 0 is kept as it is), K [B, 3, 3].
// Pair t warps frame t-1 into frame t with frame t's depth. Returns the refined P_rel (no gradient).
torch::Tensor RefineConsecutivePoses(const torch::Tensor& images, const torch::Tensor& depth,
                                     const torch::Tensor& P_rel, const torch::Tensor& K,
                                     const DirectAlignOptions& options);

}  // namespace rdvo::geometry
