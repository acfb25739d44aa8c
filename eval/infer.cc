#include "eval/infer.h"

#include <glog/logging.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <cstring>
#include <stdexcept>

#include "common/atomic_file.h"
#include "eval/depth_metrics.h"
#include "eval/depth_preview.h"
#include "eval/npy.h"
#include "geometry/direct_align.h"
#include "eval/metric_scale.h"
#include "geometry/pose_io.h"
#include "geometry/se3.h"
#include "preprocess/area_resize.h"
#include "preprocess/shard.h"

namespace rdvo::eval {
namespace fs = std::filesystem;
namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string IndexName(int64_t i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06lld", static_cast<long long>(i));
  return buf;
}

// KITTI raw "2011-09-26 13:02:25.964389445" -> seconds of the day; a plain number -> itself.
std::optional<double> ParseTimestamp(const std::string& line) {
  int y, mo, d, h, mi;
  double s;
  if (std::sscanf(line.c_str(), "%d-%d-%d %d:%d:%lf", &y, &mo, &d, &h, &mi, &s) == 6) return h * 3600.0 + mi * 60.0 + s;
  char* end = nullptr;
  const double v = std::strtod(line.c_str(), &end);
  if (end != line.c_str() && std::isfinite(v)) return v;
  return std::nullopt;
}

class FolderSource : public FrameSource {
 public:
  explicit FolderSource(const fs::path& dir) {
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string ext = Lower(e.path().extension().string());
      if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) files_.push_back(e.path());
    }
    std::sort(files_.begin(), files_.end());
    if (files_.empty()) throw std::runtime_error(dir.string() + ": no .png/.jpg images in the input folder");
    // KITTI raw keeps image_02/timestamps.txt beside image_02/data/.
    for (const fs::path& t : {dir / "timestamps.txt", dir.parent_path() / "timestamps.txt"}) {
      if (!fs::is_regular_file(t)) continue;
      std::ifstream in(t);
      std::string line;
      std::vector<double> ts;
      while (std::getline(in, line))
        if (auto v = ParseTimestamp(line)) ts.push_back(*v);
      // Frames are named by their index in KITTI raw (0000000042.png): look them up by that index.
      bool ok = true;
      for (const auto& f : files_) {
        char* end = nullptr;
        const std::string stem = f.stem().string();
        const long idx = std::strtol(stem.c_str(), &end, 10);
        if (*end != '\0' || idx < 0 || idx >= static_cast<long>(ts.size())) {
          ok = false;
          break;
        }
        timestamps_.push_back(ts[idx]);
      }
      if (!ok) timestamps_.clear();
      break;
    }
  }
  bool Next(InputFrame* frame) override {
    if (next_ >= files_.size()) return false;
    const fs::path& p = files_[next_];
    frame->rgb = ReadRgbImage(p.string());
    frame->name = p.stem().string();
    frame->timestamp = timestamps_.empty() ? std::nullopt : std::optional<double>(timestamps_[next_]);
    ++next_;
    return true;
  }

 private:
  std::vector<fs::path> files_;
  std::vector<double> timestamps_;
  size_t next_ = 0;
};

class VideoSource : public FrameSource {
 public:
  explicit VideoSource(const std::string& path) : path_(path), cap_(path) {
    if (!cap_.isOpened()) throw std::runtime_error(path + ": cannot open video (cv::VideoCapture)");
  }
  bool Next(InputFrame* frame) override {
    cv::Mat bgr;
    if (!cap_.read(bgr) || bgr.empty()) {
      if (index_ == 0) throw std::runtime_error(path_ + ": video has no frames");
      return false;
    }
    if (bgr.channels() == 1) cv::cvtColor(bgr, bgr, cv::COLOR_GRAY2BGR);
    cv::cvtColor(bgr, frame->rgb, cv::COLOR_BGR2RGB);
    frame->name = IndexName(index_);
    const double ms = cap_.get(cv::CAP_PROP_POS_MSEC);
    frame->timestamp = (std::isfinite(ms) && (ms > 0 || index_ == 0)) ? std::optional<double>(ms / 1000.0) : std::nullopt;
    ++index_;
    return true;
  }
  std::optional<double> FramesPerSecond() const override {
    const double fps = cap_.get(cv::CAP_PROP_FPS);
    return std::isfinite(fps) && fps > 0 ? std::optional<double>(fps) : std::nullopt;
  }

