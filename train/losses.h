// The paper's training losses (Wang, Pizer & Frahm, CVPR 2019), built on geometry/'s DGM.
//
// Shapes: images [B, N, 3, H, W] in [0, 1]; inverse depth xi [B, N, 1, H, W] (Z = 1 / xi);
// P_rel [B, N, 4, 4] with P_rel[:, t] = P_{t->t-1} = T_{t-1}_t (row 0 ignored); K [B, 3, 3].
//
// Every masked mean is normalised PER SAMPLE and then averaged over the batch, so the loss of a batch
// of 2 windows is exactly the mean of the two single-window losses (this is what makes the
// data-parallel gradient average equal the single-process gradient).
#pragma once

#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

#include "geometry/composite.h"

namespace rdvo::train {

enum class PhotometricKind {
  kL1,    // the paper: |I - I^| (channel mean)
  kSsim,  // the released code: alpha * (1 - SSIM) / 2 + (1 - alpha) * L1
};
PhotometricKind ParsePhotometricKind(const std::string& name);  // "l1" | "ssim"
std::string ToString(PhotometricKind kind);

struct ReprojectionOptions {
  PhotometricKind photometric = PhotometricKind::kL1;
  double ssim_alpha = 0.85;
  geometry::ViewWeightScheme view_weights = geometry::ViewWeightScheme::kPaper;
  // Weight of the i == t term (the released code's "self-warp", 0.1). 0 disables it.
  double self_weight = 0.0;
  // false: consecutive views only (i = t - 1, the curriculum's first stage); true: all i < t.
  bool multi_view = true;
  double min_depth = 1e-3;
  void Check() const;
};

struct ReprojectionResult {
  torch::Tensor loss;      // scalar: sum_t sum_{i<t} lambda(t-i) * mean_Omega(omega * rho)
  torch::Tensor mask_reg;  // scalar: sum_t sum_{i<t} lambda(t-i) * mean_Omega(1 - omega)
  // Mean photometric error over valid pixels of the consecutive pairs only (i = t-1), unweighted, a
  // number to monitor learning that does not depend on the curriculum stage (no gradient).
  torch::Tensor consecutive_photometric;
};

// Photometric error map rho(a, b) [B, 1, H, W] of the selected kind.
torch::Tensor PhotometricMap(const torch::Tensor& a, const torch::Tensor& b, PhotometricKind kind,
                             double ssim_alpha);

// Multi-view reprojection loss and the mask regulariser of the paper.
//
// omega_t^i is the binary visibility mask of the warp of I_i into view t (in bounds and in front of
// the camera). The mask regulariser is the paper's constant penalty on pixels where omega = 0:
// L_mask = sum lambda * mean(1 - omega). omega is a step function of depth and pose, so L_mask has
// ZERO gradient almost everywhere: it is reported and added to the total, but it cannot move the
// weights; what it does is make "pushing pixels out of view" cost a constant instead of nothing,
// since mean_Omega(omega * rho) averages over the whole image (not over the valid pixels).
ReprojectionResult MultiViewReprojection(const torch::Tensor& images, const torch::Tensor& inv_depth,
                                         const torch::Tensor& P_rel, const torch::Tensor& K,
                                         const ReprojectionOptions& options);

// Forward-backward flow consistency on consecutive pairs (the paper's Sec. 3.3).
// fw: the window in time order; bw: the same window reversed (frame s of bw = frame N-1-s of fw),
// each with its own network outputs. For each t >= 1: F_{t->t-1} (fw depth Z_t, fw pose) against the
// pseudo-inverse of F_{t-1->t} (bw depth Z_{t-1}, bw pose), and symmetrically. Returns the mean over
// pairs and both directions of mean_Omega(mask * |F - F^|_1) (pixels). Scalar.
torch::Tensor FlowConsistency(const torch::Tensor& inv_depth_fw, const torch::Tensor& P_rel_fw,
                              const torch::Tensor& inv_depth_bw, const torch::Tensor& P_rel_bw,
                              const torch::Tensor& K, double min_depth = 1e-3);

// Edge-aware smoothness of inverse depth (geometry::EdgeAwareSmoothness), mean over frames. Scalar.
torch::Tensor SequenceSmoothness(const torch::Tensor& inv_depth, const torch::Tensor& images);

// Supervised inverse-depth L1 on valid pixels: per sample sum(valid * |xi - 1/Z_gt|) / max(1, #valid),
// mean over samples. gt_depth [B, N, 1, H, W] metres, 0 = missing. Scalar.
torch::Tensor InverseDepthL1(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth);

// Gradient-similarity of inverse depth (the released code's supervised term that replaces
// smoothness): for each spacing h, |(xi(p+h) - xi(p)) - (xi_gt(p+h) - xi_gt(p))| along x and y on
// pixel pairs where both GT values exist; per-sample masked mean, averaged over samples, both axes
// and spacings. Scalar.
torch::Tensor GradientSimilarity(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth,
                                 const std::vector<int>& spacings = {1, 2, 4, 8});

struct LossWeights {
  double reprojection = 1.0;
  double mask_reg = 0.05;
  double fb_consistency = 0.05;
  double smoothness = 1.0;
  double depth_l1 = 1.0;
  double grad_similarity = 0.0;
  void Check() const;
};

struct LossOptions {
  ReprojectionOptions reprojection;
  LossWeights weights;
  bool supervised = false;  // GT depth terms replace smoothness
  std::vector<int> grad_similarity_spacings = {1, 2, 4, 8};
  void Check() const;
};

struct LossTerms {
  torch::Tensor total;                 // scalar with gradient
  std::map<std::string, torch::Tensor> terms;  // unweighted scalars (detached), for logging
};

// All terms for a window batch and its reverse. fw/bw tensors as above ([B, N, ...] each);
// gt_depth (fw order) is required when options.supervised.
LossTerms ComputeLosses(const torch::Tensor& images_fw, const torch::Tensor& inv_depth_fw,
                        const torch::Tensor& P_rel_fw, const torch::Tensor& inv_depth_bw,
                        const torch::Tensor& P_rel_bw, const torch::Tensor& K,
                        const torch::Tensor& gt_depth, const LossOptions& options);

}  // namespace rdvo::train
