#include "preprocess/synth.h"

#include "common/atomic_file.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <random>
#include <thread>
#include <stdexcept>

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using Box = SynthScene::Box;
constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------------------------
// Deterministic random numbers (own uniform so that results do not depend on the standard library).

uint64_t SplitMix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(SplitMix64(seed)) {}
  double Uniform() { return static_cast<double>(engine_() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  bool Bernoulli(double p) { return Uniform() < p; }

 private:
  std::mt19937_64 engine_;
};

// ---------------------------------------------------------------------------------------------
// Procedural textures: 3D value noise on an integer lattice, quintic interpolation.

inline double LatticeValue(int64_t ix, int64_t iy, int64_t iz, uint64_t seed) {
  const uint64_t h = SplitMix64(seed ^ (static_cast<uint64_t>(ix) * 0x8CB92BA72F3D8DD7ull) ^
                                 (static_cast<uint64_t>(iy) * 0xD6E8FEB86659FD93ull) ^
                                 (static_cast<uint64_t>(iz) * 0xA0761D6478BD642Full));
  return static_cast<double>(h >> 40) * (1.0 / 16777216.0);
}

inline double Fade(double t) { return t * t * t * (t * (t * 6 - 15) + 10); }

double ValueNoise(const Eigen::Vector3d& p, uint64_t seed) {
  const double fx = std::floor(p.x()), fy = std::floor(p.y()), fz = std::floor(p.z());
  const auto ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy), iz = static_cast<int64_t>(fz);
  const double tx = Fade(p.x() - fx), ty = Fade(p.y() - fy), tz = Fade(p.z() - fz);
  double c[2][2];
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy) {
      const double a = LatticeValue(ix, iy + dy, iz + dz, seed);
      const double b = LatticeValue(ix + 1, iy + dy, iz + dz, seed);
      c[dz][dy] = a + (b - a) * tx;
    }
  const double y0 = c[0][0] + (c[0][1] - c[0][0]) * ty;
  const double y1 = c[1][0] + (c[1][1] - c[1][0]) * ty;
  return y0 + (y1 - y0) * tz;
}

// Weight of an octave of the given wavelength at a pixel footprint (metres per pixel): 1 when the
// wavelength spans >= 6 pixels, 0 below 3 pixels (replaced by its mean).
inline double OctaveWeight(double wavelength, double footprint) {
  const double px = wavelength / footprint;
  return std::clamp((px - 3.0) / 3.0, 0.0, 1.0);
}

// Pre-filtered fractal noise in [0, 1] with mean 0.5.
double Fbm(const Eigen::Vector3d& p, double base_wavelength, int octaves, double decay, double footprint,
           uint64_t seed) {
  double sum = 0, norm = 0, amp = 1, wavelength = base_wavelength;
  for (int k = 0; k < octaves; ++k) {
    const double w = OctaveWeight(wavelength, footprint);
    const double n = w > 0 ? ValueNoise(p / wavelength, seed + 7919 * k) : 0.5;
    sum += amp * (w * n + (1 - w) * 0.5);
    norm += amp;
    amp *= decay;
    wavelength *= 0.5;
  }
  return sum / norm;
}

inline double SmoothStep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3 - 2 * t);
}

// Window grid on a façade: a, b = horizontal / vertical face coordinates in metres. Returns the
// window coverage in [0, 1], pre-filtered by the footprint.
double WindowMask(double a, double b, double footprint) {
  constexpr double kPa = 3.0, kA0 = 0.7, kA1 = 2.3;  // horizontal period and window extent
  constexpr double kPb = 3.2, kB0 = 0.9, kB1 = 2.5;
  const double fa = a - kPa * std::floor(a / kPa);
  const double fb = b - kPb * std::floor(b / kPb);
  const double da = std::min(fa - kA0, kA1 - fa);
  const double db = std::min(fb - kB0, kB1 - fb);
  const double edge = std::max(footprint * 1.5, 0.02);
  const double sharp = SmoothStep(-edge, edge, std::min(da, db));
  const double average = ((kA1 - kA0) / kPa) * ((kB1 - kB0) / kPb);
  const double t = SmoothStep(0.15, 0.4, footprint);
  return sharp * (1 - t) + average * t;
}