 private:
  std::string path_;
  mutable cv::VideoCapture cap_;
  int64_t index_ = 0;
};

class ShardSource : public FrameSource {
 public:
  ShardSource(const std::string& path, int drive) : reader_(path), drive_(drive) {
    if (drive < 0 || drive >= static_cast<int>(reader_.drives().size()))
      throw std::runtime_error(path + ": drive " + std::to_string(drive) + " does not exist (shard has " +
                               std::to_string(reader_.drives().size()) + ")");
    if (reader_.drives()[drive].source_index.empty()) throw std::runtime_error(path + ": drive has no frames");
  }
  bool Next(InputFrame* frame) override {
    const auto& d = reader_.drives()[drive_];
    if (next_ >= static_cast<int64_t>(d.source_index.size())) return false;
    frame->rgb = reader_.ReadImage(drive_, next_);
    frame->name = IndexName(d.source_index[next_]);
    frame->timestamp = next_ < static_cast<int64_t>(d.timestamps.size())
                           ? std::optional<double>(d.timestamps[next_])
                           : std::nullopt;
    ++next_;
    return true;
  }
  std::optional<Eigen::Matrix3d> K() const override { return reader_.drives()[drive_].K; }

 private:
  preprocess::ShardReader reader_;
  int drive_;
  int64_t next_ = 0;
};

namespace {
// One 4x4 matrix (any leading dims of size 1, any floating dtype) -> Eigen.
Eigen::Matrix4d MatrixToEigen(const torch::Tensor& T_a_b) {
  const torch::Tensor T = T_a_b.to(torch::kFloat64).reshape({4, 4}).contiguous();
  Eigen::Matrix4d out;
  const double* p = T.data_ptr<double>();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out(r, c) = p[4 * r + c];
  return out;
}
}  // namespace

Eigen::Matrix4d PoseVecToEigen(const torch::Tensor& pose_vec, geometry::RotationParam rotation) {
  return MatrixToEigen(geometry::PoseVecToMatrix(pose_vec.to(torch::kFloat64), rotation));
}

}  // namespace

std::unique_ptr<FrameSource> OpenFrameSource(const std::string& input, int shard_drive) {
  if (input.empty()) throw std::invalid_argument("no input given");
  if (fs::is_directory(input)) return std::make_unique<FolderSource>(input);
  if (!fs::is_regular_file(input)) throw std::runtime_error(input + ": input does not exist");
  const std::string ext = Lower(fs::path(input).extension().string());
  if (ext == ".h5" || ext == ".hdf5") return std::make_unique<ShardSource>(input, shard_drive);
  return std::make_unique<VideoSource>(input);
}

Eigen::Matrix3d ReadCalibration(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open calibration file");
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    const size_t colon = line.find(':');
    std::istringstream ss(colon == std::string::npos ? line : line.substr(colon + 1));
    std::vector<double> v;
    double x;
    while (ss >> x) v.push_back(x);
    if (!ss.eof()) continue;  // a non-numeric entry (e.g. calib_time)
    if (v.size() != 9 && v.size() != 12) continue;
    Eigen::Matrix3d K;
    const int stride = v.size() == 9 ? 3 : 4;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) K(r, c) = v[r * stride + c];
    if (!K.allFinite() || !(K(0, 0) > 0) || !(K(1, 1) > 0))
      throw std::runtime_error(path + ":" + std::to_string(n) + ": focal lengths must be positive and finite");
    return K;
  }
  throw std::runtime_error(path + ": no line with 9 (K) or 12 (P) numbers");
}

