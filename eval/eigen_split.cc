#include "eval/eigen_split.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <list>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "eval/infer.h"
#include "model/checkpoint.h"
#include "eval/metric_scale.h"
#include "preprocess/kitti_raw.h"

namespace rdvo::eval {
namespace fs = std::filesystem;
namespace {

std::string Frame10(int64_t frame) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%010lld", static_cast<long long>(frame));
  return buf;
}

std::string Where(const std::string& file, const EigenSplitLine& line) {
  return file + ":" + std::to_string(line.line);
}

std::string LineName(const EigenSplitLine& line) {
  return line.drive + " " + Frame10(line.frame) + (line.camera == 2 ? " l" : " r");
}

fs::path DriveDir(const std::string& root, const EigenSplitLine& line) { return fs::path(root) / line.drive; }

std::string CamName(int camera) { return camera == 2 ? "image_02" : "image_03"; }

fs::path VelodynePath(const std::string& root, const EigenSplitLine& line) {
  return DriveDir(root, line) / "velodyne_points" / "data" / (Frame10(line.frame) + ".bin");
}
fs::path NpzPath(const std::string& root, const EigenSplitLine& line) {
  return DriveDir(root, line) / "proj_depth" / "velodyne" / CamName(line.camera) / (Frame10(line.frame) + ".npz");
}
fs::path DateDir(const std::string& root, const EigenSplitLine& line) {
  return (fs::path(root) / line.drive).parent_path();
}

// Decoded RGB frames by path, least recently used evicted (windows of nearby test frames overlap).
class ImageCache {
 public:
  explicit ImageCache(size_t capacity) : capacity_(std::max<size_t>(1, capacity)) {}
  const cv::Mat& Get(const std::string& path) {
    auto it = map_.find(path);
    if (it != map_.end()) {
      order_.splice(order_.begin(), order_, it->second.second);
      return it->second.first;
    }
    cv::Mat rgb = ReadRgbImage(path);
    if (map_.size() >= capacity_) {
      map_.erase(order_.back());
      order_.pop_back();
    }
    order_.push_front(path);
    auto& entry = map_[path];
    entry = {rgb, order_.begin()};
    return entry.first;
  }

 private:
  size_t capacity_;
  std::list<std::string> order_;
  std::unordered_map<std::string, std::pair<cv::Mat, std::list<std::string>::iterator>> map_;
};

}  // namespace

std::vector<EigenSplitLine> ReadEigenSplitFile(const std::string& path) {
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": split file does not exist");
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open split file");
  std::vector<EigenSplitLine> out;
  std::string text;
  int n = 0;
  while (std::getline(in, text)) {
    ++n;
    if (!text.empty() && text.back() == '\r') text.pop_back();
    std::istringstream ss(text);
    std::string drive, frame, side, extra;
    if (!(ss >> drive)) continue;  // blank line
    const std::string where = path + ":" + std::to_string(n) + ": ";
    if (!(ss >> frame >> side) || (ss >> extra))
      throw std::runtime_error(where + "expected \"<date>/<drive> <frame> <l|r>\", got \"" + text + "\"");
    if (drive.find('/') == std::string::npos || drive.front() == '/' || drive.find("..") != std::string::npos)
      throw std::runtime_error(where + "drive must be a relative \"<date>/<drive>\" path, got \"" + drive + "\"");
    EigenSplitLine l;
    l.drive = drive;
    l.line = n;
    char* end = nullptr;
    errno = 0;
    const long long f = std::strtoll(frame.c_str(), &end, 10);
    if (frame.empty() || *end != '\0' || errno != 0 || f < 0)
      throw std::runtime_error(where + "frame must be a non-negative integer, got \"" + frame + "\"");
    l.frame = f;
    if (side == "l")
      l.camera = 2;
    else if (side == "r")
      l.camera = 3;
    else
      throw std::runtime_error(where + "side must be l (image_02) or r (image_03), got \"" + side + "\"");
    out.push_back(l);
  }
  if (out.empty()) throw std::runtime_error(path + ": split file holds no test frame");
  return out;
}

