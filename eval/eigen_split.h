// Eigen-split depth evaluation of a checkpoint on KITTI raw (the paper's depth table and window ablation).
//
// Split list: eigen_test_files.txt style, one test frame per line "<date>/<drive> <frame> <l|r>"
// (l = image_02, r = image_03; the frame may be zero-padded or not). Blank lines are ignored.
//
// Ground truth of a test frame, at the camera's rectified size S_rect_0X of calib_cam_to_cam.txt:
//   1. <drive>/velodyne_points/data/<frame>.bin present: the preprocessing code's LiDAR projection
//      (preprocess::ReadKittiRawCalib + ProjectLidarToDepth: camera <- rectified cam0 <- cam0 <- velo,
//      pixel = round(K p / z), z > 1e-3 m, nearest point wins);
//   2. else <drive>/proj_depth/velodyne/image_0X/<frame>.npz (PackNet-SfM's projected LiDAR, array
//      `velodyne_depth`), which must have that size.
//   This differs slightly from monodepth2's export_gt_depth.py, which rounds pixel coordinates and then
//   subtracts 1 (a MATLAB-origin shift of one pixel left and up) and stores P_rect's third row (z plus
//   P_rect[2,3] = ~3 mm for camera 02) as depth; rdvo keeps its own pixel-centre convention (README).
//
// Windows: window w of a test frame f is the frames f-w+1 .. f of its drive (raw consecutive frames, no
// keyframe selection), fed in time order to a freshly reset streaming model; the prediction at f is
// scored. "all" (w = 0 here) is every frame of the drive up to f. Frames that do not exist on disk end
// the window: it starts right after the last missing frame before f (and at frame 0 at the drive's
// start), so the net always sees consecutive frames; such windows are counted as truncated and reported.
// Single-view = window 1 (the net sees only the test frame, fresh state); multi-view = window 10 (the test
// frame is the 10th frame).
//
// A line whose test image or ground truth does not exist is an error naming the list's file:line and the
// missing file; with skip_missing it is skipped instead and counted (listed in the result).
#pragma once

#include <Eigen/Core>

#include <opencv2/core/mat.hpp>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "eval/depth_metrics.h"
#include "model/precision.h"

namespace rdvo::eval {

struct EigenSplitLine {
  std::string drive;   // "2011_09_26/2011_09_26_drive_0002_sync"
  int64_t frame = 0;   // frame index in the drive
  int camera = 2;      // 2 (l) or 3 (r)
  int line = 0;        // 1-based line number in the list
};

// Throws std::runtime_error "<file>:<line>: ..." for malformed lines and "<file>: ..." when the file is
// missing or holds no test frame.
std::vector<EigenSplitLine> ReadEigenSplitFile(const std::string& path);

// <root>/<drive>/image_0X/data/<frame %010d>.png
std::string EigenImagePath(const std::string& kitti_raw, const EigenSplitLine& line, int64_t frame);

enum class EigenGtSource { kVelodyne, kNpz };
std::string ToString(EigenGtSource source);

struct EigenGroundTruth {
  cv::Mat depth;  // CV_32F metres, 0 = no LiDAR return, at S_rect_0X
  EigenGtSource source = EigenGtSource::kVelodyne;
  std::string path;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // the rectified camera's, at S_rect_0X
};
// Throws std::runtime_error naming `where` (list file:line) and the missing or malformed file.
EigenGroundTruth LoadEigenGroundTruth(const std::string& kitti_raw, const EigenSplitLine& line,
                                      const std::string& where);

// "1,3,5,10,20,all" -> {1, 3, 5, 10, 20, 0} (0 = all). Throws on non-positive, unparsable or repeated
// entries and on an empty list.
std::vector<int> ParseWindowList(const std::string& text);
std::string WindowName(int window);  // "1", "10", "all"

// Frames of window `window` (0 = all) ending at line.frame that exist on disk, in time order
// (see the header comment). `exists` tells whether a frame's image exists (defaults to the file system).
std::vector<int64_t> WindowFrames(const std::string& kitti_raw, const EigenSplitLine& line, int window,
                                  const std::function<bool(int64_t)>& exists = {});

// A streaming depth model: Reset() starts a new sequence, Step() feeds the next frame (RGB CV_8UC3 at the
// source resolution) and returns the depth (CV_32F metres, any size) predicted for it.
class DepthStreamPredictor {
 public:
  virtual ~DepthStreamPredictor() = default;
  virtual void Reset() = 0;
  virtual cv::Mat Step(const cv::Mat& rgb) = 0;
};
using DepthPredictorFactory = std::function<std::unique_ptr<DepthStreamPredictor>()>;

struct EigenEvalOptions {
  std::string split_file;            // eigen_test_files.txt-style list
  std::string kitti_raw;             // KITTI raw root
  std::vector<int> windows = {1, 10};
  DepthEvalOptions depth;            // crop, depth range, median scaling
  bool skip_missing = false;
  int64_t max_lines = 0;             // 0 = all (for quick looks)
  // > 0: instead of median scaling with the ground truth (which a user does not have), every prediction
  // is scaled by the ground plane of its own depth (geometry/ground_plane.h) for a camera this many
  // metres above the road (KITTI: 1.65); a failed fit uses the median of the window's earlier scales
  // (1 before any). Excludes depth.median_scaling.
  double camera_height = 0;