Eigen::Matrix3d ScaleIntrinsics(const Eigen::Matrix3d& K, int width, int height, int new_width, int new_height) {
  const double sx = static_cast<double>(new_width) / width, sy = static_cast<double>(new_height) / height;
  Eigen::Matrix3d out = K;
  out(0, 0) *= sx;
  out(0, 1) *= sx;
  out(1, 1) *= sy;
  out(0, 2) = (K(0, 2) + 0.5) * sx - 0.5;
  out(1, 2) = (K(1, 2) + 0.5) * sy - 0.5;
  return out;
}

cv::Mat ReadRgbImage(const std::string& path) {
  const cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error(path + ": cannot decode image");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

torch::Tensor FrameToTensor(const cv::Mat& rgb, int height, int width) {
  if (rgb.empty() || rgb.type() != CV_8UC3) throw std::invalid_argument("FrameToTensor: expected a CV_8UC3 image");
  // INTER_AREA, pixel for pixel the resize `rdvo preprocess` does (preprocess/area_resize.h).
  const cv::Mat resized = rgb.rows != height || rgb.cols != width ? preprocess::ResizeArea(rgb, width, height) : rgb;
  cv::Mat f;
  resized.convertTo(f, CV_32FC3, 1.0 / 255.0);
  return torch::from_blob(f.data, {height, width, 3}, torch::kFloat32).permute({2, 0, 1}).unsqueeze(0).clone();
}

namespace {
// `context` once checked against reset_every: called in the member initialisers, so that a bad value is
// this std::invalid_argument rather than whatever the runner would make of it.
int CheckedContext(int context, int reset_every) {
  if (reset_every < 0) throw std::invalid_argument("reset_every must be >= 0");
  if (context < 0 || context == 1)
    throw std::invalid_argument("context must be 0 (unbounded) or >= 2 (one frame has no previous view for a pose)");
  if (context > 0 && reset_every > 0) throw std::invalid_argument("give either a context or reset_every, not both");
  return context;
}
}  // namespace

StreamingInference::StreamingInference(model::DepthNet depth, model::PoseNet pose, const model::ModelConfig& config,
                                       int reset_every, std::optional<Eigen::Matrix3d> K_net, int context)
    : config_(config),
      runner_(std::move(depth), std::move(pose), CheckedContext(context, reset_every)),
      reset_every_(reset_every) {
  if (K_net) {
    K_tensor_ = torch::empty({1, 3, 3}, torch::kFloat32);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) K_tensor_[0][r][c] = static_cast<float>((*K_net)(r, c));
  }
}

StreamingInference::Result StreamingInference::Step(const torch::Tensor& frame) {
  TORCH_CHECK(frame.dim() == 4 && frame.size(0) == 1 && frame.size(1) == 3 && frame.size(2) == config_.height &&
                  frame.size(3) == config_.width,
              "StreamingInference::Step: expected frame [1,3,", config_.height, ",", config_.width, "], got ",
              frame.sizes());
  torch::NoGradGuard no_grad;
  if (reset_every_ > 0 && frames_ > 0 && frames_ % reset_every_ == 0) runner_.Reset();
  const bool first = runner_.history() == 0;
  const auto out = runner_.Step(frame);
  Result r;
  r.inv_depth = out.inv_depth;
  r.pose_vec = out.pose_vec;
  r.T_prev_cur = r.T_prev_cur_net = PoseVecToEigen(out.pose_vec, config_.rotation);
  if (!first && config_.pose_refine() && K_tensor_.defined()) {
    // Frame t-1 warped into frame t with frame t's depth (as in training, geometry/direct_align.h).
    const torch::Tensor T0 = geometry::PoseVecToMatrix(out.pose_vec.to(torch::kFloat32), config_.rotation);
    r.T_prev_cur = MatrixToEigen(geometry::RefinePoseDirect(prev_frame_, frame.to(torch::kFloat32),
                                                            1.0 / out.inv_depth.to(torch::kFloat32), T0.reshape({1, 4, 4}),
                                                            K_tensor_, config_.PoseRefineOptions())
                                     .T_src_tgt);
    r.refined = true;
  }
  prev_frame_ = frame.to(torch::kFloat32);
  T_world_cam_ = T_world_cam_ * r.T_prev_cur;  // T_world_t = T_world_{t-1} * T_{t-1}_t
  r.T_world_cam = T_world_cam_;
  ++frames_;
  return r;
}