// ---------------------------------------------------------------------------------------------
// Geometry helpers.

Eigen::Matrix3d RotY(double a) {
  Eigen::Matrix3d R;
  R << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
  return R;
}
Eigen::Matrix3d RotX(double a) {
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a);
  return R;
}
Eigen::Matrix3d RotZ(double a) {
  Eigen::Matrix3d R;
  R << std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1;
  return R;
}

// Path in the x-z plane tabulated over arc length s in [s_begin, s_end].
struct Path {
  double s_begin = 0, ds = 0.05;
  std::vector<double> x, z, heading;

  void Sample(double s, double* px, double* pz, double* psi) const {
    const double f = std::clamp((s - s_begin) / ds, 0.0, static_cast<double>(x.size() - 1) - 1e-9);
    const auto i = static_cast<size_t>(f);
    const double t = f - static_cast<double>(i);
    *px = x[i] + (x[i + 1] - x[i]) * t;
    *pz = z[i] + (z[i + 1] - z[i]) * t;
    *psi = heading[i] + (heading[i + 1] - heading[i]) * t;
  }
};

struct Turn {
  double s0, delta;
};

Path MakePath(double s_begin, double s_end, const std::vector<Turn>& turns, double turn_length) {
  Path path;
  path.s_begin = s_begin;
  const auto n = static_cast<size_t>(std::ceil((s_end - s_begin) / path.ds)) + 2;
  path.x.resize(n);
  path.z.resize(n);
  path.heading.resize(n);
  auto curvature = [&](double s) {
    double k = 0;
    for (const Turn& turn : turns)
      if (s >= turn.s0 && s <= turn.s0 + turn_length)
        k += turn.delta / turn_length * (1 - std::cos(2 * kPi * (s - turn.s0) / turn_length));
    return k;
  };
  double x = 0, z = 0, psi = 0;
  // Integrate forward from s = 0 (the path is straight for s < 0) and fill the table.
  const auto i0 = static_cast<size_t>(std::llround(-s_begin / path.ds));
  for (size_t i = 0; i <= i0 && i < n; ++i) {
    const double s = s_begin + path.ds * static_cast<double>(i);
    path.x[i] = 0;
    path.z[i] = s;
    path.heading[i] = 0;
  }
  z = path.z[i0];
  for (size_t i = i0 + 1; i < n; ++i) {
    const double s = s_begin + path.ds * static_cast<double>(i);
    // Midpoint rule for the heading, then for the position.
    const double psi_next = psi + path.ds * curvature(s - 0.5 * path.ds);
    const double psi_mid = 0.5 * (psi + psi_next);
    x += path.ds * std::sin(psi_mid);
    z += path.ds * std::cos(psi_mid);
    psi = psi_next;
    path.x[i] = x;
    path.z[i] = z;
    path.heading[i] = psi;
  }
  return path;
}

// Distance in the ground plane from (px, pz) to the footprint rectangle of a box (0 inside).
double FootprintDistance(const Box& box, double px, double pz) {
  const double dx = px - box.center.x(), dz = pz - box.center.z();
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  // Box axes in the scene: x' = (c, 0, -s), z' = (s, 0, c).
  const double lx = c * dx - s * dz, lz = s * dx + c * dz;
  const double ex = std::max(std::abs(lx) - box.half.x(), 0.0);
  const double ez = std::max(std::abs(lz) - box.half.z(), 0.0);
  return std::hypot(ex, ez);
}

bool ClearOfPath(const Box& box, const Path& path, double clearance) {
  const double radius = box.half.norm() + clearance + 1.0;
  for (size_t i = 0; i < path.x.size(); i += 10) {  // every 0.5 m
    const double dx = path.x[i] - box.center.x(), dz = path.z[i] - box.center.z();
    if (dx * dx + dz * dz > radius * radius) continue;
    if (FootprintDistance(box, path.x[i], path.z[i]) < clearance) return false;
  }
  return true;
}

