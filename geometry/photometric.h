// Photometric error maps and edge-aware smoothness (combined into losses by train/).
#pragma once

#include <torch/types.h>

namespace rdvo::geometry {

// Mean over channels of |a - b|: [B, C, H, W] -> [B, 1, H, W].
torch::Tensor L1Error(const torch::Tensor& a, const torch::Tensor& b);
// SSIM map [B, C, H, W] with 3x3 average pooling over reflection-padded inputs (monodepth2/GeoNet;
// C1 = 0.01^2, C2 = 0.03^2).
torch::Tensor SSIM(const torch::Tensor& a, const torch::Tensor& b);
// alpha * (1 - SSIM) / 2 + (1 - alpha) * L1, channel mean, [B, 1, H, W]; alpha = 0 gives pure L1.
torch::Tensor PhotometricError(const torch::Tensor& a, const torch::Tensor& b, double alpha = 0.85);

// Forward differences: x [B, C, H, W] -> [B, C, H, W-1] and [B, C, H-1, W].
torch::Tensor GradientX(const torch::Tensor& x);
torch::Tensor GradientY(const torch::Tensor& x);
// Edge-aware smoothness of inverse depth: mean(|d_x xi| e^{-|d_x I|}) + mean(|d_y xi| e^{-|d_y I|}),
// image gradients averaged over channels. xi [B, 1, H, W], image [B, C, H, W] -> scalar.
torch::Tensor EdgeAwareSmoothness(const torch::Tensor& inv_depth, const torch::Tensor& image);

}  // namespace rdvo::geometry
