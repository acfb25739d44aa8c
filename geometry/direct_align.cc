#include "geometry/direct_align.h"

#include <torch/torch.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "geometry/camera.h"
#include "geometry/se3.h"
#include "geometry/warp.h"

namespace rdvo::geometry {
namespace {

bool IsPowerOfTwo(int f) { return f >= 1 && (f & (f - 1)) == 0; }

// Per-channel central differences with replicated borders: [B, C, H, W] -> (d/du, d/dv).
std::pair<torch::Tensor, torch::Tensor> ImageGradients(const torch::Tensor& I) {
  namespace F = torch::nn::functional;
  const torch::Tensor p = F::pad(I, F::PadFuncOptions({1, 1, 1, 1}).mode(torch::kReplicate));
  const int64_t H = I.size(2), W = I.size(3);
  const torch::Tensor gx = 0.5 * (p.narrow(3, 2, W).narrow(2, 1, H) - p.narrow(3, 0, W).narrow(2, 1, H));
  const torch::Tensor gy = 0.5 * (p.narrow(2, 2, H).narrow(3, 1, W) - p.narrow(2, 0, H).narrow(3, 1, W));
  return {gx, gy};
}

struct Level {
  torch::Tensor I_src, I_tgt, depth, K;
};

// Downsamples by `factor` (average of factor x factor blocks; depth averaged as inverse depth over the
// known pixels, unknown where fewer than half are known). K follows the pixel-centre rule.
Level MakeLevel(const torch::Tensor& I_src, const torch::Tensor& I_tgt, const torch::Tensor& depth,
                const torch::Tensor& K, int factor, double min_depth) {
  const torch::Tensor known = (depth > min_depth).logical_and(torch::isfinite(depth)).to(depth.dtype());
  if (factor == 1) return {I_src, I_tgt, depth * known, K};
  const torch::Tensor inv = torch::where(known > 0, 1.0 / depth.clamp_min(min_depth), torch::zeros_like(depth));
  Level l;
  l.I_src = torch::avg_pool2d(I_src, factor, factor);
  l.I_tgt = torch::avg_pool2d(I_tgt, factor, factor);
  const torch::Tensor share = torch::avg_pool2d(known, factor, factor);
  const torch::Tensor inv_mean = torch::avg_pool2d(inv, factor, factor) / share.clamp_min(1e-6);
  l.depth = torch::where(share >= 0.5, 1.0 / inv_mean.clamp_min(1e-9), torch::zeros_like(share));
  l.K = ResizeK(K, 1.0 / factor, 1.0 / factor);
  return l;
}

// Cross product of [B, 3, H, W] point maps with [B, 3, H, W] vectors (channel-wise).
torch::Tensor CrossChannels(const torch::Tensor& a, const torch::Tensor& b) {
  const auto ax = a.select(1, 0), ay = a.select(1, 1), az = a.select(1, 2);
  const auto bx = b.select(1, 0), by = b.select(1, 1), bz = b.select(1, 2);
  return torch::stack({ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx}, 1);
}

struct Linearisation {
  torch::Tensor H, g;      // [B, 6, 6], [B, 6] float64
  torch::Tensor cost;      // [B] robust cost summed over valid pixel-channels
  torch::Tensor valid;     // [B] number of valid pixels
};

Linearisation Linearise(const Level& l, const torch::Tensor& X_tgt, const torch::Tensor& known,
                        const torch::Tensor& S, int64_t C, const torch::Tensor& T_src_tgt, const DirectAlignOptions& o,
                        bool with_jacobian) {
  const int64_t B = l.I_tgt.size(0), H = l.I_tgt.size(2), W = l.I_tgt.size(3);
  const torch::Tensor X = TransformPoints(T_src_tgt.to(X_tgt.dtype()), X_tgt);  // [B, 3, H, W]
  const Projection proj = Project(X, l.K, o.min_depth);
  const torch::Tensor mask =
      InBounds(proj.pixels, H, W).logical_and(proj.in_front).logical_and(known).to(X.dtype());  // [B, 1, H, W]
  const torch::Tensor samp = SampleBilinear(S, proj.pixels);                                      // [B, 3C, H, W]
  const torch::Tensor r = samp.narrow(1, 0, C) - l.I_tgt;                                         // [B, C, H, W]
  const torch::Tensor abs_r = r.abs();
  const double k = o.huber;
  const torch::Tensor rho = torch::where(abs_r <= k, 0.5 * r * r, k * (abs_r - 0.5 * k)) * mask;
  Linearisation out;
  out.cost = rho.reshape({B, -1}).sum(1).to(torch::kFloat64);
  out.valid = mask.reshape({B, -1}).sum(1).to(torch::kFloat64);
  if (!with_jacobian) return out;
  const torch::Tensor w = torch::where(abs_r <= k, torch::ones_like(r), k / abs_r.clamp_min(1e-12)) * mask;
  const torch::Tensor gx = samp.narrow(1, C, C), gy = samp.narrow(1, 2 * C, C);
  const torch::Tensor x = X.narrow(1, 0, 1), y = X.narrow(1, 1, 1);
  const torch::Tensor zi = 1.0 / X.narrow(1, 2, 1).clamp_min(o.min_depth);
  const torch::Tensor fx = l.K.select(1, 0).select(1, 0).view({B, 1, 1, 1});
  const torch::Tensor fy = l.K.select(1, 1).select(1, 1).view({B, 1, 1, 1});
  const torch::Tensor zero = torch::zeros_like(zi);
  const torch::Tensor a_u = torch::cat({fx * zi, zero, -fx * x * zi * zi}, 1);  // du/dX' [B, 3, H, W]
  const torch::Tensor a_v = torch::cat({zero, fy * zi, -fy * y * zi * zi}, 1);  // dv/dX'
  const torch::Tensor row_u = torch::cat({a_u, CrossChannels(X, a_u)}, 1);     // [B, 6, H, W]
  const torch::Tensor row_v = torch::cat({a_v, CrossChannels(X, a_v)}, 1);
  // J [B, C, 6, H, W] -> [B, 6, C*H*W].
  const torch::Tensor J = (gx.unsqueeze(2) * row_u.unsqueeze(1) + gy.unsqueeze(2) * row_v.unsqueeze(1))
                              .permute({0, 2, 1, 3, 4})
                              .reshape({B, 6, C * H * W});
  const torch::Tensor Jw = J * w.reshape({B, 1, C * H * W});
  out.H = torch::bmm(Jw, J.transpose(1, 2)).to(torch::kFloat64);
  out.g = torch::bmm(Jw, r.reshape({B, C * H * W, 1})).squeeze(2).to(torch::kFloat64);
  return out;
}

}  // namespace

void DirectAlignOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("DirectAlignOptions: " + m); };
  for (size_t i = 0; i < levels.size(); ++i) {
    if (!IsPowerOfTwo(levels[i])) fail("levels must be powers of two, got " + std::to_string(levels[i]));
    if (i > 0 && levels[i] >= levels[i - 1]) fail("levels must go from coarse to fine (decreasing factors)");
  }
  if (min_coarse_width < 2) fail("min_coarse_width must be >= 2");
  if (iterations < 0) fail("iterations must be >= 0");
  if (!(huber > 0) || !std::isfinite(huber)) fail("huber must be > 0");
  if (!(damping >= 0) || !std::isfinite(damping)) fail("damping must be >= 0");
  if (!(min_depth > 0)) fail("min_depth must be > 0");
  if (!(max_step > 0)) fail("max_step must be > 0");
}

