// Each loss term on inputs with a known answer.
#include "train/losses.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdio>

#include "geometry/se3.h"
#include "train/test_scene.h"

namespace rdvo::train {
namespace {

const auto kD = torch::TensorOptions().dtype(torch::kDouble);

class LossesTest : public ::testing::Test {
 protected:
  void SetUp() override { torch::set_num_threads(1); }
};

torch::Tensor MakeK(double fx, double fy, double cx, double cy, int64_t B) {
  return torch::tensor({fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0}, kD).reshape({1, 3, 3}).repeat({B, 1, 1});
}

torch::Tensor Translation(double tx, int64_t B, int64_t N) {
  auto P = torch::eye(4, kD).repeat({B, N, 1, 1});
  P.index_put_({torch::indexing::Slice(), torch::indexing::Slice(1), 0, 3}, tx);
  return P;
}

// A half-pixel lateral shift between two fronto-parallel views: the warp lands between two pixels,
// where bilinear sampling is exact; the last column leaves the image (omega = 0).
TEST_F(LossesTest, ReprojectionHalfPixelShiftIsExact) {
  const int64_t B = 2, H = 6, W = 8;
  const double fx = 50, Z = 2;
  auto I0 = torch::rand({B, 3, H, W}, kD);
  auto I1 = I0.clone();
  I1.narrow(3, 0, W - 1).copy_(0.5 * (I0.narrow(3, 0, W - 1) + I0.narrow(3, 1, W - 1)));
  const auto images = torch::stack({I0, I1}, 1);
  const auto xi = torch::full({B, 2, 1, H, W}, 1.0 / Z, kD);
  const auto P = Translation(0.5 * Z / fx, B, 2);  // P_{1->0}: u_0 = u_1 + 0.5
  ReprojectionOptions opt;
  const auto r = MultiViewReprojection(images, xi, P, MakeK(fx, fx, 3.5, 2.5, B), opt);
  EXPECT_NEAR(r.loss.item<double>(), 0.0, 1e-9);
  EXPECT_NEAR(r.mask_reg.item<double>(), 1.0 / W, 1e-12);  // lambda(1) = 1, one column of W out
  // A wrong translation makes the error visible.
  const auto r_bad = MultiViewReprojection(images, xi, Translation(1.5 * Z / fx, B, 2), MakeK(fx, fx, 3.5, 2.5, B), opt);
  EXPECT_GT(r_bad.loss.item<double>(), 0.02);
}

// Constant images, identity poses: rho = |c_t - c_i| everywhere, so the loss is the lambda-weighted sum.
TEST_F(LossesTest, ReprojectionViewWeightsPaperAndConsecutive) {
  const int64_t B = 1, H = 5, W = 7;
  const double c[3] = {0.1, 0.3, 0.8};
  const auto images = torch::stack({torch::full({B, 3, H, W}, c[0], kD), torch::full({B, 3, H, W}, c[1], kD),
                                    torch::full({B, 3, H, W}, c[2], kD)}, 1);
  const auto xi = torch::full({B, 3, 1, H, W}, 0.5, kD);
  const auto P = torch::eye(4, kD).repeat({B, 3, 1, 1});
  const auto K = MakeK(10, 10, 3, 2, B);
  ReprojectionOptions opt;  // paper: lambda(1) = 1, lambda(2) = 1/3
  opt.multi_view = true;
  EXPECT_NEAR(MultiViewReprojection(images, xi, P, K, opt).loss.item<double>(), 0.2 + 0.5 + 0.7 / 3.0, 1e-9);
  opt.multi_view = false;
  EXPECT_NEAR(MultiViewReprojection(images, xi, P, K, opt).loss.item<double>(), 0.2 + 0.5, 1e-9);
  // official: lambda(delta) = 1 / (10 * 2^(delta-1)); the self-warp term is zero with identity.
  opt.multi_view = true;
  opt.view_weights = geometry::ViewWeightScheme::kOfficial;
  opt.self_weight = 0.1;
  EXPECT_NEAR(MultiViewReprojection(images, xi, P, K, opt).loss.item<double>(), (0.2 + 0.5) / 10 + 0.7 / 20, 1e-9);
  EXPECT_NEAR(MultiViewReprojection(images, xi, P, K, opt).mask_reg.item<double>(), 0.0, 1e-12);
}

// Exact synthetic depth and poses reproject well; a perturbed pose reprojects worse; the gradient
// reaches depth and pose, and the mask regulariser has none.
TEST_F(LossesTest, ReprojectionOnSyntheticSceneExactVsPerturbed) {
  testing::SceneOptions so;
  so.height = 32;
  so.width = 104;
  so.frames = 3;
  const auto win = testing::RenderSceneWindow(so, 7);
  const auto images = win.images.unsqueeze(0);
  auto xi = (1.0 / win.depth).unsqueeze(0).clone().requires_grad_(true);
  auto P = win.P_rel.unsqueeze(0).clone().requires_grad_(true);
  const auto K = win.K.unsqueeze(0);
  ReprojectionOptions opt;
  const auto exact = MultiViewReprojection(images, xi, P, K, opt);
  auto P_bad = win.P_rel.unsqueeze(0).clone();
  P_bad.index_put_({0, torch::indexing::Slice(1), 0, 3}, P_bad.index({0, torch::indexing::Slice(1), 0, 3}) + 0.15);
  const auto bad = MultiViewReprojection(images, xi.detach(), P_bad, K, opt);
  const double e = exact.loss.item<double>(), b = bad.loss.item<double>();
  std::printf("exact reprojection %.4f, perturbed %.4f\n", e, b);
  // Measured 0.0235 at 32x104 (0.075 before the scene band-limited its textures): what remains is
  // bilinear resampling of texture that is still close to the Nyquist rate.
  EXPECT_LT(e, 0.04);
  EXPECT_GT(b, 3.0 * e) << "exact " << e << " perturbed " << b;
  opt.photometric = PhotometricKind::kSsim;
  const double es = MultiViewReprojection(images, xi.detach(), P.detach(), K, opt).loss.item<double>();
  const double bs = MultiViewReprojection(images, xi.detach(), P_bad, K, opt).loss.item<double>();
  EXPECT_GT(bs, 3.0 * es) << "ssim exact " << es << " perturbed " << bs;

  exact.loss.backward();
  EXPECT_GT(xi.grad().abs().sum().item<double>(), 0.0);
  EXPECT_GT(P.grad().abs().sum().item<double>(), 0.0);
  EXPECT_TRUE(std::isfinite(P.grad().sum().item<double>()));
  // Mask regulariser: no gradient path (omega is a step function of depth and pose).
  EXPECT_FALSE(exact.mask_reg.requires_grad());
}

// Fronto-parallel constant depth: consistent fw/bw translations give zero; an inconsistent pair
// gives the hand-computed value.
TEST_F(LossesTest, FlowConsistencyKnownAnswers) {
  const int64_t B = 1, N = 2, H = 4, W = 8;
  const double fx = 50, Z = 2;
  const auto xi = torch::full({B, N, 1, H, W}, 1.0 / Z, kD);
  const auto K = MakeK(fx, fx, 3.5, 1.5, B);
  const double tx = 0.5 * Z / fx;  // half a pixel
  const auto fw = Translation(tx, B, N);
  const auto bw = Translation(-tx, B, N);
  EXPECT_NEAR(FlowConsistency(xi, fw, xi, bw, K).item<double>(), 0.0, 1e-9);
  // bw identity: direction t->t-1 errs by 0.5 px on the (W-1)/W pixels whose warp is valid; the other
  // direction by 0.5 px everywhere (identity warp); averaged over both directions.
  const auto id = torch::eye(4, kD).repeat({B, N, 1, 1});
  EXPECT_NEAR(FlowConsistency(xi, fw, xi, id, K).item<double>(), 0.5 * (0.5 * (W - 1) / W + 0.5), 1e-9);
}

TEST_F(LossesTest, SmoothnessKnownAnswer) {
  const int64_t B = 2, N = 2, H = 5, W = 9;
  const double a = 0.03, g = 0.2;
  const auto u = torch::arange(W, kD).view({1, 1, 1, 1, W});
  const auto xi = (a * u).expand({B, N, 1, H, W}).contiguous();
  const auto img = (g * u).expand({B, N, 3, H, W}).contiguous();
  EXPECT_NEAR(SequenceSmoothness(xi, img).item<double>(), a * std::exp(-g), 1e-12);
}

TEST_F(LossesTest, InverseDepthL1PerSampleMaskedMean) {
  const int64_t H = 4, W = 5;
  auto gt = torch::zeros({2, 1, 1, H, W}, kD);
  gt.index_put_({0, 0, 0, torch::indexing::Slice(0, 2)}, 2.0);  // 10 valid pixels, 1/Z = 0.5
  gt.index_put_({1, 0, 0, 3, 4}, 4.0);                            // 1 valid pixel, 1/Z = 0.25
  auto xi = torch::full({2, 1, 1, H, W}, 0.6, kD);
  xi.index_put_({1}, 0.55);
  // sample 0: |0.6 - 0.5| = 0.1; sample 1: |0.55 - 0.25| = 0.3; mean over samples (not pixels).
  EXPECT_NEAR(InverseDepthL1(xi, gt).item<double>(), 0.2, 1e-12);
  EXPECT_NEAR(InverseDepthL1(1.0 / gt.clamp_min(1e-3), gt).item<double>(), 0.0, 1e-12);
}

TEST_F(LossesTest, GradientSimilarityKnownAnswer) {
  const int64_t H = 12, W = 16;
  const auto u = torch::arange(W, kD).view({1, 1, 1, 1, W});
  const auto v = torch::arange(H, kD).view({1, 1, 1, H, 1});
  const auto gt = (2.0 + 0.1 * u + 0.05 * v).expand({1, 2, 1, H, W}).contiguous();
  const auto inv_gt = 1.0 / gt;
  EXPECT_NEAR(GradientSimilarity(inv_gt + 0.3, gt).item<double>(), 0.0, 1e-12);  // offset-invariant
  const double a = 0.01;
  // x differences off by a*h, y differences exact: mean over 4 spacings x 2 axes = a*(1+2+4+8)/8.
  EXPECT_NEAR(GradientSimilarity(inv_gt + a * u, gt).item<double>(), a * 15.0 / 8.0, 1e-12);
  EXPECT_NEAR(GradientSimilarity(inv_gt + a * u, gt, {2}).item<double>(), a * 2.0 / 2.0, 1e-12);
}

TEST_F(LossesTest, ComputeLossesCombinesTermsWithWeights) {
  testing::SceneOptions so;
  so.height = 32;
  so.width = 104;
  so.frames = 3;
  const auto win = testing::RenderSceneWindow(so, 3);
  const auto images = win.images.unsqueeze(0);
  const auto xi = (1.0 / win.depth).unsqueeze(0);
  const auto P_fw = win.P_rel.unsqueeze(0);
  // bw: reversed frames; P_bw[s] = T_{(N-s)}_{(N-1-s)} = inverse of fw P_rel[N-s].
  std::vector<torch::Tensor> bw = {torch::eye(4)};
  for (int s = 1; s < 3; ++s) bw.push_back(torch::linalg_inv(win.P_rel[3 - s]));
  const auto P_bw = torch::stack(bw, 0).unsqueeze(0);
  const auto K = win.K.unsqueeze(0);
  LossOptions opt;
  opt.supervised = true;
  opt.weights.grad_similarity = 2.0;
  opt.weights.depth_l1 = 3.0;
  const auto L = ComputeLosses(images, xi, P_fw, xi.flip({1}), P_bw, K, win.depth.unsqueeze(0), opt);
  EXPECT_NEAR(L.terms.at("depth_l1").item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(L.terms.at("grad_similarity").item<double>(), 0.0, 1e-6);
  EXPECT_LT(L.terms.at("fb_consistency").item<double>(), 0.05);
  EXPECT_EQ(L.terms.count("smoothness"), 0u);
  const double expect = L.terms.at("reprojection").item<double>() + 0.05 * L.terms.at("mask_reg").item<double>() +
                        0.05 * L.terms.at("fb_consistency").item<double>();
  EXPECT_NEAR(L.total.item<double>(), expect, 1e-6);
  // Unsupervised: smoothness instead of the GT terms.
  opt.supervised = false;
  const auto U = ComputeLosses(images, xi, P_fw, xi.flip({1}), P_bw, K, {}, opt);
  EXPECT_EQ(U.terms.count("depth_l1"), 0u);
  EXPECT_GT(U.terms.at("smoothness").item<double>(), 0.0);
  // fb consistency detects a wrong bw pose.
  auto Pb_bad = P_bw.clone();
  Pb_bad.index_put_({0, torch::indexing::Slice(1), 2, 3}, 0.0);
  const auto B = ComputeLosses(images, xi, P_fw, xi.flip({1}), Pb_bad, K, {}, opt);
  EXPECT_GT(B.terms.at("fb_consistency").item<double>(), 5 * U.terms.at("fb_consistency").item<double>() + 0.05);
}

TEST_F(LossesTest, OptionsCheckRejectsBadValues) {
  LossOptions opt;
  opt.weights.smoothness = -1;
  EXPECT_THROW(opt.Check(), std::invalid_argument);
  opt = LossOptions();
  opt.reprojection.ssim_alpha = 1.5;
  EXPECT_THROW(opt.Check(), std::invalid_argument);
  EXPECT_THROW(ParsePhotometricKind("l2"), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::train