Eigen::Vector3d BuildingColour(Rng& rng) {
  static const double kPalette[][3] = {{0.62, 0.34, 0.26}, {0.80, 0.74, 0.60}, {0.58, 0.58, 0.60},
                                       {0.86, 0.84, 0.80}, {0.50, 0.42, 0.36}, {0.70, 0.60, 0.45}};
  const auto i = static_cast<size_t>(rng.Uniform() * 6) % 6;
  Eigen::Vector3d c(kPalette[i][0], kPalette[i][1], kPalette[i][2]);
  return (c * rng.Uniform(0.85, 1.1)).cwiseMin(0.95);
}

Eigen::Vector3d SmallBoxColour(Rng& rng) {
  return Eigen::Vector3d(rng.Uniform(0.1, 0.9), rng.Uniform(0.1, 0.9), rng.Uniform(0.1, 0.9));
}

// Ray / oriented box slab test; returns the entry distance (ray parameter) and the scene normal.
bool IntersectBox(const Box& box, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t_hit,
                  Eigen::Vector3d* normal) {
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  const Eigen::Vector3d q = o - box.center;
  // Box frame coordinates: x' = R^T x with R = RotY(yaw): x' = c x - s z, z' = s x + c z.
  const double lo[3] = {c * q.x() - s * q.z(), q.y(), s * q.x() + c * q.z()};
  const double ld[3] = {c * d.x() - s * d.z(), d.y(), s * d.x() + c * d.z()};
  double t_min = -std::numeric_limits<double>::infinity(), t_max = std::numeric_limits<double>::infinity();
  int axis = -1;
  double axis_sign = 0;
  for (int a = 0; a < 3; ++a) {
    const double h = box.half[a];
    if (std::abs(ld[a]) < 1e-12) {
      if (std::abs(lo[a]) > h) return false;
      continue;
    }
    const double inv = 1.0 / ld[a];
    double t1 = (-h - lo[a]) * inv, t2 = (h - lo[a]) * inv;
    double sign = -1;  // entering through the -h face when the ray goes +
    if (t1 > t2) {
      std::swap(t1, t2);
      sign = 1;
    }
    if (t1 > t_min) {
      t_min = t1;
      axis = a;
      axis_sign = sign;
    }
    t_max = std::min(t_max, t2);
    if (t_min > t_max) return false;
  }
  if (axis < 0 || t_min <= 1e-6) return false;  // camera inside or box behind
  Eigen::Vector3d n_local = Eigen::Vector3d::Zero();
  n_local[axis] = axis_sign;
  *t_hit = t_min;
  *normal = RotY(box.yaw) * n_local;
  return true;
}

void WriteTextAtomic(const fs::path& path, const std::string& text) { files::WriteFileAtomic(path.string(), text); }

void WritePngAtomic(const fs::path& path, const cv::Mat& image, int compression) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", image, bytes, {cv::IMWRITE_PNG_COMPRESSION, compression}))
    throw std::runtime_error("synth: PNG encoding failed for " + path.string());
  // Frames are regenerated by a rerun: renamed into place, not fsync'd (a sync per frame is slow).
  files::WriteFileAtomic(path.string(), std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()),
                         files::Durability::kNoSync);
}

std::string FormatP(const char* key, const Eigen::Matrix3d& K, double tx) {
  char buf[512];
  std::snprintf(buf, sizeof(buf), "%s: %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e\n", key,
                K(0, 0), K(0, 1), K(0, 2), tx, K(1, 0), K(1, 1), K(1, 2), 0.0, K(2, 0), K(2, 1), K(2, 2), 0.0);
  return buf;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

void SynthOptions::Check() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("SynthOptions: " + what); };
  if (frames < 1) fail("frames must be >= 1 (got " + std::to_string(frames) + ")");
  if (height < 8 || width < 8) fail("height and width must be >= 8");
  if (sequences < 1 || sequences > 100) fail("sequences must be in [1, 100]");
  if (!(speed >= 0) || !(speed <= 60)) fail("speed must be in [0, 60] m/s");
  if (!(speed_spread >= 0 && speed_spread < 1)) fail("speed_spread must be in [0, 1)");
  if (!(speed_jitter >= 0 && speed_jitter < 1)) fail("speed_jitter must be in [0, 1)");
  if (!(fps > 0)) fail("fps must be > 0");
  if (stop_every_frames < 1) fail("stop_every_frames must be >= 1");
  if (!(stop_ramp_s > 0) || !(stop_duration_s >= 0)) fail("stop_ramp_s must be > 0 and stop_duration_s >= 0");
  if (!(turn_length > 1) || !(turn_spacing > 0)) fail("turn_length must be > 1 m and turn_spacing > 0");
  if (!(fx_over_width > 0) || !(fy_over_height > 0)) fail("fx_over_width and fy_over_height must be > 0");
  if (!(camera_height > 0.1)) fail("camera_height must be > 0.1 m");
  if (!(road_half_width > 1)) fail("road_half_width must be > 1 m");
  if (!(max_depth > 1)) fail("max_depth must be > 1 m");
  if (png_compression < 0 || png_compression > 9) fail("png_compression must be in [0, 9]");
  if (jobs < 1 || jobs > 64) fail("jobs must be in [1, 64]");
}