std::string EigenImagePath(const std::string& kitti_raw, const EigenSplitLine& line, int64_t frame) {
  return (DriveDir(kitti_raw, line) / CamName(line.camera) / "data" / (Frame10(frame) + ".png")).string();
}

std::string ToString(EigenGtSource source) {
  return source == EigenGtSource::kVelodyne ? "velodyne .bin (projected)" : "PackNet .npz (projected LiDAR)";
}

EigenGroundTruth LoadEigenGroundTruth(const std::string& kitti_raw, const EigenSplitLine& line,
                                      const std::string& where) {
  const fs::path velo = VelodynePath(kitti_raw, line), npz = NpzPath(kitti_raw, line);
  const bool has_velo = fs::is_regular_file(velo), has_npz = fs::is_regular_file(npz);
  if (!has_velo && !has_npz)
    throw std::runtime_error(where + ": no ground truth for " + LineName(line) + ": neither " + velo.string() +
                             " nor " + npz.string() + " exists");
  preprocess::KittiRawCalib calib;
  try {
    calib = preprocess::ReadKittiRawCalib(DateDir(kitti_raw, line).string(), line.camera);
  } catch (const std::exception& e) {
    throw std::runtime_error(where + ": " + e.what());
  }
  EigenGroundTruth gt;
  gt.K = calib.K;
  try {
    if (has_velo) {
      gt.source = EigenGtSource::kVelodyne;
      gt.path = velo.string();
      gt.depth = preprocess::ProjectLidarToDepth(preprocess::ReadVelodyneBin(gt.path), calib.T_cam_velo, calib.K,
                                                 calib.width, calib.height);
    } else {
      gt.source = EigenGtSource::kNpz;
      gt.path = npz.string();
      gt.depth = preprocess::ReadNpzArray(gt.path, "velodyne_depth");
      if (gt.depth.cols != calib.width || gt.depth.rows != calib.height)
        throw std::runtime_error(gt.path + ": depth is " + std::to_string(gt.depth.cols) + "x" +
                                 std::to_string(gt.depth.rows) + ", the calibration's S_rect is " +
                                 std::to_string(calib.width) + "x" + std::to_string(calib.height));
    }
  } catch (const std::exception& e) {
    throw std::runtime_error(where + ": " + e.what());
  }
  for (int r = 0; r < gt.depth.rows; ++r) {
    const float* p = gt.depth.ptr<float>(r);
    for (int c = 0; c < gt.depth.cols; ++c)
      if (!std::isfinite(p[c])) throw std::runtime_error(where + ": " + gt.path + ": depth contains NaN or Inf");
  }
  return gt;
}

std::vector<int> ParseWindowList(const std::string& text) {
  std::vector<int> out;
  std::set<int> seen;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    item.erase(0, item.find_first_not_of(" \t"));
    item.erase(item.find_last_not_of(" \t") + 1);
    if (item.empty()) throw std::invalid_argument("--windows: empty entry in \"" + text + "\"");
    int w = 0;
    if (item == "all") {
      w = 0;
    } else {
      char* end = nullptr;
      errno = 0;
      const long v = std::strtol(item.c_str(), &end, 10);
      if (*end != '\0' || errno != 0 || v < 1 || v > 1000000)
        throw std::invalid_argument("--windows: \"" + item + "\" is not a positive window size or 'all'");
      w = static_cast<int>(v);
    }
    if (!seen.insert(w).second) throw std::invalid_argument("--windows: \"" + item + "\" is given twice");
    out.push_back(w);
  }
  if (out.empty()) throw std::invalid_argument("--windows: no window sizes given");
  return out;
}

std::string WindowName(int window) { return window == 0 ? "all" : std::to_string(window); }