Eigen::Matrix3d IntrinsicsFromFov(double fov_deg, int width, int height) {
  if (!(fov_deg > 0 && fov_deg < 180)) throw std::invalid_argument("--fov must be in (0, 180) degrees");
  if (width < 1 || height < 1) throw std::invalid_argument("IntrinsicsFromFov: empty image");
  const double f = 0.5 * width / std::tan(0.5 * fov_deg * 3.14159265358979323846 / 180.0);
  Eigen::Matrix3d K;
  K << f, 0, 0.5 * (width - 1), 0, f, 0.5 * (height - 1), 0, 0, 1;
  return K;
}

int FrameStride(int every, double fps) {
  if (every >= 1) return every;
  if (fps > 15) return std::max(1, static_cast<int>(std::lround(fps / 10.0)));
  return 1;
}

void InferOptions::Check() const {
  if (checkpoint.empty()) throw std::invalid_argument("--checkpoint is required");
  if (input.empty()) throw std::invalid_argument("--input is required");
  if (out.empty()) throw std::invalid_argument("--out is required");
  if (reset_every < 0) throw std::invalid_argument("--reset-every must be >= 0");
  if (context < 0 || context == 1) throw std::invalid_argument("--context must be 0 (unbounded) or >= 2");
  if (context > 0 && reset_every > 0) throw std::invalid_argument("--context and --reset-every exclude each other");
  if (max_frames < 0) throw std::invalid_argument("max_frames must be >= 0");
  if (fov_deg != 0 && !(fov_deg > 0 && fov_deg < 180)) throw std::invalid_argument("--fov must be in (0, 180) degrees");
  if (fov_deg > 0 && !calib.empty()) throw std::invalid_argument("--fov and --calib exclude each other");
  if (every < 0) throw std::invalid_argument("--every must be >= 0 (0 = auto)");
  if (camera_height < 0 || !std::isfinite(camera_height))
    throw std::invalid_argument("--camera-height must be > 0 metres (0 = off)");
  if (scale_window < 1) throw std::invalid_argument("--scale-window must be >= 1 frame");
  if (!(ground_min_inlier_ratio > 0 && ground_min_inlier_ratio <= 1))
    throw std::invalid_argument("--ground-min-inlier-ratio must be in (0, 1]");
}

