// Streaming inference: frames of any length through DepthNet + PoseNet carrying both nets' ConvLSTM states
// (model::SequenceRunner / ContextRunner), resized to the checkpoint's input size. Writes depth PNG16 (metres * 256),
// colour-mapped previews, optional float32 .npy, and the trajectory chained from the pose net's
// P_{t->t-1} = T_{t-1}_t:  T_world_cam[t] = T_world_cam[t-1] * T_{t-1}_t,  T_world_cam[0] = I.
// With reset_every = N the states restart every N frames (window-size ablation); the first frame after a
// reset has no previous view, so its relative pose is identity (the chain continues from the last pose).
// With context = N >= 2 every frame's depth and pose come from fresh states run over the last N frames
// (model::ContextRunner: N network steps per frame, batched): the nets see what their training windows
// showed them, however long the video. 0 = unbounded (the paper's streaming; one step per frame).
#pragma once

#include <opencv2/core/mat.hpp>
#include <torch/types.h>

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "model/checkpoint.h"
#include "model/precision.h"
#include "model/sequence.h"

namespace rdvo::eval {

struct InputFrame {
  cv::Mat rgb;                      // CV_8UC3, RGB order, source resolution
  std::string name;                 // output file stem (source stem for image folders, else %06d)
  std::optional<double> timestamp;  // seconds, when the source knows it
};

// Image folder (sorted *.png / *.jpg), video file (cv::VideoCapture) or HDF5 shard (*.h5 / *.hdf5: one drive).
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual bool Next(InputFrame* frame) = 0;
  // Intrinsics at the source resolution, when the source carries them (shards).
  virtual std::optional<Eigen::Matrix3d> K() const { return std::nullopt; }
  // The frame rate, when the source states one (videos).
  virtual std::optional<double> FramesPerSecond() const { return std::nullopt; }
};

// Without --calib (and a source without K): the camera is assumed to have this horizontal field of view,
// KITTI's colour cameras' (2 atan(1242 / 2 / 721.5) = 81.4 degrees), the camera rdvo's presets are
// trained for (monodepth2 likewise assumes its KITTI intrinsics on any video).
constexpr double kDefaultFovDeg = 81.4;
// K at (width, height) for a horizontal field of view: square pixels, principal point at the centre
// ((W - 1) / 2, (H - 1) / 2: pixel centres at integers), fx = fy = (W / 2) / tan(fov / 2).
Eigen::Matrix3d IntrinsicsFromFov(double fov_deg, int width, int height);
// The frame-dropping rule for a source at `fps` (0 = unknown): --every N when N >= 1, else (auto) every
// round(fps / 10)-th frame when fps > 15 (KITTI's 10 fps is what the nets are trained on), else 1.
int FrameStride(int every, double fps);
// Throws std::runtime_error naming the path when it does not exist, cannot be opened or holds no frames.
std::unique_ptr<FrameSource> OpenFrameSource(const std::string& input, int shard_drive = 0);

// Reads a calibration file: a 3x3 K (9 numbers) or a 3x4 projection P (12 numbers), optionally prefixed by a
// "KEY:" label, from the first line holding one of them (KITTI calib.txt P0, calib_cam_to_cam P_rect_02).
Eigen::Matrix3d ReadCalibration(const std::string& path);
// K at (width, height) -> K at (new_width, new_height), pixel centres at integers (see geometry/camera.h).
Eigen::Matrix3d ScaleIntrinsics(const Eigen::Matrix3d& K, int width, int height, int new_width, int new_height);

// RGB CV_8UC3 (any size) -> [1, 3, height, width] float in [0, 1] (bilinear resize).
torch::Tensor FrameToTensor(const cv::Mat& rgb, int height, int width);
// An image file as 8-bit RGB (grayscale replicated); throws "<path>: cannot decode image".
cv::Mat ReadRgbImage(const std::string& path);

class StreamingInference {
 public:
  // K_net: intrinsics at the network resolution. The config's pose refinement (pose_refine_iterations)
  // needs them; without them the pose net's poses are used as they are.
  StreamingInference(model::DepthNet depth, model::PoseNet pose, const model::ModelConfig& config,
                     int reset_every = 0, std::optional<Eigen::Matrix3d> K_net = std::nullopt, int context = 0);

  struct Result {
    torch::Tensor inv_depth;      // [1, 1, H, W] at the network resolution
    torch::Tensor pose_vec;       // [1, 6] P_{t->t-1}
    Eigen::Matrix4d T_prev_cur;   // T_{t-1}_t (refined when the config asks for it and K is known)
    Eigen::Matrix4d T_prev_cur_net;  // the pose net's own T_{t-1}_t (= T_prev_cur when not refined)
    Eigen::Matrix4d T_world_cam;  // chained
    bool refined = false;
  };
  // frame [1, 3, H, W] at the network resolution.
  Result Step(const torch::Tensor& frame);
  int64_t frames() const { return frames_; }

 private:
  model::ModelConfig config_;
  model::ContextRunner runner_;
  int reset_every_ = 0;
  int64_t frames_ = 0;
  torch::Tensor K_tensor_;    // [1, 3, 3] float, K at the network resolution; undefined = no refinement
  torch::Tensor prev_frame_;
  Eigen::Matrix4d T_world_cam_ = Eigen::Matrix4d::Identity();
};

struct InferOptions {
  std::string checkpoint;  // model checkpoint directory
  std::string input;       // image folder | video | shard
  std::string out;         // output folder (created)
  std::string calib;       // optional K / P file for the source resolution
  int reset_every = 0;     // 0 = never
  int context = 0;         // frames of context per output frame (0 = unbounded streaming; else >= 2)
  bool write_npy = false;
  bool write_preview = true;
  int64_t max_frames = 0;  // 0 = all
  int shard_drive = 0;
  double fov_deg = 0;      // > 0: K from this horizontal field of view (no --calib); 0 = calib, source or default
  int every = 0;           // keep every N-th source frame; 0 = auto (FrameStride)
  // > 0: metric scale from the ground plane (geometry/ground_plane.h) for a camera this many metres above
  // the road; depth PNGs and the trajectory are then metric, and out/scale.txt lists every frame's scale.
  double camera_height = 0;
  int scale_window = 10;   // frames of the causal median of the per-frame scales
  double ground_min_inlier_ratio = 0.3;  // a plane fit counts when it holds this share of the region's points
  model::Precision precision = model::Precision::kFp32;  // the nets' (model/precision.h); in infer.json

  void Check() const;
};

struct InferSummary {
  int64_t frames = 0;
  double seconds = 0, frames_per_second = 0;
  std::vector<std::string> names;
  std::vector<Eigen::Matrix4d> T_world_cam;
  std::vector<double> timestamps;
  std::vector<double> scales;  // the metric scale applied to each output frame (1 without camera_height)
};

// Writes out/depth/<name>.png, out/preview/<name>.png, [out/npy/<name>.npy (float32 metres)],
// out/poses_kitti.txt, out/poses_tum.txt, out/calib.txt (K at the network resolution, when known) and
// out/infer.json (config, frames, fps).
InferSummary RunInference(const InferOptions& options);

}  // namespace rdvo::eval