SynthScene::SynthScene(const SynthOptions& options, uint64_t seed) : options_(options), seed_(seed) {
  options_.Check();
  options_.max_depth = std::min(options_.max_depth, 65535.0 / 256.0);
  const int n = options_.frames;
  const double W = options_.width, H = options_.height;
  K_ << options_.fx_over_width * W, 0, (W - 1) / 2, 0, options_.fy_over_height * H, (H - 1) / 2, 0, 0, 1;

  Rng rng(seed ^ 0x5EED5EED5EEDull);
  // Speed profile: v(t) = speed * g(t); g dips to 0 around each stop centre.
  std::vector<double> stop_centres;
  if (options_.stops) {
    const int count = std::max(1, n / options_.stop_every_frames);
    for (int k = 0; k < count; ++k) stop_centres.push_back((k + 0.5) * n / count / options_.fps);
  }
  const double R = options_.stop_ramp_s, D = options_.stop_duration_s;
  // Speed variety: its own generator, so that sequences rendered without it keep their paths.
  double cruise = options_.speed, jitter_amp[2] = {0, 0}, jitter_period[2] = {1, 1}, jitter_phase[2] = {0, 0};
  if (options_.speed_spread > 0 || options_.speed_jitter > 0) {
    Rng speed_rng(seed ^ 0x5BEED5BEED5Bull);
    cruise *= speed_rng.Uniform(1 - options_.speed_spread, 1 + options_.speed_spread);
    for (int k = 0; k < 2; ++k) {
      jitter_amp[k] = 0.5 * options_.speed_jitter;
      jitter_period[k] = speed_rng.Uniform(4, 12);
      jitter_phase[k] = speed_rng.Uniform(0, 2 * kPi);
    }
  }
  auto gain = [&](double t) {
    double g = 1;  // the stop profile: 0 while standing, cosine ramps around it
    for (double c : stop_centres) {
      const double a = std::abs(t - c);
      if (a <= D / 2) g = 0;
      else if (a < D / 2 + R) g = std::min(g, 0.5 * (1 - std::cos(kPi * (a - D / 2) / R)));
    }
    double j = 1;  // times the smooth speed variation (exactly 1 without speed_jitter)
    for (int k = 0; k < 2; ++k) j += jitter_amp[k] * std::sin(2 * kPi * t / jitter_period[k] + jitter_phase[k]);
    return g * j;
  };
  std::vector<double> arc(n);
  {
    const double dt = 1e-3 / options_.fps * 10;  // 1 ms at 10 Hz
    double s = 0, t = 0;
    for (int i = 0; i < n; ++i) {
      const double t_i = i / options_.fps;
      while (t < t_i - 1e-12) {
        const double h = std::min(dt, t_i - t);
        s += cruise * gain(t + 0.5 * h) * h;
        t += h;
      }
      arc[i] = s;
      timestamps_.push_back(t_i);
    }
  }
  const double s_last = arc.back();
  const double s_end = s_last + options_.max_depth * 0.6 + 40;
  const double s_begin = -40;

  std::vector<Turn> turns;
  if (options_.turns) {
    double sign = rng.Bernoulli(0.5) ? 1 : -1;
    for (double s0 = rng.Uniform(10, 30); s0 < s_end; s0 += options_.turn_spacing * rng.Uniform(0.7, 1.3)) {
      turns.push_back({s0, sign * rng.Uniform(40, 90) * kPi / 180});
      sign = -sign;
      s0 += options_.turn_length;
    }
  }
  const Path path = MakePath(s_begin, s_end, turns, options_.turn_length);

  // Small attitude oscillations as a function of arc length (a standing camera is still).
  const double ph1 = rng.Uniform(0, 2 * kPi), ph2 = rng.Uniform(0, 2 * kPi), ph3 = rng.Uniform(0, 2 * kPi);
  auto T_scene_cam_at = [&](double s) {
    double x, z, psi;
    path.Sample(s, &x, &z, &psi);
    const double pitch = 0.6 * kPi / 180 * std::sin(2 * kPi * s / 17 + ph1);
    const double roll = 0.4 * kPi / 180 * std::sin(2 * kPi * s / 23 + ph2);
    const double bob = 0.03 * std::sin(2 * kPi * s / 11 + ph3);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = RotY(psi) * RotX(pitch) * RotZ(roll);
    T.topRightCorner<3, 1>() = Eigen::Vector3d(x, -bob, z);
    return T;
  };
  T_scene_world_ = T_scene_cam_at(arc[0]);
  Eigen::Matrix4d T_world_scene = Eigen::Matrix4d::Identity();
  T_world_scene.topLeftCorner<3, 3>() = T_scene_world_.topLeftCorner<3, 3>().transpose();
  T_world_scene.topRightCorner<3, 1>() = -T_world_scene.topLeftCorner<3, 3>() * T_scene_world_.topRightCorner<3, 1>();
  for (int i = 0; i < n; ++i) T_world_cam_.push_back(T_world_scene * T_scene_cam_at(arc[i]));
  T_world_cam_[0] = Eigen::Matrix4d::Identity();

  // Façade blocks on both sides.
  const double ground_y = options_.camera_height;
  for (int side : {-1, 1}) {
    Rng side_rng(seed * 31 + (side > 0 ? 17 : 23));
    for (double s = s_begin + side_rng.Uniform(0, 5); s < s_end;) {
      const double length = side_rng.Uniform(6, 16);
      const double gap = side_rng.Bernoulli(0.25) ? side_rng.Uniform(3, 9) : side_rng.Uniform(0.3, 1.5);
      const double height = side_rng.Uniform(5, 22);
      const double depth = side_rng.Uniform(6, 12);
      const double setback = side_rng.Uniform(0.5, 4);
      double x, z, psi;
      path.Sample(s + length / 2, &x, &z, &psi);
      const double offset = options_.road_half_width + setback + depth / 2;
      Box box;
      box.center = Eigen::Vector3d(x + side * offset * std::cos(psi), ground_y - height / 2,
                                   z - side * offset * std::sin(psi));
      box.yaw = psi;
      box.half = Eigen::Vector3d(depth / 2, height / 2, length / 2);
      box.albedo = BuildingColour(side_rng);
      box.kind = 0;
      if (ClearOfPath(box, path, options_.road_half_width)) boxes_.push_back(box);
      s += length + gap;
    }
  }
  // Small boxes beside the road (parked cars, crates).
  {
    Rng box_rng(seed * 131 + 7);
    for (double s = s_begin + box_rng.Uniform(0, 8); s < s_end; s += box_rng.Uniform(6, 22)) {
      const int side = box_rng.Bernoulli(0.5) ? 1 : -1;
      const bool car = box_rng.Bernoulli(0.6);
      Box box;
      box.half = car ? Eigen::Vector3d(box_rng.Uniform(0.8, 1.0), box_rng.Uniform(0.7, 0.85), box_rng.Uniform(1.9, 2.4))
                     : Eigen::Vector3d::Constant(box_rng.Uniform(0.3, 0.7));
      const double lateral = box_rng.Uniform(2.2, options_.road_half_width + 1.0) + box.half.x();
      double x, z, psi;
      path.Sample(s, &x, &z, &psi);
      const double yaw = psi + (car ? box_rng.Uniform(-0.08, 0.08) : box_rng.Uniform(-0.8, 0.8));
      box.center = Eigen::Vector3d(x + side * lateral * std::cos(psi), ground_y - box.half.y(),
                                   z - side * lateral * std::sin(psi));
      box.yaw = yaw;
      box.albedo = SmallBoxColour(box_rng);
      box.kind = 1;
      if (ClearOfPath(box, path, 1.8)) boxes_.push_back(box);
    }
  }
}