std::vector<int64_t> WindowFrames(const std::string& kitti_raw, const EigenSplitLine& line, int window,
                                  const std::function<bool(int64_t)>& exists_in) {
  if (window < 0) throw std::invalid_argument("WindowFrames: window must be >= 0 (0 = all)");
  std::function<bool(int64_t)> exists = exists_in;
  if (!exists) exists = [&](int64_t f) { return fs::is_regular_file(EigenImagePath(kitti_raw, line, f)); };
  const int64_t lowest = window == 0 ? 0 : std::max<int64_t>(0, line.frame - window + 1);
  int64_t first = line.frame;
  while (first > lowest && exists(first - 1)) --first;
  std::vector<int64_t> frames;
  for (int64_t f = first; f <= line.frame; ++f) frames.push_back(f);
  return frames;
}

void EigenEvalOptions::Check() const {
  if (split_file.empty()) throw std::invalid_argument("eigen split: no split file given");
  if (kitti_raw.empty()) throw std::invalid_argument("eigen split: --kitti-raw is required");
  if (!fs::is_directory(kitti_raw)) throw std::invalid_argument(kitti_raw + ": KITTI raw root does not exist");
  if (windows.empty()) throw std::invalid_argument("eigen split: no window sizes");
  for (int w : windows)
    if (w < 0) throw std::invalid_argument("eigen split: window sizes must be >= 1 (or 0 = all)");
  if (max_lines < 0) throw std::invalid_argument("eigen split: max_lines must be >= 0");
  if (camera_height < 0 || !std::isfinite(camera_height))
    throw std::invalid_argument("eigen split: --camera-height must be > 0 metres (0 = off)");
  if (camera_height > 0 && depth.median_scaling)
    throw std::invalid_argument("eigen split: --camera-height and --median-scaling exclude each other");
  depth.Check();
}

