// Exact synthetic scenes for the training tests: a textured corridor (ground plane, two walls, far
// wall) seen by a camera moving forward, rendered analytically (ray-plane intersection), so depth
// and poses are exact. Test-only (rdvo_train_testing).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "train/trainer.h"

namespace rdvo::train::testing {

struct SceneOptions {
  int height = 32;
  int width = 104;
  int frames = 3;
  double speed = 0.6;        // metres per frame along the optical axis
  double half_width = 3.0;   // walls at x = +-half_width
  double cam_height = 1.5;   // ground at y = +cam_height (camera y points down)
  double far = 30.0;         // far wall at z = far (relative to the first camera)
  void Check() const;
};

struct SceneWindow {
  torch::Tensor images;       // [N, 3, H, W] float in [0, 1]
  torch::Tensor depth;        // [N, 1, H, W] float metres (all valid)
  torch::Tensor K;            // [3, 3] float
  torch::Tensor T_world_cam;  // [N, 4, 4] double
  torch::Tensor P_rel;        // [N, 4, 4] float, P_rel[t] = T_{t-1}_t (identity at t = 0)
};

// The texture phases, lateral offset and yaw of the window come from `seed`.
SceneWindow RenderSceneWindow(const SceneOptions& options, uint64_t seed);

// `count` windows rendered with seeds first_seed, first_seed + 1, ... as trainer windows (with depth).
std::vector<TrainWindow> SceneWindows(const SceneOptions& options, int count, uint64_t first_seed);

// Real KITTI odometry frames (grey PNGs of shared/data/kitti_odom_seq/<seq>/image_l, calib.txt P0)
// resized to width x height, grey replicated to 3 channels: windows of `frames` consecutive frames
// starting at first_frame, first_frame + stride, ... (no depth).
std::vector<TrainWindow> KittiOdomWindows(const std::string& sequence_dir, int count, int frames, int first_frame,
                                          int stride, int height, int width);

}  // namespace rdvo::train::testing