InferSummary RunInference(const InferOptions& options) {
  options.Check();
  model::LoadedModel loaded = model::LoadModel(options.checkpoint);
  loaded.depth->eval();
  loaded.pose->eval();
  model::SetPrecision(loaded.depth, loaded.pose, options.precision);
  const model::ModelConfig cfg = loaded.config;
  auto source = OpenFrameSource(options.input, options.shard_drive);
  std::optional<Eigen::Matrix3d> K_src = source->K();
  std::string K_from = K_src ? "source" : "";
  if (!options.calib.empty()) {
    K_src = ReadCalibration(options.calib);
    K_from = "calib";
  }
  const std::optional<double> fps = source->FramesPerSecond();
  const int stride = FrameStride(options.every, fps.value_or(0.0));
  if (options.every == 0 && stride > 1)
    LOG(WARNING) << "rdvo infer: " << options.input << " runs at " << *fps << " fps; keeping every " << stride
                 << "-th frame (about KITTI's 10 fps, what the nets are trained on). --every 1 keeps all";
  std::optional<geometry::MetricScale> metric;
  if (options.camera_height > 0) metric.emplace(options.camera_height, options.scale_window);

  const fs::path out(options.out);
  fs::create_directories(out / "depth");
  if (options.write_preview) fs::create_directories(out / "preview");
  if (options.write_npy) fs::create_directories(out / "npy");

  InferSummary summary;
  std::optional<cv::Size> src_size;
  std::unique_ptr<StreamingInference> stream;
  bool all_timestamps = true;
  double infer_seconds = 0;
  InputFrame frame;
  int64_t source_index = 0, fits_ok = 0;
  std::optional<Eigen::Matrix3d> K_metric;  // K at the network resolution, for the ground-plane fit
  geometry::GroundPlaneOptions ground_options;
  ground_options.min_inlier_ratio = options.ground_min_inlier_ratio;
  Eigen::Matrix4d T_world_scaled = Eigen::Matrix4d::Identity();
  std::ostringstream scale_lines;
  scale_lines.precision(9);
  while ((options.max_frames == 0 || summary.frames < options.max_frames) && source->Next(&frame)) {
    if (source_index++ % stride != 0) continue;
    if (!src_size) {
      src_size = frame.rgb.size();
      if (!K_src) {
        // The user's own video: no intrinsics anywhere. A stated assumption, never a silent one.
        K_src = IntrinsicsFromFov(options.fov_deg > 0 ? options.fov_deg : kDefaultFovDeg, src_size->width,
                                  src_size->height);
        K_from = options.fov_deg > 0 ? "fov" : "default_fov";
        if (options.fov_deg == 0)
          LOG(WARNING) << "rdvo infer: no --calib: assuming a horizontal field of view of " << kDefaultFovDeg
                       << " degrees (KITTI's cameras). The pose refinement"
                       << (options.camera_height > 0 ? " and the ground-plane scale" : "")
                       << " depend on it, and the model's depth scale assumes a camera like its training data's: "
                          "depth and trajectory scale are approximate. Give --calib FILE or --fov DEG";
      } else if (options.fov_deg > 0) {
        K_src = IntrinsicsFromFov(options.fov_deg, src_size->width, src_size->height);
        K_from = "fov";
      }
      std::optional<Eigen::Matrix3d> K_net;
      if (K_src) K_net = ScaleIntrinsics(*K_src, src_size->width, src_size->height, cfg.width, cfg.height);
      K_metric = K_net;  // always set here: K_src is known (given or assumed)
      if (cfg.pose_refine() && !K_net)
        LOG(WARNING) << "rdvo infer: the model refines its poses photometrically, which needs the camera "
                        "intrinsics: give --calib (the pose net's own poses are used)";
      stream = std::make_unique<StreamingInference>(loaded.depth, loaded.pose, cfg, options.reset_every, K_net,
                                                    options.context);
    }
    const torch::Tensor x = FrameToTensor(frame.rgb, cfg.height, cfg.width);
    const auto t0 = std::chrono::steady_clock::now();
    const auto r = stream->Step(x);
    infer_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const torch::Tensor xi = r.inv_depth.reshape({cfg.height, cfg.width}).to(torch::kFloat32).contiguous();
    cv::Mat inv(cfg.height, cfg.width, CV_32F);
    std::memcpy(inv.data, xi.data_ptr<float>(), sizeof(float) * cfg.height * cfg.width);
    cv::Mat depth;
    cv::divide(1.0, inv, depth, CV_32F);
    double scale = 1.0;
    if (metric) {
      // The ground plane in this frame's predicted depth; the scale is the causal median of the last
      // --scale-window fits (1 until the first fit succeeds, flagged in scale.txt).
      const FrameScale s = NextFrameScale(depth, *K_metric, ground_options, &*metric);
      scale = s.applied;
      scale_lines << frame.name << " " << s.per_frame << " " << scale << " " << s.fit.inliers << " " << s.fit.points
                  << (s.unscaled ? " unscaled" : "") << "\n";
      if (s.fit.ok) ++fits_ok;
      depth *= scale;
    }
    T_world_scaled = ScaledStep(T_world_scaled, r.T_prev_cur, scale);
    // Per-frame outputs are renamed into place but not fsync'd (a rerun regenerates them; a sync per
    // frame would cost more than the network on a slow disk). The trajectory and infer.json are synced.
    constexpr auto kPerFrame = files::Durability::kNoSync;
    WriteDepthPng((out / "depth" / (frame.name + ".png")).string(), depth, kPerFrame);
    if (options.write_npy) WriteNpyImage((out / "npy" / (frame.name + ".npy")).string(), depth, kPerFrame);
    if (options.write_preview) {
      const cv::Mat preview = InverseDepthPreview(inv);
      files::WriteViaTempFile((out / "preview" / (frame.name + ".png")).string(), "preview",
                              [&](const std::string& tmp) { return cv::imwrite(tmp, preview); }, kPerFrame);
    }
    summary.names.push_back(frame.name);
    summary.T_world_cam.push_back(metric ? T_world_scaled : r.T_world_cam);
    summary.scales.push_back(scale);
    all_timestamps = all_timestamps && frame.timestamp.has_value();
    summary.timestamps.push_back(frame.timestamp.value_or(static_cast<double>(summary.frames)));
    ++summary.frames;
  }
  if (summary.frames == 0) throw std::runtime_error(options.input + ": no frames");
  if (!all_timestamps)  // mixed or unknown: use frame indices
    for (size_t i = 0; i < summary.timestamps.size(); ++i) summary.timestamps[i] = static_cast<double>(i);
  summary.seconds = infer_seconds;
  summary.frames_per_second = infer_seconds > 0 ? summary.frames / infer_seconds : 0;

  geometry::WritePosesKitti((out / "poses_kitti.txt").string(), summary.T_world_cam);
  geometry::WritePosesTum((out / "poses_tum.txt").string(), summary.T_world_cam, summary.timestamps);
  nlohmann::json info;
  if (K_src) {
    const Eigen::Matrix3d K = ScaleIntrinsics(*K_src, src_size->width, src_size->height, cfg.width, cfg.height);
    std::ostringstream ss;
    ss.precision(17);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) ss << K(r, c) << (r == 2 && c == 2 ? "\n" : " ");
    files::WriteFileAtomic((out / "calib.txt").string(), ss.str());
    info["K"] = {K(0, 0), K(1, 1), K(0, 2), K(1, 2)};
  }
  info["model"] = cfg.ToJson();
  info["checkpoint"] = options.checkpoint;
  info["input"] = options.input;
  info["frames"] = summary.frames;
  info["reset_every"] = options.reset_every;
  info["context"] = options.context;
  info["precision"] = model::ToString(options.precision);
  info["bf16_isa"] = model::ToString(model::DetectBf16Isa());
  info["pose_refinement"] = cfg.pose_refine() && K_src.has_value();
  info["timestamps_from_source"] = all_timestamps;
  info["frames_per_second"] = summary.frames_per_second;
  info["source_size"] = {src_size->width, src_size->height};
  info["camera"] = {{"K_from", K_from},  // calib | source (shard) | fov | default_fov (assumed)
                    {"fov_deg", K_from == "fov" ? options.fov_deg : K_from == "default_fov" ? kDefaultFovDeg : 0.0},
                    {"assumed", K_from == "default_fov"}};
  info["frame_rate"] = {{"source_fps", fps ? nlohmann::json(*fps) : nlohmann::json(nullptr)},
                        {"every", stride},
                        {"rule", options.every >= 1 ? "--every" : stride > 1 ? "auto: round(fps / 10)" : "all frames"},
                        {"source_frames_read", source_index},
                        {"frames_kept", summary.frames}};
  if (metric) {
    files::WriteFileAtomic((out / "scale.txt").string(),
                           "# frame  per-frame scale (camera_height / fitted height)  applied scale  inliers  points\n" +
                               scale_lines.str());
    std::vector<double> sorted = summary.scales;
    std::sort(sorted.begin(), sorted.end());
    info["metric_scale"] = {{"method", "ground plane (geometry/ground_plane.h), causal median"},
                            {"camera_height", options.camera_height},
                            {"scale_window", options.scale_window},
                            {"ground_min_inlier_ratio", options.ground_min_inlier_ratio},
                            {"frames_with_a_fit", fits_ok},
                            {"median_scale", sorted[sorted.size() / 2]}};
  }
  files::WriteFileAtomic((out / "infer.json").string(), info.dump(2) + "\n");
  return summary;
}

}  // namespace rdvo::eval