void SynthScene::Render(int frame, cv::Mat* rgb, cv::Mat* depth) const {
  if (frame < 0 || frame >= num_frames())
    throw std::out_of_range("SynthScene::Render: frame " + std::to_string(frame) + " outside [0, " +
                            std::to_string(num_frames()) + ")");
  RenderPose(T_world_cam_[frame], rgb, depth);
}

void SynthScene::RenderPose(const Eigen::Matrix4d& T_world_cam, cv::Mat* rgb, cv::Mat* depth) const {
  const int H = options_.height, W = options_.width;
  const Eigen::Matrix4d T_scene_cam = T_scene_world_ * T_world_cam;
  const Eigen::Matrix3d R = T_scene_cam.topLeftCorner<3, 3>();
  const Eigen::Vector3d o = T_scene_cam.topRightCorner<3, 1>();
  const double fx = K_(0, 0), fy = K_(1, 1), cx = K_(0, 2), cy = K_(1, 2);
  const double f_mean = std::sqrt(fx * fy);
  const double max_depth = options_.max_depth;
  const double ground_y = options_.camera_height;

  // Cull boxes: keep those possibly within max_depth and in front; screen-space bounds when all
  // corners are in front of the camera.
  struct Candidate {
    const Box* box;
    int u0, u1, v0, v1;
  };
  std::vector<Candidate> candidates;
  const Eigen::Matrix3d R_cam_scene = R.transpose();
  for (const Box& box : boxes_) {
    const Eigen::Vector3d c_cam = R_cam_scene * (box.center - o);
    const double radius = box.half.norm();
    if (c_cam.norm() - radius > max_depth || c_cam.z() + radius < 0) continue;
    Candidate cand{&box, 0, W - 1, 0, H - 1};
    bool all_in_front = true;
    double umin = 1e30, umax = -1e30, vmin = 1e30, vmax = -1e30;
    const Eigen::Matrix3d Rb = RotY(box.yaw);
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d corner_local((k & 1 ? 1 : -1) * box.half.x(), (k & 2 ? 1 : -1) * box.half.y(),
                                         (k & 4 ? 1 : -1) * box.half.z());
      const Eigen::Vector3d p = R_cam_scene * (box.center + Rb * corner_local - o);
      if (p.z() < 0.05) {
        all_in_front = false;
        break;
      }
      const double u = fx * p.x() / p.z() + cx, v = fy * p.y() / p.z() + cy;
      umin = std::min(umin, u), umax = std::max(umax, u), vmin = std::min(vmin, v), vmax = std::max(vmax, v);
    }
    if (all_in_front) {
      if (umax < -1 || vmax < -1 || umin > W || vmin > H) continue;
      cand.u0 = std::max(0, static_cast<int>(std::floor(umin)) - 1);
      cand.u1 = std::min(W - 1, static_cast<int>(std::ceil(umax)) + 1);
      cand.v0 = std::max(0, static_cast<int>(std::floor(vmin)) - 1);
      cand.v1 = std::min(H - 1, static_cast<int>(std::ceil(vmax)) + 1);
    }
    candidates.push_back(cand);
  }

  cv::Mat image(H, W, CV_8UC3), z_map(H, W, CV_32F);
  const Eigen::Vector3d light = Eigen::Vector3d(0.35, -0.85, 0.4).normalized();  // towards the light
  const Eigen::Vector3d sky(0.62, 0.75, 0.92);
  const uint64_t tex_seed = SplitMix64(seed_ + 0xC0FFEE);