std::vector<int> PyramidLevels(const DirectAlignOptions& options, int64_t width) {
  if (!options.levels.empty()) return options.levels;
  int f = 1;
  while (width / (2 * f) >= options.min_coarse_width) f *= 2;
  std::vector<int> out;
  for (; f >= 1; f /= 2) out.push_back(f);
  return out;
}

DirectAlignResult RefinePoseDirect(const torch::Tensor& I_src, const torch::Tensor& I_tgt,
                                   const torch::Tensor& depth_tgt, const torch::Tensor& T_init,
                                   const torch::Tensor& K, const DirectAlignOptions& options) {
  options.Check();
  TORCH_CHECK(I_src.defined() && I_src.dim() == 4 && I_tgt.defined() && I_tgt.sizes() == I_src.sizes(),
              "RefinePoseDirect: I_src and I_tgt must be [B, C, H, W] of one shape, got ",
              I_src.defined() ? I_src.sizes() : at::IntArrayRef{}, " and ",
              I_tgt.defined() ? I_tgt.sizes() : at::IntArrayRef{});
  const int64_t B = I_src.size(0), C = I_src.size(1), H = I_src.size(2), W = I_src.size(3);
  TORCH_CHECK(depth_tgt.defined() && depth_tgt.dim() == 4 && depth_tgt.size(0) == B && depth_tgt.size(1) == 1 &&
                  depth_tgt.size(2) == H && depth_tgt.size(3) == W,
              "RefinePoseDirect: depth_tgt must be [", B, ", 1, ", H, ", ", W, "], got ", depth_tgt.sizes());
  TORCH_CHECK(T_init.defined() && T_init.dim() == 3 && T_init.size(0) == B && T_init.size(1) == 4 &&
                  T_init.size(2) == 4,
              "RefinePoseDirect: T_init must be [", B, ", 4, 4], got ", T_init.sizes());
  TORCH_CHECK(K.defined() && K.dim() == 3 && K.size(0) == B && K.size(1) == 3 && K.size(2) == 3,
              "RefinePoseDirect: K must be [", B, ", 3, 3], got ", K.sizes());
  torch::NoGradGuard no_grad;
  const auto fopt = I_src.options().dtype(torch::kFloat32);
  const torch::Tensor Is = I_src.detach().to(fopt), It = I_tgt.detach().to(fopt);
  const torch::Tensor Z = depth_tgt.detach().to(fopt), Kf = K.detach().to(fopt);
  torch::Tensor T = T_init.detach().to(torch::kFloat64).clone();
  const torch::Tensor eye6 = torch::eye(6, torch::TensorOptions().dtype(torch::kFloat64)).unsqueeze(0);
  DirectAlignResult result;
  const std::vector<int> levels = PyramidLevels(options, W);
  for (size_t li = 0; li < levels.size(); ++li) {
    const int f = levels[li];
    if (H / f < 2 || W / f < 2) continue;
    const Level l = MakeLevel(Is, It, Z, Kf, f, options.min_depth);
    const torch::Tensor known = l.depth > options.min_depth;
    const torch::Tensor X_tgt = Backproject(l.depth, InvertK(l.K));
    const auto [gx, gy] = ImageGradients(l.I_src);
    const torch::Tensor S = torch::cat({l.I_src, gx, gy}, 1);
    for (int it = 0; it < options.iterations; ++it) {
      const Linearisation lin = Linearise(l, X_tgt, known, S, C, T, options, /*with_jacobian=*/true);
      const torch::Tensor diag = torch::diag_embed(lin.H.diagonal(0, 1, 2));
      const torch::Tensor A = lin.H + options.damping * diag + 1e-9 * eye6;
      torch::Tensor delta = -torch::linalg_solve(A, lin.g.unsqueeze(2)).squeeze(2);  // [B, 6]
      // Pairs with no valid pixel (or a singular system) keep their pose.
      delta = torch::where(torch::isfinite(delta).all(1, true).logical_and(lin.valid.unsqueeze(1) >= 6), delta,
                           torch::zeros_like(delta));
      // Limit each step (a far-off linearisation can propose a huge one).
      const torch::Tensor tn = delta.narrow(1, 0, 3).norm(2, 1, true), rn = delta.narrow(1, 3, 3).norm(2, 1, true);
      const torch::Tensor scale =
          torch::clamp_max(options.max_step / torch::maximum(tn, rn).clamp_min(1e-12), 1.0);
      T = torch::matmul(SE3Exp(delta * scale), T);
    }
    if (li + 1 == levels.size()) {
      const Linearisation fin = Linearise(l, X_tgt, known, S, C, T, options, /*with_jacobian=*/false);
      result.cost = fin.cost / (fin.valid * static_cast<double>(C)).clamp_min(1.0);
      result.valid = fin.valid / static_cast<double>(l.I_tgt.size(2) * l.I_tgt.size(3));
    }
  }
  if (!result.cost.defined()) {
    result.cost = torch::zeros({B}, torch::TensorOptions().dtype(torch::kFloat64));
    result.valid = torch::zeros({B}, torch::TensorOptions().dtype(torch::kFloat64));
  }
  result.T_src_tgt = T.to(T_init.dtype());
  return result;
}