EigenEvalResult EvaluateEigenSplit(const EigenEvalOptions& options, const DepthPredictorFactory& make_predictor) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<EigenSplitLine> lines = ReadEigenSplitFile(options.split_file);
  if (options.max_lines > 0 && static_cast<int64_t>(lines.size()) > options.max_lines) lines.resize(options.max_lines);

  EigenEvalResult result;
  result.split_file = options.split_file;
  result.num_lines = static_cast<int64_t>(lines.size());
  const size_t nw = options.windows.size();
  std::vector<std::vector<DepthImageResult>> per_window(nw);
  std::vector<std::vector<int64_t>> frames_seen(nw);
  for (size_t k = 0; k < nw; ++k) result.windows.push_back({options.windows[k], {}, 0, 0, 0, 0});

  int max_finite = 1;
  bool has_all = false;
  for (int w : options.windows) {
    if (w == 0) has_all = true;
    max_finite = std::max(max_finite, w);
  }
  ImageCache cache(static_cast<size_t>(std::min(max_finite, 64) + 1));
  std::unique_ptr<DepthStreamPredictor> finite = make_predictor();
  std::unique_ptr<DepthStreamPredictor> all = has_all ? make_predictor() : nullptr;
  if (!finite || (has_all && !all)) throw std::runtime_error("eigen split: the predictor factory returned nothing");
  // State of the "all" stream: which drive/camera/run it is on, the last frame fed and its output.
  struct {
    std::string drive;
    int camera = -1;
    int64_t run_start = -1, last = -1;
    cv::Mat depth;
  } stream;

  auto feed = [&](DepthStreamPredictor& p, const EigenSplitLine& line, int64_t frame) {
    const cv::Mat out = p.Step(cache.Get(EigenImagePath(options.kitti_raw, line, frame)));
    ++result.frames_run;
    if (out.empty() || out.type() != CV_32F)
      throw std::runtime_error("eigen split: the predictor returned no CV_32F depth for " +
                               EigenImagePath(options.kitti_raw, line, frame));
    return out;
  };

  for (const EigenSplitLine& line : lines) {
    const std::string where = Where(options.split_file, line);
    const std::string image = EigenImagePath(options.kitti_raw, line, line.frame);
    std::string missing;
    if (!fs::is_regular_file(image))
      missing = "test image " + image + " does not exist";
    else if (!fs::is_regular_file(VelodynePath(options.kitti_raw, line)) &&
             !fs::is_regular_file(NpzPath(options.kitti_raw, line)))
      missing = "no ground truth: neither " + VelodynePath(options.kitti_raw, line).string() + " nor " +
                NpzPath(options.kitti_raw, line).string() + " exists";
    if (!missing.empty()) {
      if (!options.skip_missing) throw std::runtime_error(where + ": " + missing + " (--skip-missing skips such lines)");
      result.skipped.push_back(where + ": " + missing);
      continue;
    }
    const EigenGroundTruth gt = LoadEigenGroundTruth(options.kitti_raw, line, where);
    (gt.source == EigenGtSource::kVelodyne ? result.gt_velodyne : result.gt_npz)++;
    ++result.num_evaluated;

    for (size_t k = 0; k < nw; ++k) {
      const int w = options.windows[k];
      const std::vector<int64_t> frames = WindowFrames(options.kitti_raw, line, w);
      const int64_t wanted = w == 0 ? line.frame + 1 : w;
      if (static_cast<int64_t>(frames.size()) < wanted) ++result.windows[k].truncated;
      frames_seen[k].push_back(static_cast<int64_t>(frames.size()));
      cv::Mat pred;
      if (w == 0) {
        const bool resume = stream.drive == line.drive && stream.camera == line.camera &&
                            stream.run_start == frames.front() && stream.last <= line.frame;
        if (!resume) {
          all->Reset();
          stream.drive = line.drive;
          stream.camera = line.camera;
          stream.run_start = frames.front();
          stream.last = frames.front() - 1;
        }
        for (int64_t f = stream.last + 1; f <= line.frame; ++f) stream.depth = feed(*all, line, f);
        stream.last = line.frame;
        pred = stream.depth;
      } else {
        finite->Reset();
        for (int64_t f : frames) pred = feed(*finite, line, f);
      }
      if (options.camera_height > 0) {
        // The ground plane of the prediction itself (K scaled to the network's resolution); what median
        // scaling with the ground truth would have applied is kept beside it for the scale error.
        const Eigen::Matrix3d K_net = ScaleIntrinsics(gt.K, gt.depth.cols, gt.depth.rows, pred.cols, pred.rows);
        const geometry::GroundPlaneFit fit = FitGroundPlane(pred, K_net);
        auto& wr = result.windows[k];
        double s = 0;
        if (fit.ok) {
          s = options.camera_height / fit.height;
        } else {
          ++wr.ground_fits_failed;
          std::vector<double> earlier = wr.ground_scales;
          std::sort(earlier.begin(), earlier.end());
          s = earlier.empty() ? 1.0 : earlier[earlier.size() / 2];
        }
        DepthEvalOptions with_gt = options.depth;
        with_gt.median_scaling = true;
        wr.gt_median_scales.push_back(EvaluateDepthImage(pred, gt.depth, with_gt, LineName(line)).scale_ratio);
        wr.ground_scales.push_back(s);
        pred = pred * s;
      }
      try {
        per_window[k].push_back(EvaluateDepthImage(pred, gt.depth, options.depth, LineName(line)));
      } catch (const std::exception& e) {
        throw std::runtime_error(where + ": " + e.what());
      }
    }
  }
  if (result.num_evaluated == 0)
    throw std::runtime_error(options.split_file + ": no test frame could be evaluated (" +
                             std::to_string(result.skipped.size()) + " skipped as missing)");
  for (size_t k = 0; k < nw; ++k) {
    auto& wr = result.windows[k];
    wr.summary = Summarize(std::move(per_window[k]), options.depth.median_scaling);
    const auto& fsn = frames_seen[k];
    double sum = 0;
    for (int64_t n : fsn) sum += static_cast<double>(n);
    wr.mean_frames = sum / fsn.size();
    wr.min_frames = *std::min_element(fsn.begin(), fsn.end());
    wr.max_frames = *std::max_element(fsn.begin(), fsn.end());
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

namespace {

class CheckpointPredictor : public DepthStreamPredictor {
 public:
  explicit CheckpointPredictor(std::shared_ptr<model::LoadedModel> model) : model_(std::move(model)) { Reset(); }
  void Reset() override {
    stream_ = std::make_unique<StreamingInference>(model_->depth, model_->pose, model_->config);
  }
  cv::Mat Step(const cv::Mat& rgb) override {
    const auto& cfg = model_->config;
    const auto r = stream_->Step(FrameToTensor(rgb, cfg.height, cfg.width));
    const torch::Tensor xi = r.inv_depth.reshape({cfg.height, cfg.width}).to(torch::kFloat32).contiguous();
    cv::Mat depth(cfg.height, cfg.width, CV_32F);
    const float* p = xi.data_ptr<float>();
    for (int i = 0; i < cfg.height * cfg.width; ++i) {
      if (!std::isfinite(p[i])) throw std::runtime_error("the depth network produced a non-finite inverse depth");
      // Inverse depth <= 1e-6 (>= 1000 km) would divide by ~0; the metrics clamp to max_depth anyway.
      depth.at<float>(i / cfg.width, i % cfg.width) = 1.0f / std::max(p[i], 1e-6f);
    }
    return depth;
  }

 private:
  std::shared_ptr<model::LoadedModel> model_;
  std::unique_ptr<StreamingInference> stream_;
};

}  // namespace

DepthPredictorFactory CheckpointPredictorFactory(const std::string& checkpoint, model::Precision precision) {
  auto model = std::make_shared<model::LoadedModel>(model::LoadModel(checkpoint));
  model->depth->eval();
  model->pose->eval();
  model::SetPrecision(model->depth, model->pose, precision);
  return [model]() -> std::unique_ptr<DepthStreamPredictor> { return std::make_unique<CheckpointPredictor>(model); };
}

std::string CheckpointTrainMode(const std::string& checkpoint) {
  const fs::path path = fs::path(checkpoint) / "config.json";
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path.string() + ": cannot open checkpoint config");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw std::runtime_error(path.string() + ": bad JSON: " + e.what());
  }
  if (j.contains("train") && j["train"].is_object() && j["train"].contains("mode") && j["train"]["mode"].is_string())
    return j["train"]["mode"].get<std::string>();
  return "";
}

