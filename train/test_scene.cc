#include "train/test_scene.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <stdexcept>

namespace rdvo::train::testing {

void SceneOptions::Check() const {
  if (height < 4 || width < 4 || frames < 1)
    throw std::invalid_argument("SceneOptions: need height, width >= 4 and frames >= 1");
  if (!(half_width > 0 && cam_height > 0 && far > speed * frames + 1))
    throw std::invalid_argument("SceneOptions: walls must be in front of every camera");
}

SceneWindow RenderSceneWindow(const SceneOptions& o, uint64_t seed) {
  o.Check();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  double phase[12], freq[12];
  for (int k = 0; k < 12; ++k) {
    phase[k] = 2 * M_PI * uni(rng);
    freq[k] = 0.8 + 2.2 * uni(rng);
  }
  const double x0 = (uni(rng) - 0.5) * 0.8 * o.half_width;
  const double yaw = (uni(rng) - 0.5) * 0.1;
  const double z0 = uni(rng) * 2.0;
  const int H = o.height, W = o.width, N = o.frames;
  const double fx = 0.58 * W, fy = 1.92 * H, cx = 0.5 * (W - 1), cy = 0.5 * (H - 1);
  auto dopt = torch::TensorOptions().dtype(torch::kDouble);
  auto K = torch::tensor({fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0}, dopt).reshape({3, 3});
  const auto vs = torch::arange(H, dopt).view({H, 1}).expand({H, W});
  const auto us = torch::arange(W, dopt).view({1, W}).expand({H, W});
  const auto dcx = (us - cx) / fx, dcy = (vs - cy) / fy;  // camera ray (dcx, dcy, 1)

  // Texture on a plane, band-limited per pixel: each sinusoid of spatial frequency f (rad/m) is
  // attenuated by exp(-(f * footprint)^2 / 2), footprint = the metres one pixel spans on the plane
  // (distance / (focal * cos(incidence))). Without it the ground near the horizon aliases (many
  // periods per pixel) and even exact depth and poses reproject with a large error.
  auto tex = [&](const torch::Tensor& a, const torch::Tensor& b, int k0, const torch::Tensor& footprint) {
    auto att = [&](double f) { return torch::exp(-0.5 * (f * footprint).pow(2)); };
    std::vector<torch::Tensor> ch;
    for (int c = 0; c < 3; ++c) {
      const int k = k0 + 2 * c;
      const double f1 = std::hypot(freq[k], freq[k + 1]), f2 = std::hypot(1.7 * freq[k + 1], 0.9 * freq[k]);
      ch.push_back(0.5 + 0.22 * att(f1) * torch::sin(freq[k] * a + phase[k]) * torch::cos(freq[k + 1] * b + phase[k + 1]) +
                   0.18 * att(f2) * torch::sin(1.7 * freq[k + 1] * a - 0.9 * freq[k] * b + phase[k]));
    }
    return torch::stack(ch, 0);  // [3, H, W]
  };

  SceneWindow out;
  std::vector<torch::Tensor> imgs, depths, Ts;
  for (int t = 0; t < N; ++t) {
    const double yaw_t = yaw * t;
    const double cy_ = std::cos(yaw_t), sy_ = std::sin(yaw_t);
    // R_world_cam: rotation about the y axis.
    const double R[3][3] = {{cy_, 0, sy_}, {0, 1, 0}, {-sy_, 0, cy_}};
    const double ox = x0 + 0.05 * t, oy = 0.0, oz = z0 + o.speed * t;
    const auto dx = R[0][0] * dcx + R[0][1] * dcy + R[0][2];
    const auto dy = R[1][0] * dcx + R[1][1] * dcy + R[1][2];
    const auto dz = R[2][0] * dcx + R[2][1] * dcy + R[2][2];
    const double inf = 1e9;
    auto hit = [&](const torch::Tensor& d, double origin, double plane) {
      const auto s = (plane - origin) / d;
      return torch::where(s > 1e-6, s, torch::full_like(s, inf));
    };
    const auto s_ground = hit(dy, oy, o.cam_height);
    const auto s_left = hit(dx, ox, -o.half_width);
    const auto s_right = hit(dx, ox, o.half_width);
    const auto s_far = hit(dz, oz, o.far + z0);
    const auto s_ceil = hit(dy, oy, -2.5);
    auto s = torch::stack({s_ground, s_left, s_right, s_far, s_ceil}, 0);
    const auto [smin, which] = s.min(0);
    const auto px = ox + smin * dx, py = oy + smin * dy, pz = oz + smin * dz;
    auto img = torch::zeros({3, H, W}, dopt);
    const auto ray_len = torch::sqrt(dx * dx + dy * dy + dz * dz);
    const double focal = std::min(fx, fy);
    auto footprint = [&](const torch::Tensor& d_normal) {  // |cos(incidence)| = |d . n| / |d|
      return smin * ray_len / (focal * (d_normal.abs() / ray_len).clamp_min(0.05));
    };
    const auto fp_y = footprint(dy), fp_x = footprint(dx), fp_z = footprint(dz);
    const torch::Tensor texs[5] = {tex(px, pz, 0, fp_y), tex(py, pz, 1, fp_x), tex(py, pz, 2, fp_x),
                                   tex(px, py, 3, fp_z), tex(px, pz, 4, fp_y)};
    for (int k = 0; k < 5; ++k) img = torch::where((which == k).unsqueeze(0), texs[k], img);
    imgs.push_back(img.clamp(0, 1));
    depths.push_back(smin.unsqueeze(0));  // ray (dcx, dcy, 1) in the camera: parameter = z
    auto T = torch::eye(4, dopt);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) T[r][c] = R[r][c];
    T[0][3] = ox;
    T[1][3] = oy;
    T[2][3] = oz;
    Ts.push_back(T);
  }
  out.images = torch::stack(imgs, 0).to(torch::kFloat);
  out.depth = torch::stack(depths, 0).to(torch::kFloat);
  out.K = K.to(torch::kFloat);
  out.T_world_cam = torch::stack(Ts, 0);
  std::vector<torch::Tensor> rel = {torch::eye(4, dopt)};
  for (int t = 1; t < N; ++t) rel.push_back(torch::linalg_inv(Ts[t - 1]).matmul(Ts[t]));
  out.P_rel = torch::stack(rel, 0).to(torch::kFloat);
  return out;
}

