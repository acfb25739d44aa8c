#include "train/losses.h"

#include <cmath>
#include <stdexcept>
#include <tuple>

#include "geometry/camera.h"
#include "geometry/flow.h"
#include "geometry/photometric.h"
#include "geometry/warp.h"

namespace rdvo::train {
namespace {

void CheckSequence(const torch::Tensor& x, int64_t channels, const char* name) {
  TORCH_CHECK(x.defined() && x.dim() == 5 && x.size(2) == channels, name, " must be [B, N, ", channels,
              ", H, W], got ", x.defined() ? x.sizes() : at::IntArrayRef{});
}

void CheckPoses(const torch::Tensor& P, int64_t B, int64_t N, const char* name) {
  TORCH_CHECK(P.defined() && P.dim() == 4 && P.size(0) == B && P.size(1) == N && P.size(2) == 4 &&
                  P.size(3) == 4,
              name, " must be [", B, ", ", N, ", 4, 4], got ", P.defined() ? P.sizes() : at::IntArrayRef{});
}

void CheckK(const torch::Tensor& K, int64_t B) {
  TORCH_CHECK(K.defined() && K.dim() == 3 && K.size(0) == B && K.size(1) == 3 && K.size(2) == 3,
              "K must be [", B, ", 3, 3], got ", K.defined() ? K.sizes() : at::IntArrayRef{});
}

// Per-sample mean over all non-batch dims: [B, ...] -> [B].
torch::Tensor PerSampleMean(const torch::Tensor& x) { return x.reshape({x.size(0), -1}).mean(1); }

// Per-sample masked mean: sum(x * m) / max(1, sum(m)) -> [B].
torch::Tensor PerSampleMaskedMean(const torch::Tensor& x, const torch::Tensor& m) {
  const auto xs = (x * m).reshape({x.size(0), -1}).sum(1);
  const auto ms = m.reshape({m.size(0), -1}).sum(1).clamp_min(1.0);
  return xs / ms;
}

// Repeats a [B, ...] tensor for P pairs stacked pair-major: [P * B, ...].
torch::Tensor Tile(const torch::Tensor& x, int64_t pairs) {
  std::vector<int64_t> reps(x.dim(), 1);
  reps[0] = pairs;
  return x.repeat(reps);
}

}  // namespace

PhotometricKind ParsePhotometricKind(const std::string& name) {
  if (name == "l1") return PhotometricKind::kL1;
  if (name == "ssim") return PhotometricKind::kSsim;
  throw std::invalid_argument("unknown photometric error '" + name + "' (expected l1 | ssim)");
}

std::string ToString(PhotometricKind kind) { return kind == PhotometricKind::kL1 ? "l1" : "ssim"; }

ReprojectionReduction ParseReprojectionReduction(const std::string& name) {
  if (name == "image") return ReprojectionReduction::kImage;
  if (name == "valid") return ReprojectionReduction::kValid;
  throw std::invalid_argument("unknown reprojection reduction '" + name + "' (expected image | valid)");
}

std::string ToString(ReprojectionReduction r) { return r == ReprojectionReduction::kImage ? "image" : "valid"; }

DepthLossKind ParseDepthLossKind(const std::string& name) {
  if (name == "inverse-l1") return DepthLossKind::kInverseL1;
  if (name == "log-l1") return DepthLossKind::kLogL1;
  throw std::invalid_argument("unknown depth loss '" + name + "' (expected inverse-l1 | log-l1)");
}

std::string ToString(DepthLossKind kind) { return kind == DepthLossKind::kInverseL1 ? "inverse-l1" : "log-l1"; }

void ReprojectionOptions::Check() const {
  if (!(ssim_alpha >= 0.0 && ssim_alpha <= 1.0))
    throw std::invalid_argument("ReprojectionOptions: ssim_alpha must be in [0, 1], got " +
                                std::to_string(ssim_alpha));
  if (!(self_weight >= 0.0) || !std::isfinite(self_weight))
    throw std::invalid_argument("ReprojectionOptions: self_weight must be >= 0, got " +
                                std::to_string(self_weight));
  if (!(min_depth > 0.0)) throw std::invalid_argument("ReprojectionOptions: min_depth must be > 0");
}

void LossWeights::Check() const {
  const std::pair<const char*, double> all[] = {{"reprojection", reprojection}, {"mask_reg", mask_reg},
                                                {"fb_consistency", fb_consistency}, {"smoothness", smoothness},
                                                {"depth_l1", depth_l1}, {"grad_similarity", grad_similarity},
                                                {"pose_distill", pose_distill}};
  for (const auto& [name, w] : all)
    if (!(w >= 0.0) || !std::isfinite(w))
      throw std::invalid_argument(std::string("LossWeights: weight '") + name + "' must be finite and >= 0, got " +
                                  std::to_string(w));
}

void LossOptions::Check() const {
  reprojection.Check();
  weights.Check();
  for (int h : grad_similarity_spacings)
    if (h < 1) throw std::invalid_argument("LossOptions: gradient-similarity spacings must be >= 1");
  if (supervised && grad_similarity_spacings.empty() && weights.grad_similarity > 0)
    throw std::invalid_argument("LossOptions: gradient similarity needs at least one spacing");
}

torch::Tensor PhotometricMap(const torch::Tensor& a, const torch::Tensor& b, PhotometricKind kind,
                             double ssim_alpha) {
  if (kind == PhotometricKind::kL1) return geometry::L1Error(a, b);
  return geometry::PhotometricError(a, b, ssim_alpha);
}

ReprojectionResult MultiViewReprojection(const torch::Tensor& images, const torch::Tensor& inv_depth,
                                         const torch::Tensor& P_rel, const torch::Tensor& K,
                                         const ReprojectionOptions& options) {
  options.Check();
  CheckSequence(images, 3, "images");
  CheckSequence(inv_depth, 1, "inv_depth");
  const int64_t B = images.size(0), N = images.size(1), H = images.size(3), W = images.size(4);
  TORCH_CHECK(inv_depth.size(0) == B && inv_depth.size(1) == N && inv_depth.size(3) == H &&
                  inv_depth.size(4) == W,
              "inv_depth ", inv_depth.sizes(), " does not match images ", images.sizes());
  CheckPoses(P_rel, B, N, "P_rel");
  CheckK(K, B);
  TORCH_CHECK(N >= 2, "the reprojection loss needs at least 2 frames, got ", N);

  const auto composite = geometry::CompositePoses(P_rel);  // [B, N, N, 4, 4], [:, t, i] = P_{t->i}
  // All (t, i) pairs with their weights, then one batched warp.
  std::vector<int64_t> tgt, src;
  std::vector<double> weight;
  std::vector<bool> consecutive;
  for (int64_t t = 0; t < N; ++t) {
    for (int64_t i = 0; i <= t; ++i) {
      const int delta = static_cast<int>(t - i);
      if (delta == 0 && options.self_weight <= 0.0) continue;
      if (delta > 1 && !options.multi_view) continue;
      tgt.push_back(t);
      src.push_back(i);
      weight.push_back(geometry::ViewWeight(delta, options.view_weights, options.self_weight));
      consecutive.push_back(delta == 1);
    }
  }
  const int64_t P = static_cast<int64_t>(tgt.size());
  const auto opts_long = torch::TensorOptions().dtype(torch::kLong);
  const auto tgt_idx = torch::tensor(tgt, opts_long), src_idx = torch::tensor(src, opts_long);
  // [P, B, ...] -> [P * B, ...] (pair-major).
  const auto I_tgt = images.index_select(1, tgt_idx).transpose(0, 1).reshape({P * B, 3, H, W});
  const auto I_src = images.index_select(1, src_idx).transpose(0, 1).reshape({P * B, 3, H, W});
  const auto Z_tgt = (1.0 / inv_depth.index_select(1, tgt_idx)).transpose(0, 1).reshape({P * B, 1, H, W});
  const auto T_src_tgt =
      composite.index({torch::indexing::Slice(), tgt_idx, src_idx}).transpose(0, 1).reshape({P * B, 4, 4});
  const auto warp = geometry::InverseWarp(I_src, Z_tgt, T_src_tgt, Tile(K, P), options.min_depth);
  const auto rho = PhotometricMap(I_tgt, warp.warped, options.photometric, options.ssim_alpha);
  const auto omega = warp.mask.to(rho.dtype());
  const auto per_pair = (options.reduction == ReprojectionReduction::kImage ? PerSampleMean(omega * rho)
                                                                             : PerSampleMaskedMean(rho, omega))
                            .reshape({P, B});  // mean_Omega(omega * rho), or over the valid pixels
  const auto per_pair_out = PerSampleMean(1.0 - omega).reshape({P, B});      // mean_Omega(1 - omega)
  const auto w = torch::tensor(weight, rho.options()).reshape({P, 1});

  ReprojectionResult out;
  out.loss = (w * per_pair).sum(0).mean();
  out.mask_reg = (w * per_pair_out).sum(0).mean();
  {
    torch::NoGradGuard no_grad;
    std::vector<int64_t> cons;
    for (int64_t p = 0; p < P; ++p)
      if (consecutive[p]) cons.push_back(p);
    if (cons.empty()) {
      out.consecutive_photometric = torch::zeros({}, rho.options());
    } else {
      const auto r = rho.detach().reshape({P, B, 1, H, W}).index_select(0, torch::tensor(cons, opts_long));
      const auto m = omega.detach().reshape({P, B, 1, H, W}).index_select(0, torch::tensor(cons, opts_long));
      out.consecutive_photometric =
          PerSampleMaskedMean(r.reshape({-1, 1, H, W}), m.reshape({-1, 1, H, W})).mean();
    }
  }
  return out;
}

torch::Tensor FlowConsistency(const torch::Tensor& inv_depth_fw, const torch::Tensor& P_rel_fw,
                              const torch::Tensor& inv_depth_bw, const torch::Tensor& P_rel_bw,
                              const torch::Tensor& K, double min_depth) {
  CheckSequence(inv_depth_fw, 1, "inv_depth_fw");
  CheckSequence(inv_depth_bw, 1, "inv_depth_bw");
  TORCH_CHECK(inv_depth_fw.sizes() == inv_depth_bw.sizes(), "fw and bw inverse depths differ in shape: ",
              inv_depth_fw.sizes(), " vs ", inv_depth_bw.sizes());
  const int64_t B = inv_depth_fw.size(0), N = inv_depth_fw.size(1), H = inv_depth_fw.size(3),
                W = inv_depth_fw.size(4);
  CheckPoses(P_rel_fw, B, N, "P_rel_fw");
  CheckPoses(P_rel_bw, B, N, "P_rel_bw");
  CheckK(K, B);
  TORCH_CHECK(N >= 2, "flow consistency needs at least 2 frames, got ", N);
  const int64_t P = N - 1;
  std::vector<int64_t> t_idx, t1_idx, s_idx;
  for (int64_t t = 1; t < N; ++t) {
    t_idx.push_back(t);
    t1_idx.push_back(t - 1);
    s_idx.push_back(N - t);  // bw index holding frame t-1 and P_{t-1 -> t}
  }
  const auto opts_long = torch::TensorOptions().dtype(torch::kLong);
  const auto ti = torch::tensor(t_idx, opts_long), si = torch::tensor(s_idx, opts_long);
  auto stack = [&](const torch::Tensor& x, const torch::Tensor& idx, std::vector<int64_t> tail) {
    std::vector<int64_t> shape = {P * B};
    shape.insert(shape.end(), tail.begin(), tail.end());
    return x.index_select(1, idx).transpose(0, 1).reshape(shape);
  };
  const auto Z_t = 1.0 / stack(inv_depth_fw, ti, {1, H, W});           // fw depth of frame t
  const auto T_t1_t = stack(P_rel_fw, ti, {4, 4});                      // P_{t -> t-1}
  const auto Z_t1 = 1.0 / stack(inv_depth_bw, si, {1, H, W});          // bw depth of frame t-1
  const auto T_t_t1 = stack(P_rel_bw, si, {4, 4});                      // P_{t-1 -> t}
  const auto KK = Tile(K, P);
  const auto F_t_t1 = geometry::RigidFlow(Z_t, T_t1_t, KK, min_depth);  // F_{t -> t-1}
  const auto F_t1_t = geometry::RigidFlow(Z_t1, T_t_t1, KK, min_depth);  // F_{t-1 -> t}
  const auto pseudo_t = geometry::PseudoInverse(F_t1_t, Z_t, T_t1_t, KK, min_depth);    // F^_{t -> t-1}
  const auto pseudo_t1 = geometry::PseudoInverse(F_t_t1, Z_t1, T_t_t1, KK, min_depth);  // F^_{t-1 -> t}
  const auto e1 = PerSampleMean(geometry::FlowConsistencyError(F_t_t1, pseudo_t)).reshape({P, B});
  const auto e2 = PerSampleMean(geometry::FlowConsistencyError(F_t1_t, pseudo_t1)).reshape({P, B});
  return 0.5 * (e1 + e2).mean(0).mean();
}

torch::Tensor NormalizeWindowInverseDepth(const torch::Tensor& inv_depth, double mean) {
  CheckSequence(inv_depth, 1, "inv_depth");
  TORCH_CHECK(mean > 0, "NormalizeWindowInverseDepth: mean must be > 0, got ", mean);
  return inv_depth * (mean / inv_depth.mean({1, 2, 3, 4}, /*keepdim=*/true).clamp_min(1e-12));
}

torch::Tensor SequenceSmoothness(const torch::Tensor& inv_depth, const torch::Tensor& images, bool normalize) {
  CheckSequence(inv_depth, 1, "inv_depth");
  CheckSequence(images, 3, "images");
  const int64_t B = images.size(0), N = images.size(1), H = images.size(3), W = images.size(4);
  TORCH_CHECK(inv_depth.size(0) == B && inv_depth.size(1) == N && inv_depth.size(3) == H && inv_depth.size(4) == W,
              "inv_depth ", inv_depth.sizes(), " does not match images ", images.sizes());
  auto xi = inv_depth.reshape({B * N, 1, H, W});
  if (normalize) xi = xi / xi.mean({1, 2, 3}, /*keepdim=*/true).clamp_min(1e-12);
  return geometry::EdgeAwareSmoothness(xi, images.reshape({B * N, 3, H, W}));
}

namespace {
std::pair<torch::Tensor, torch::Tensor> GtInverse(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth) {
  CheckSequence(inv_depth, 1, "inv_depth");
  CheckSequence(gt_depth, 1, "gt_depth");
  TORCH_CHECK(inv_depth.sizes() == gt_depth.sizes(), "inv_depth ", inv_depth.sizes(), " and gt_depth ",
              gt_depth.sizes(), " differ in shape");
  const auto gt = gt_depth.to(inv_depth.dtype());
  const auto valid = (gt > 0).to(inv_depth.dtype());
  const auto inv_gt = torch::where(gt > 0, 1.0 / gt.clamp_min(1e-6), torch::zeros_like(gt));
  return {inv_gt, valid};
}

// log(1/Z_gt) where the ground truth is known, 0 elsewhere (masked out by `valid` downstream).
torch::Tensor LogOfKnown(const torch::Tensor& inv_gt, const torch::Tensor& valid) {
  return torch::log(torch::where(valid > 0, inv_gt, torch::ones_like(inv_gt)));
}
}  // namespace

torch::Tensor InverseDepthL1(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth) {
  const auto [inv_gt, valid] = GtInverse(inv_depth, gt_depth);
  return PerSampleMaskedMean((inv_depth - inv_gt).abs(), valid).mean();
}

torch::Tensor LogDepthL1(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth) {
  const auto [inv_gt, valid] = GtInverse(inv_depth, gt_depth);
  return PerSampleMaskedMean((torch::log(inv_depth) - LogOfKnown(inv_gt, valid)).abs(), valid).mean();
}

torch::Tensor GradientSimilarity(const torch::Tensor& inv_depth, const torch::Tensor& gt_depth,
                                 const std::vector<int>& spacings, DepthLossKind kind) {
  auto [inv_gt_raw, valid] = GtInverse(inv_depth, gt_depth);
  torch::Tensor pred = inv_depth, inv_gt = inv_gt_raw;
  if (kind == DepthLossKind::kLogL1) {
    pred = torch::log(inv_depth);
    inv_gt = LogOfKnown(inv_gt_raw, valid);
  }
  TORCH_CHECK(!spacings.empty(), "GradientSimilarity needs at least one spacing");
  const int64_t H = inv_depth.size(3), W = inv_depth.size(4);
  torch::Tensor sum = torch::zeros({}, inv_depth.options());
  int64_t terms = 0;
  for (int h : spacings) {
    TORCH_CHECK(h >= 1, "gradient-similarity spacing must be >= 1, got ", h);
    for (int axis : {4, 3}) {
      const int64_t len = axis == 4 ? W : H;
      if (h >= len) continue;
      auto diff = [&](const torch::Tensor& x) { return x.narrow(axis, h, len - h) - x.narrow(axis, 0, len - h); };
      const auto m = valid.narrow(axis, h, len - h) * valid.narrow(axis, 0, len - h);
      sum = sum + PerSampleMaskedMean((diff(pred) - diff(inv_gt)).abs(), m).mean();
      ++terms;
    }
  }
  TORCH_CHECK(terms > 0, "every gradient-similarity spacing is larger than the image (", H, "x", W, ")");
  return sum / static_cast<double>(terms);
}

LossTerms ComputeLosses(const torch::Tensor& images_fw, const torch::Tensor& inv_depth_fw,
                        const torch::Tensor& P_rel_fw, const torch::Tensor& inv_depth_bw,
                        const torch::Tensor& P_rel_bw, const torch::Tensor& K,
                        const torch::Tensor& gt_depth, const LossOptions& options) {
  options.Check();
  CheckSequence(images_fw, 3, "images_fw");
  const auto images_bw = images_fw.flip({1});
  // fw and bw as one batch of 2B: the mean over 2B is (L_fw + L_bw) / 2.
  const auto images2 = torch::cat({images_fw, images_bw}, 0);
  const auto xi2 = torch::cat({inv_depth_fw, inv_depth_bw}, 0);
  const auto P2 = torch::cat({P_rel_fw, P_rel_bw}, 0);
  const auto K2 = torch::cat({K, K}, 0);
  LossWeights w = options.weights;
  if (options.supervised && !options.supervised_photometric) w.reprojection = w.mask_reg = w.fb_consistency = 0;
  LossTerms out;
  torch::Tensor total;
  if (w.reprojection > 0 || w.mask_reg > 0) {
    const auto rep = MultiViewReprojection(images2, xi2, P2, K2, options.reprojection);
    const auto reprojection = 2.0 * rep.loss;  // L_fw + L_bw
    const auto mask_reg = 2.0 * rep.mask_reg;
    total = w.reprojection * reprojection + w.mask_reg * mask_reg;
    out.terms["reprojection"] = reprojection.detach();
    out.terms["mask_reg"] = mask_reg.detach();
    out.terms["photometric"] = rep.consecutive_photometric.detach();
  } else {
    // Neither term is trained (e.g. supervised `rdvo`): only the consecutive-view photometric error is
    // computed, without gradient, as the number to monitor.
    torch::NoGradGuard no_grad;
    ReprojectionOptions consecutive = options.reprojection;
    consecutive.multi_view = false;
    out.terms["photometric"] =
        MultiViewReprojection(images2, xi2.detach(), P2.detach(), K2, consecutive).consecutive_photometric;
    total = torch::zeros({}, xi2.options());
  }
  if (w.fb_consistency > 0) {
    const auto fb = FlowConsistency(inv_depth_fw, P_rel_fw, inv_depth_bw, P_rel_bw, K,
                                    options.reprojection.min_depth);
    total = total + w.fb_consistency * fb;
    out.terms["fb_consistency"] = fb.detach();
  }
  if (options.supervised) {
    TORCH_CHECK(gt_depth.defined(), "supervised training needs ground-truth depth for every window");
    const auto gt2 = torch::cat({gt_depth, gt_depth.flip({1})}, 0);
    const auto l1 = options.depth_loss == DepthLossKind::kLogL1 ? LogDepthL1(xi2, gt2) : InverseDepthL1(xi2, gt2);
    total = total + w.depth_l1 * l1;
    out.terms["depth_l1"] = l1.detach();
    if (w.grad_similarity > 0) {
      const auto gs = GradientSimilarity(xi2, gt2, options.grad_similarity_spacings, options.depth_loss);
      total = total + w.grad_similarity * gs;
      out.terms["grad_similarity"] = gs.detach();
    }
  } else if (w.smoothness > 0) {
    const auto sm = SequenceSmoothness(xi2, images2, options.smoothness_normalize);
    total = total + w.smoothness * sm;
    out.terms["smoothness"] = sm.detach();
  }
  out.total = total;
  out.terms["total"] = total.detach();
  return out;
}

}  // namespace rdvo::train