std::string FormatEigenReport(const EigenEvalResult& r, const DepthEvalOptions& options) {
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "eigen split %s: %lld test frames, %lld evaluated, %lld skipped (missing files); ground truth: "
                "%lld velodyne .bin, %lld PackNet .npz\ncrop %s, %g < gt < %g m%s; %lld network steps in %.1f s\n",
                r.split_file.c_str(), static_cast<long long>(r.num_lines), static_cast<long long>(r.num_evaluated),
                static_cast<long long>(r.skipped.size()), static_cast<long long>(r.gt_velodyne),
                static_cast<long long>(r.gt_npz), ToString(options.crop).c_str(), options.min_depth,
                options.max_depth, options.median_scaling ? ", median scaling" : ", no median scaling",
                static_cast<long long>(r.frames_run), r.seconds);
  out += buf;
  for (const auto& s : r.skipped) out += "  skipped " + s + "\n";
  auto truncation = [&](const EigenWindowResult& w) {
    std::snprintf(buf, sizeof(buf),
                  "frames seen per window: mean %.2f, min %lld, max %lld; %lld of %lld windows truncated "
                  "(drive start or preceding frames missing on disk)\n",
                  w.mean_frames, static_cast<long long>(w.min_frames), static_cast<long long>(w.max_frames),
                  static_cast<long long>(w.truncated), static_cast<long long>(r.num_evaluated));
    return std::string(buf);
  };
  const bool paper_table = r.windows.size() == 2 && r.windows[0].window == 1 && r.windows[1].window == 10;
  if (paper_table) {
    out += "\nsingle-view (window 1: the net sees only the test frame)\n" + FormatDepthTable(r.windows[0].summary);
    out += "\nmulti-view (window 10: the test frame is the 10th frame, after the 9 preceding ones)\n";
    out += "  " + truncation(r.windows[1]) + FormatDepthTable(r.windows[1].summary);
    return out;
  }
  out += "\nwindow-size ablation (window w = the test frame preceded by w-1 frames; all = the drive up to it)\n";
  std::snprintf(buf, sizeof(buf), "%7s %7s %9s", "window", "frames", "truncated");
  out += buf;
  for (const auto& n : DepthMetrics::Names()) {
    std::snprintf(buf, sizeof(buf), " %9s", n.c_str());
    out += buf;
  }
  out += "\n";
  for (const auto& w : r.windows) {
    std::snprintf(buf, sizeof(buf), "%7s %7.2f %9lld", WindowName(w.window).c_str(), w.mean_frames,
                  static_cast<long long>(w.truncated));
    out += buf;
    for (double v : w.summary.mean.Values()) {
      std::snprintf(buf, sizeof(buf), " %9.4f", v);
      out += buf;
    }
    out += "\n";
  }
  if (options.median_scaling) {
    out += "median-scaling ratio (mean +- std):";
    for (const auto& w : r.windows) {
      std::snprintf(buf, sizeof(buf), " %s: %.3f +- %.3f;", WindowName(w.window).c_str(), w.summary.ratio_mean,
                    w.summary.ratio_std);
      out += buf;
    }
    out += "\n";
  }
  return out;
}