std::vector<TrainWindow> SceneWindows(const SceneOptions& options, int count, uint64_t first_seed) {
  std::vector<TrainWindow> out;
  for (int k = 0; k < count; ++k) {
    const auto w = RenderSceneWindow(options, first_seed + k);
    out.push_back({w.images, w.K, w.depth});
  }
  return out;
}

std::vector<TrainWindow> KittiOdomWindows(const std::string& dir, int count, int frames, int first_frame, int stride,
                                          int height, int width) {
  std::ifstream calib(dir + "/calib.txt");
  if (!calib) throw std::runtime_error(dir + "/calib.txt: cannot open");
  double P[12];
  for (double& v : P)
    if (!(calib >> v)) throw std::runtime_error(dir + "/calib.txt: expected 12 numbers for P0");
  std::vector<TrainWindow> out;
  for (int k = 0; k < count; ++k) {
    std::vector<torch::Tensor> imgs;
    double sx = 1, sy = 1;
    for (int t = 0; t < frames; ++t) {
      char name[32];
      std::snprintf(name, sizeof(name), "/image_l/%06d.png", first_frame + k * stride + t);
      const cv::Mat grey = cv::imread(dir + name, cv::IMREAD_GRAYSCALE);
      if (grey.empty()) throw std::runtime_error(dir + name + ": cannot read");
      sx = static_cast<double>(width) / grey.cols;
      sy = static_cast<double>(height) / grey.rows;
      cv::Mat small;
      cv::resize(grey, small, cv::Size(width, height), 0, 0, cv::INTER_AREA);
      auto t1 = torch::from_blob(small.data, {height, width}, torch::kUInt8).to(torch::kFloat) / 255.0;
      imgs.push_back(t1.unsqueeze(0).repeat({3, 1, 1}));
    }
    const double fx = P[0] * sx, fy = P[5] * sy, cx = (P[2] + 0.5) * sx - 0.5, cy = (P[6] + 0.5) * sy - 0.5;
    auto K = torch::tensor({fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0}, torch::kDouble).reshape({3, 3}).to(torch::kFloat);
    out.push_back({torch::stack(imgs, 0), K, torch::Tensor()});
  }
  return out;
}

}  // namespace rdvo::train::testing
