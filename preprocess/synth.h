// Synthetic driving scenes with exact depth and poses (`rdvo synth`), rdvo's embedded dataset.
//
// The scene (all lengths in metres, "scene" frame = KITTI camera axes: x right, y DOWN, z forward;
// the ground is the plane y = camera_height, the camera drives in the plane y = 0):
//  - a path in the x-z plane parameterised by arc length s: straight, or (turns = true) with smooth
//    turns of +-40..90 deg spread over turn_length metres (curvature ramps as 1 - cos, so the heading is
//    C^1), alternating left/right at seeded positions;
//  - a speed profile v(t): constant `speed` (m/s), or (stops = true) one stop per `stop_every_frames`
//    frames: a cosine deceleration over stop_ramp_s, standing still for stop_duration_s, a cosine
//    acceleration back; the camera also pitches/rolls by < 1 deg and bobs by a few cm as a function
//    of s (so a standing camera is exactly still);
//  - an infinite ground plane (asphalt-like value noise), façade blocks on both sides of the road
//    (boxes aligned with the local path tangent, 6-16 m long, 5-22 m high, with a window grid), and
//    small boxes ("cars", "bins") beside the road; every box rests on the ground and is kept clear of
//    the path (no box within road_half_width of the path).
//  - Shading is view-independent: Lambertian albedo (3D value noise evaluated at the surface point,
//    several octaves from 4 m down to 5 cm) times ambient + diffuse of one fixed directional light;
//    no specular term, no shadows. Octaves finer than ~3 pixels are replaced by their mean (a
//    mip-map-like pre-filter by the pixel footprint), so far textures do not alias.
//  - Sky (no hit within max_depth) has depth 0 and a flat colour.
// Depth is the z coordinate in the camera frame (not the ray length), exact up to float rounding;
// the PNG stores round(256 Z) as uint16 (so Z <= 255.99 m; max_depth is capped accordingly).
// Pixel (u, v) = (column, row) with the origin at the top-left pixel's centre: the ray of pixel
// (u, v) is K^-1 (u, v, 1).
//
// Output layout (KITTI odometry; sequence k = "00", "01", ... rendered with seed + k):
//   DIR/sequences/NN/image_2/000000.png ...  RGB PNG (8 bit)
//   DIR/sequences/NN/depth/000000.png ...    uint16 PNG, metres * 256, 0 = sky / no hit
//   DIR/sequences/NN/calib.txt               P0..P3 (KITTI keys); P0 = P2 = [K | 0], P1 = P3 = [K | -fx b]
//   DIR/sequences/NN/times.txt               one timestamp (s) per frame
//   DIR/poses/NN.txt                         KITTI 12 floats per line, T_world_cam (frame 0 = identity)
//   DIR/synth.json                           the options used
// Every file is written to a temporary name and renamed.
#pragma once

#include <Eigen/Core>
#include <Eigen/StdVector>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace rdvo::preprocess {

struct SynthOptions {
  int frames = 100;
  int height = 128;
  int width = 416;
  uint64_t seed = 0;
  int sequences = 1;           // sequences NN = 00 .. sequences-1, seed + k each
  double speed = 10.0;         // m/s when driving (the mean cruise speed, see speed_spread)
  // Speed variety (0 = every sequence drives at exactly `speed`): each sequence's cruise speed is
  // speed * U(1 - speed_spread, 1 + speed_spread) (seeded), and within a sequence the speed varies
  // smoothly by +-speed_jitter (relative) as a sum of two seeded sinusoids with periods of 4-12 s.
  double speed_spread = 0.0;   // in [0, 1)
  double speed_jitter = 0.0;   // in [0, 1)
  double fps = 10.0;           // frames per second
  bool stops = false;          // stand still once per stop_every_frames
  int stop_every_frames = 100; // the stop is centred in each block of this many frames
  double stop_ramp_s = 1.5;    // deceleration (and acceleration) duration
  double stop_duration_s = 1.0;
  bool turns = false;
  double turn_length = 50.0;   // arc length of one turn (m)
  double turn_spacing = 70.0;  // mean arc length between the starts of turns (m)
  // Intrinsics as fractions of the image size (KITTI-like at 128 x 416: fx ~ 241, fy ~ 246).
  double fx_over_width = 0.58;
  double fy_over_height = 1.92;
  double camera_height = 1.65;  // above the ground
  double road_half_width = 5.0; // no box within this distance of the path
  double stereo_baseline = 0.54;  // only used for P1/P3 in calib.txt
  double max_depth = 200.0;       // farther hits are sky (depth 0)
  int png_compression = 1;        // cv::IMWRITE_PNG_COMPRESSION (0..9)
  int jobs = 1;                   // rendering threads (the output does not depend on it)

  void Check() const;  // throws std::invalid_argument naming the bad field
};

// Renders one sequence (one seed) frame by frame; Render is thread-safe and deterministic.
class SynthScene {
 public:
  // seed selects the path, the scene and the textures (the options' seed/sequences are ignored).
  SynthScene(const SynthOptions& options, uint64_t seed);

  int num_frames() const { return static_cast<int>(T_world_cam_.size()); }
  const Eigen::Matrix3d& K() const { return K_; }
  // Camera-to-world pose of each frame; world = camera of frame 0 (T_world_cam[0] = identity).
  const std::vector<Eigen::Matrix4d, Eigen::aligned_allocator<Eigen::Matrix4d>>& T_world_cam() const {
    return T_world_cam_;
  }
  const std::vector<double>& timestamps() const { return timestamps_; }

  // rgb: CV_8UC3 in RGB order; depth: CV_32F metres (z in the camera frame), 0 = sky. Either may be null.
  void Render(int frame, cv::Mat* rgb, cv::Mat* depth) const;
  // Renders an arbitrary camera-to-world pose (world = frame 0's camera), e.g. for tests.
  void RenderPose(const Eigen::Matrix4d& T_world_cam, cv::Mat* rgb, cv::Mat* depth) const;

  // An oriented box resting on the ground (yaw about the scene's y axis), for tests and inspection.
  struct Box {
    Eigen::Vector3d center = Eigen::Vector3d::Zero();  // scene frame
    double yaw = 0;                                    // box x axis = (cos yaw, 0, -sin yaw)
    Eigen::Vector3d half = Eigen::Vector3d::Ones();    // half extents along the box axes
    Eigen::Vector3d albedo = Eigen::Vector3d::Constant(0.5);
    int kind = 0;                                      // 0 building (windows), 1 small box
  };
  const std::vector<Box>& boxes() const { return boxes_; }

 private:
  SynthOptions options_;
  uint64_t seed_ = 0;
  Eigen::Matrix3d K_;
  Eigen::Matrix4d T_scene_world_;  // scene frame <- world (frame 0 camera)
  std::vector<Eigen::Matrix4d, Eigen::aligned_allocator<Eigen::Matrix4d>> T_world_cam_;
  std::vector<double> timestamps_;
  std::vector<Box> boxes_;
};

// Converts a CV_32F depth map (metres, 0 = none) to the uint16 PNG convention (round(256 Z), 0 = none).
cv::Mat DepthToUint16(const cv::Mat& depth_m);

// Every option that changes the output (what synth.json holds).
nlohmann::json SynthOptionsJson(const SynthOptions& options);

// Writes options.sequences sequences in the KITTI odometry layout under out_dir (see the header
// comment); creates out_dir. Throws std::runtime_error naming the file on I/O failure.
void SynthesiseScene(const SynthOptions& options, const std::string& out_dir);

}  // namespace rdvo::preprocess