#pragma omp parallel for schedule(dynamic, 4)
  for (int v = 0; v < H; ++v) {
    auto* row = image.ptr<cv::Vec3b>(v);
    auto* zrow = z_map.ptr<float>(v);
    for (int u = 0; u < W; ++u) {
      const Eigen::Vector3d d_cam((u - cx) / fx, (v - cy) / fy, 1.0);
      const Eigen::Vector3d d = R * d_cam;  // scene direction; the ray parameter equals camera z
      double t_best = max_depth;
      Eigen::Vector3d n_best;
      const Box* hit_box = nullptr;
      bool hit = false;
      if (d.y() > 1e-9) {
        const double t = (ground_y - o.y()) / d.y();
        if (t > 0 && t < t_best) {
          t_best = t;
          n_best = Eigen::Vector3d(0, -1, 0);
          hit = true;
        }
      }
      for (const Candidate& c : candidates) {
        if (u < c.u0 || u > c.u1 || v < c.v0 || v > c.v1) continue;
        double t;
        Eigen::Vector3d n;
        if (IntersectBox(*c.box, o, d, &t, &n) && t < t_best) {
          t_best = t, n_best = n, hit_box = c.box, hit = true;
        }
      }
      if (!hit) {
        zrow[u] = 0;
        row[u] = cv::Vec3b(static_cast<uchar>(std::lround(255 * sky[0])), static_cast<uchar>(std::lround(255 * sky[1])),
                           static_cast<uchar>(std::lround(255 * sky[2])));
        continue;
      }
      const Eigen::Vector3d p = o + t_best * d;
      const double cos_incidence = std::max(std::abs(n_best.dot(d.normalized())), 0.05);
      const double footprint = t_best / f_mean / std::sqrt(cos_incidence);
      Eigen::Vector3d albedo;
      if (!hit_box) {  // ground: grey asphalt with speckle and slow tint
        const double lum = Fbm(p, 2.0, 7, 0.78, footprint, tex_seed);
        const double tint = Fbm(p, 6.0, 2, 0.5, footprint, tex_seed + 101);
        albedo = Eigen::Vector3d(0.42, 0.41, 0.40) * (0.35 + 1.3 * lum) +
                 Eigen::Vector3d(0.06, 0.03, -0.04) * (tint - 0.5) * 2;
      } else {
        const Box& b = *hit_box;
        const uint64_t box_seed = tex_seed + 1000003ull * static_cast<uint64_t>(&b - boxes_.data() + 1);
        const double lum = Fbm(p, b.kind == 0 ? 3.0 : 1.0, 6, 0.7, footprint, box_seed);
        albedo = b.albedo * (0.45 + 1.1 * lum);
        if (b.kind == 0 && std::abs(n_best.y()) < 0.5) {
          // Face coordinates: horizontal along the face, vertical from the ground up.
          const Eigen::Vector3d q = RotY(b.yaw).transpose() * (p - b.center);
          const double a = std::abs(n_best.dot(RotY(b.yaw).col(0))) > 0.5 ? q.z() + b.half.z() : q.x() + b.half.x();
          const double height_above_ground = ground_y - p.y();
          const double m = WindowMask(a, height_above_ground, footprint);
          const Eigen::Vector3d glass = Eigen::Vector3d(0.16, 0.21, 0.28) * (0.6 + 0.8 * lum);
          albedo = albedo * (1 - m) + glass * m;
        }
      }
      const double shade = 0.45 + 0.55 * std::max(0.0, n_best.dot(light));
      const Eigen::Vector3d colour = (albedo * shade).cwiseMax(0.0).cwiseMin(1.0);
      row[u] = cv::Vec3b(static_cast<uchar>(std::lround(255 * colour[0])), static_cast<uchar>(std::lround(255 * colour[1])),
                         static_cast<uchar>(std::lround(255 * colour[2])));
      zrow[u] = static_cast<float>(t_best);
    }
  }
  if (rgb) *rgb = image;
  if (depth) *depth = z_map;
}