torch::Tensor RefineConsecutivePoses(const torch::Tensor& images, const torch::Tensor& depth,
                                     const torch::Tensor& P_rel, const torch::Tensor& K,
                                     const DirectAlignOptions& options) {
  TORCH_CHECK(images.defined() && images.dim() == 5, "RefineConsecutivePoses: images must be [B, T, C, H, W], got ",
              images.defined() ? images.sizes() : at::IntArrayRef{});
  const int64_t B = images.size(0), T = images.size(1), H = images.size(3), W = images.size(4);
  TORCH_CHECK(depth.defined() && depth.dim() == 5 && depth.size(0) == B && depth.size(1) == T && depth.size(2) == 1 &&
                  depth.size(3) == H && depth.size(4) == W,
              "RefineConsecutivePoses: depth must be [", B, ", ", T, ", 1, ", H, ", ", W, "], got ", depth.sizes());
  TORCH_CHECK(P_rel.defined() && P_rel.dim() == 4 && P_rel.size(0) == B && P_rel.size(1) == T && P_rel.size(2) == 4 &&
                  P_rel.size(3) == 4,
              "RefineConsecutivePoses: P_rel must be [", B, ", ", T, ", 4, 4], got ", P_rel.sizes());
  torch::NoGradGuard no_grad;
  if (T < 2) return P_rel.detach().clone();
  // Pairs (t-1 -> t) for t = 1..T-1, stacked pair-major: [(T-1) * B, ...].
  auto pairs = [&](const torch::Tensor& x, int64_t first) {
    auto shape = x.sizes().vec();
    shape.erase(shape.begin());
    shape[0] = (T - 1) * B;
    return x.narrow(1, first, T - 1).transpose(0, 1).reshape(shape);
  };
  const torch::Tensor I_src = pairs(images.detach(), 0), I_tgt = pairs(images.detach(), 1);
  const torch::Tensor Z = pairs(depth.detach(), 1), T0 = pairs(P_rel.detach(), 1);
  const torch::Tensor KK = K.detach().repeat({T - 1, 1, 1});
  const torch::Tensor refined = RefinePoseDirect(I_src, I_tgt, Z, T0, KK, options).T_src_tgt;  // [(T-1) B, 4, 4]
  return torch::cat({P_rel.detach().narrow(1, 0, 1), refined.view({T - 1, B, 4, 4}).transpose(0, 1)}, 1);
}

}  // namespace rdvo::geometry