  void Check() const;
};

struct EigenWindowResult {
  int window = 1;                    // 0 = all
  DepthSummary summary;
  int64_t truncated = 0;             // windows with fewer frames than asked (drive start / missing on disk)
  double mean_frames = 0;            // frames the net saw per window, averaged over test frames
  int64_t min_frames = 0, max_frames = 0;
  // With camera_height: per test image, the ground-plane scale s and what median scaling with the
  // ground truth would have applied (s_gt); the scale error is |s / s_gt - 1|.
  std::vector<double> ground_scales, gt_median_scales;
  int64_t ground_fits_failed = 0;
};

struct EigenEvalResult {
  std::string split_file;
  int64_t num_lines = 0, num_evaluated = 0;
  std::vector<std::string> skipped;  // "file:line: <reason>", one per skipped line
  int64_t gt_velodyne = 0, gt_npz = 0;
  int64_t frames_run = 0;            // network steps over all windows
  double seconds = 0;
  std::vector<EigenWindowResult> windows;  // in the order of options.windows
};

// Runs the windows of every test frame through predictors made by `make_predictor` (one for the finite
// windows, reset per window, and one for "all", which continues a drive's stream from test frame to test
// frame when the next one lies later on the same run of frames — the same result as a fresh stream).
EigenEvalResult EvaluateEigenSplit(const EigenEvalOptions& options, const DepthPredictorFactory& make_predictor);

// With camera_height: |s / s_gt - 1| over a window's test images (mean and median); throws without scales.
struct GroundScaleError {
  double mean = 0, median = 0;
};
GroundScaleError GroundPlaneScaleError(const EigenWindowResult& w);

// Loads a checkpoint (model/checkpoint.h) once; each predictor made streams it through
// eval::StreamingInference (both nets, LSTM states carried; depth = 1 / inverse depth at the network size).
DepthPredictorFactory CheckpointPredictorFactory(const std::string& checkpoint,
                                                 model::Precision precision = model::Precision::kFp32);
// config.json's "train"."mode" ("supervised" | "unsupervised") of a checkpoint, "" when not recorded.
std::string CheckpointTrainMode(const std::string& checkpoint);

// Text report: single-view and multi-view sections when the windows are exactly {1, 10}; otherwise the
// window-size ablation table (one row per window). Truncation and skipped lines are stated.
std::string FormatEigenReport(const EigenEvalResult& result, const DepthEvalOptions& options);
nlohmann::json ToJson(const EigenEvalResult& result, bool with_images = false);

}  // namespace rdvo::eval