cv::Mat DepthToUint16(const cv::Mat& depth_m) {
  if (depth_m.type() != CV_32F) throw std::invalid_argument("DepthToUint16: expected a CV_32F depth map");
  cv::Mat out(depth_m.size(), CV_16U);
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* in = depth_m.ptr<float>(v);
    auto* o = out.ptr<uint16_t>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      const double z = in[u];
      o[u] = (z > 0 && std::isfinite(z)) ? static_cast<uint16_t>(std::clamp(std::lround(z * 256.0), 1l, 65535l)) : 0;
    }
  }
  return out;
}

nlohmann::json SynthOptionsJson(const SynthOptions& o) {
  nlohmann::json j;
  j["generator"] = "rdvo synth";
  j["frames"] = o.frames;
  j["height"] = o.height;
  j["width"] = o.width;
  j["seed"] = o.seed;
  j["sequences"] = o.sequences;
  j["speed"] = o.speed;
  j["speed_spread"] = o.speed_spread;
  j["speed_jitter"] = o.speed_jitter;
  j["fps"] = o.fps;
  j["stops"] = o.stops;
  j["stop_every_frames"] = o.stop_every_frames;
  j["stop_ramp_s"] = o.stop_ramp_s;
  j["stop_duration_s"] = o.stop_duration_s;
  j["turns"] = o.turns;
  j["turn_length"] = o.turn_length;
  j["turn_spacing"] = o.turn_spacing;
  j["fx_over_width"] = o.fx_over_width;
  j["fy_over_height"] = o.fy_over_height;
  j["camera_height"] = o.camera_height;
  j["road_half_width"] = o.road_half_width;
  j["stereo_baseline"] = o.stereo_baseline;
  j["max_depth"] = o.max_depth;
  j["png_compression"] = o.png_compression;
  return j;
}