GroundScaleError GroundPlaneScaleError(const EigenWindowResult& w) {
  if (w.ground_scales.empty() || w.ground_scales.size() != w.gt_median_scales.size())
    throw std::invalid_argument("GroundPlaneScaleError: no ground-plane scales (run with camera_height)");
  std::vector<double> err;
  for (size_t i = 0; i < w.ground_scales.size(); ++i) err.push_back(std::abs(w.ground_scales[i] / w.gt_median_scales[i] - 1));
  std::sort(err.begin(), err.end());
  GroundScaleError e;
  for (double x : err) e.mean += x / static_cast<double>(err.size());
  e.median = err[err.size() / 2];
  return e;
}

nlohmann::json ToJson(const EigenEvalResult& r, bool with_images) {
  nlohmann::json j;
  j["split_file"] = r.split_file;
  j["num_lines"] = r.num_lines;
  j["num_evaluated"] = r.num_evaluated;
  j["num_skipped"] = r.skipped.size();
  j["skipped"] = r.skipped;
  j["gt_sources"] = {{"velodyne", r.gt_velodyne}, {"npz", r.gt_npz}};
  j["network_steps"] = r.frames_run;
  j["seconds"] = r.seconds;
  j["windows"] = nlohmann::json::array();
  for (const auto& w : r.windows) {
    nlohmann::json e = ToJson(w.summary, with_images);
    e["window"] = WindowName(w.window);
    e["truncated"] = w.truncated;
    e["frames"] = {{"mean", w.mean_frames}, {"min", w.min_frames}, {"max", w.max_frames}};
    if (!w.ground_scales.empty()) {
      const GroundScaleError err = GroundPlaneScaleError(w);
      e["ground_plane_scale"] = {{"scales", w.ground_scales},
                                 {"gt_median_scales", w.gt_median_scales},
                                 {"fits_failed", w.ground_fits_failed},
                                 {"scale_error_mean", err.mean},
                                 {"scale_error_median", err.median}};
    }
    j["windows"].push_back(e);
    if (w.window == 1) j["single_view"] = e;
    if (w.window == 10) j["multi_view"] = e;
  }
  return j;
}

}  // namespace rdvo::eval