void SynthesiseScene(const SynthOptions& options, const std::string& out_dir) {
  options.Check();
  const fs::path root(out_dir);
  std::error_code ec;
  fs::create_directories(root / "poses", ec);
  if (ec) throw std::runtime_error("synth: cannot create " + (root / "poses").string() + ": " + ec.message());
  for (int k = 0; k < options.sequences; ++k) {
    char name[16];
    std::snprintf(name, sizeof(name), "%02d", k);
    const fs::path seq = root / "sequences" / name;
    for (const char* sub : {"image_2", "depth"}) {
      fs::create_directories(seq / sub, ec);
      if (ec) throw std::runtime_error("synth: cannot create " + (seq / sub).string() + ": " + ec.message());
    }
    const SynthScene scene(options, options.seed + static_cast<uint64_t>(k));
    // Frames are independent (Render is thread-safe): `jobs` threads take frames i = j, j + jobs, ...
    // Each writes its own files, so the output does not depend on the thread count.
    std::vector<std::string> errors(options.jobs);
    auto render = [&](int j) {
      try {
        for (int i = j; i < scene.num_frames(); i += options.jobs) {
          cv::Mat rgb, depth, bgr;
          scene.Render(i, &rgb, &depth);
          cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
          char file[32];
          std::snprintf(file, sizeof(file), "%06d.png", i);
          WritePngAtomic(seq / "image_2" / file, bgr, options.png_compression);
          WritePngAtomic(seq / "depth" / file, DepthToUint16(depth), options.png_compression);
        }
      } catch (const std::exception& e) {
        errors[j] = e.what();
      }
    };
    std::vector<std::thread> pool;
    for (int j = 1; j < options.jobs; ++j) pool.emplace_back(render, j);
    render(0);
    for (auto& t : pool) t.join();
    for (const auto& e : errors)
      if (!e.empty()) throw std::runtime_error(e);
    const Eigen::Matrix3d& K = scene.K();
    const double b = -K(0, 0) * options.stereo_baseline;
    WriteTextAtomic(seq / "calib.txt", FormatP("P0", K, 0) + FormatP("P1", K, b) + FormatP("P2", K, 0) + FormatP("P3", K, b));
    std::string times, poses;
    char buf[512];
    for (int i = 0; i < scene.num_frames(); ++i) {
      std::snprintf(buf, sizeof(buf), "%.6e\n", scene.timestamps()[i]);
      times += buf;
      const Eigen::Matrix4d& T = scene.T_world_cam()[i];
      std::snprintf(buf, sizeof(buf), "%.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e\n", T(0, 0),
                    T(0, 1), T(0, 2), T(0, 3), T(1, 0), T(1, 1), T(1, 2), T(1, 3), T(2, 0), T(2, 1), T(2, 2), T(2, 3));
      poses += buf;
    }
    WriteTextAtomic(seq / "times.txt", times);
    WriteTextAtomic(root / "poses" / (std::string(name) + ".txt"), poses);
  }
  WriteTextAtomic(root / "synth.json", SynthOptionsJson(options).dump(2) + "\n");
}

}  // namespace rdvo::preprocess
