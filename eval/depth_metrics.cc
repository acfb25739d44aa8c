#include "eval/depth_metrics.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <numeric>
#include <stdexcept>

#include "eval/npy.h"

namespace rdvo::eval {
namespace fs = std::filesystem;
namespace {

bool AllFinite(const cv::Mat& m) {  // CV_32FC1
  for (int r = 0; r < m.rows; ++r) {
    const float* p = m.ptr<float>(r);
    for (int c = 0; c < m.cols; ++c)
      if (!std::isfinite(p[c])) return false;
  }
  return true;
}

void CheckFinite(const cv::Mat& m, const std::string& what) {
  if (!AllFinite(m)) throw std::invalid_argument(what + " contains NaN or Inf");
}

// Bilinear resize with half-pixel centres and edge clamping: cv::resize INTER_LINEAR's sampling, with
// double-precision weights (OpenCV uses float weights, ~1e-7 relative difference). Result CV_32F.
cv::Mat ResizeBilinear(const cv::Mat& src, int out_h, int out_w) {
  struct Tap {
    int i0, i1;
    double a;
  };
  auto taps = [](int n_out, int n_in) {
    std::vector<Tap> t(n_out);
    const double scale = static_cast<double>(n_in) / n_out;
    for (int o = 0; o < n_out; ++o) {
      const double x = (o + 0.5) * scale - 0.5;
      int i0 = static_cast<int>(std::floor(x));
      double a = x - i0;
      if (i0 < 0) {
        i0 = 0;
        a = 0;
      }
      if (i0 >= n_in - 1) {
        i0 = n_in - 1;
        a = 0;
      }
      t[o] = {i0, std::min(i0 + 1, n_in - 1), a};
    }
    return t;
  };
  const std::vector<Tap> rows = taps(out_h, src.rows), cols = taps(out_w, src.cols);
  cv::Mat out(out_h, out_w, CV_32F);
  for (int r = 0; r < out_h; ++r) {
    const float* s0 = src.ptr<float>(rows[r].i0);
    const float* s1 = src.ptr<float>(rows[r].i1);
    const double ar = rows[r].a;
    float* o = out.ptr<float>(r);
    for (int c = 0; c < out_w; ++c) {
      const Tap& tc = cols[c];
      const double top = s0[tc.i0] * (1 - tc.a) + s0[tc.i1] * tc.a;
      const double bot = s1[tc.i0] * (1 - tc.a) + s1[tc.i1] * tc.a;
      o[c] = static_cast<float>(top * (1 - ar) + bot * ar);
    }
  }
  return out;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

}  // namespace

double NumpyMedian(std::vector<double> v) {
  const size_t n = v.size();
  std::nth_element(v.begin(), v.begin() + n / 2, v.end());
  const double hi = v[n / 2];
  if (n % 2) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + n / 2);
  return 0.5 * (lo + hi);
}

DepthCrop ParseDepthCrop(const std::string& name) {
  if (name == "none") return DepthCrop::kNone;
  if (name == "garg") return DepthCrop::kGarg;
  if (name == "eigen") return DepthCrop::kEigen;
  throw std::invalid_argument("unknown depth crop '" + name + "' (expected garg|eigen|none)");
}

std::string ToString(DepthCrop crop) {
  switch (crop) {
    case DepthCrop::kNone: return "none";
    case DepthCrop::kGarg: return "garg";
    case DepthCrop::kEigen: return "eigen";
  }
  return "?";
}

void DepthEvalOptions::Check() const {
  if (!std::isfinite(min_depth) || !std::isfinite(max_depth) || !(min_depth > 0) || !(min_depth < max_depth))
    throw std::invalid_argument("depth evaluation needs 0 < min_depth < max_depth (got " + std::to_string(min_depth) +
                                ", " + std::to_string(max_depth) + ")");
}

std::vector<std::string> DepthMetrics::Names() {
  return {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"};
}

std::vector<double> DepthMetrics::Values() const { return {abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3}; }

cv::Mat CropMask(int height, int width, DepthCrop crop) {
  cv::Mat mask(height, width, CV_8U, cv::Scalar(0));
  int r0 = 0, r1 = height, c0 = 0, c1 = width;
  if (crop == DepthCrop::kGarg) {
    r0 = static_cast<int>(0.40810811 * height);
    r1 = static_cast<int>(0.99189189 * height);
    c0 = static_cast<int>(0.03594771 * width);
    c1 = static_cast<int>(0.96405229 * width);
  } else if (crop == DepthCrop::kEigen) {
    r0 = static_cast<int>(0.3324324 * height);
    r1 = static_cast<int>(0.91351351 * height);
    c0 = static_cast<int>(0.0359477 * width);
    c1 = static_cast<int>(0.96405229 * width);
  }
  if (r1 > r0 && c1 > c0) mask(cv::Range(r0, r1), cv::Range(c0, c1)).setTo(255);
  return mask;
}

DepthImageResult EvaluateDepthImage(const cv::Mat& pred_in, const cv::Mat& gt_in, const DepthEvalOptions& options,
                                    const std::string& name) {
  options.Check();
  if (pred_in.empty()) throw std::invalid_argument(name + ": empty prediction");
  if (gt_in.empty()) throw std::invalid_argument(name + ": empty ground truth");
  if (pred_in.channels() != 1 || gt_in.channels() != 1)
    throw std::invalid_argument(name + ": depth maps must have one channel");
  cv::Mat pred, gt;
  pred_in.convertTo(pred, CV_32F);
  gt_in.convertTo(gt, CV_32F);
  CheckFinite(pred, name + ": prediction");
  CheckFinite(gt, name + ": ground truth");
  if (pred.size() != gt.size()) {
    pred = ResizeBilinear(pred, gt.rows, gt.cols);
  }
  const cv::Mat crop = CropMask(gt.rows, gt.cols, options.crop);
  std::vector<double> g, p;
  for (int r = 0; r < gt.rows; ++r) {
    const float* gr = gt.ptr<float>(r);
    const float* pr = pred.ptr<float>(r);
    const uint8_t* cr = crop.ptr<uint8_t>(r);
    for (int c = 0; c < gt.cols; ++c) {
      if (!cr[c] || !(gr[c] > options.min_depth) || !(gr[c] < options.max_depth)) continue;
      g.push_back(gr[c]);
      p.push_back(pr[c]);
    }
  }
  if (g.empty())
    throw std::invalid_argument(name + ": no valid ground-truth pixel (" + std::to_string(options.min_depth) +
                                " < gt < " + std::to_string(options.max_depth) + " inside the " +
                                ToString(options.crop) + " crop)");
  DepthImageResult result;
  result.name = name;
  result.valid_pixels = static_cast<int64_t>(g.size());
  if (options.median_scaling) {
    const double pm = NumpyMedian(p);
    if (!(pm > 0)) throw std::invalid_argument(name + ": median predicted depth is not positive");
    result.scale_ratio = NumpyMedian(g) / pm;
    for (double& v : p) v *= result.scale_ratio;
  }
  const size_t n = g.size();
  double abs_rel = 0, sq_rel = 0, se = 0, se_log = 0;
  int64_t a1 = 0, a2 = 0, a3 = 0;
  for (size_t i = 0; i < n; ++i) {
    const double pv = std::min(std::max(p[i], options.min_depth), options.max_depth);
    const double gv = g[i];
    const double thresh = std::max(gv / pv, pv / gv);
    a1 += thresh < 1.25;
    a2 += thresh < 1.25 * 1.25;
    a3 += thresh < 1.25 * 1.25 * 1.25;
    const double d = gv - pv;
    se += d * d;
    const double dl = std::log(gv) - std::log(pv);
    se_log += dl * dl;
    abs_rel += std::abs(d) / gv;
    sq_rel += d * d / gv;
  }
  DepthMetrics& m = result.metrics;
  m.abs_rel = abs_rel / n;
  m.sq_rel = sq_rel / n;
  m.rmse = std::sqrt(se / n);
  m.rmse_log = std::sqrt(se_log / n);
  m.a1 = static_cast<double>(a1) / n;
  m.a2 = static_cast<double>(a2) / n;
  m.a3 = static_cast<double>(a3) / n;
  return result;
}

DepthSummary Summarize(std::vector<DepthImageResult> images, bool median_scaling) {
  if (images.empty()) throw std::invalid_argument("depth evaluation: no images to evaluate");
  DepthSummary s;
  s.num_images = static_cast<int64_t>(images.size());
  s.median_scaling = median_scaling;
  std::vector<double> sum(7, 0.0), ratios;
  for (const auto& im : images) {
    const auto v = im.metrics.Values();
    for (int k = 0; k < 7; ++k) sum[k] += v[k];
    s.num_pixels += im.valid_pixels;
    ratios.push_back(im.scale_ratio);
  }
  const double n = static_cast<double>(images.size());
  s.mean = DepthMetrics{sum[0] / n, sum[1] / n, sum[2] / n, sum[3] / n, sum[4] / n, sum[5] / n, sum[6] / n};
  s.ratio_mean = std::accumulate(ratios.begin(), ratios.end(), 0.0) / n;
  double var = 0;
  for (double r : ratios) var += (r - s.ratio_mean) * (r - s.ratio_mean);
  s.ratio_std = std::sqrt(var / n);
  s.ratio_median = NumpyMedian(ratios);
  s.images = std::move(images);
  return s;
}

cv::Mat ReadDepthFile(const std::string& path) {
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": depth file does not exist");
  const std::string ext = Lower(fs::path(path).extension().string());
  cv::Mat depth;
  if (ext == ".png") {
    const cv::Mat raw = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (raw.empty()) throw std::runtime_error(path + ": cannot decode PNG");
    if (raw.type() != CV_16UC1)
      throw std::runtime_error(path + ": depth PNG must be single-channel uint16 (metres * 256)");
    raw.convertTo(depth, CV_32F, 1.0 / 256.0);
  } else if (ext == ".npy") {
    depth = ReadNpyImage(path);
    if (!AllFinite(depth))
      throw std::runtime_error(path + ": depth contains NaN or Inf");
  } else {
    throw std::runtime_error(path + ": unsupported depth file type (expected .png uint16 or .npy float32)");
  }
  return depth;
}

void WriteDepthPng(const std::string& path, const cv::Mat& depth, files::Durability durability) {
  if (depth.empty() || depth.type() != CV_32FC1)
    throw std::invalid_argument(path + ": WriteDepthPng needs a non-empty CV_32FC1 depth map");
  cv::Mat out(depth.size(), CV_16U);
  for (int r = 0; r < depth.rows; ++r) {
    const float* d = depth.ptr<float>(r);
    uint16_t* o = out.ptr<uint16_t>(r);
    for (int c = 0; c < depth.cols; ++c) {
      const double v = d[c];
      o[c] = (std::isfinite(v) && v > 0) ? static_cast<uint16_t>(std::min(65535.0, std::round(v * 256.0))) : 0;
    }
  }
  // The temp name keeps the .png extension so that imwrite picks the encoder.
  files::WriteViaTempFile(path, "PNG", [&](const std::string& tmp) { return cv::imwrite(tmp, out); }, durability);
}

std::vector<DepthFilePair> MatchDepthFiles(const std::string& pred_dir, const std::string& gt_dir) {
  auto list = [](const std::string& dir, const char* what) {
    if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": " + what + " folder does not exist");
    std::map<std::string, std::string> files;
    for (const auto& e : fs::directory_iterator(dir)) {
      if (!e.is_regular_file()) continue;
      const std::string ext = Lower(e.path().extension().string());
      if (ext != ".png" && ext != ".npy") continue;
      const std::string stem = e.path().stem().string();
      if (stem.rfind(".tmp.", 0) == 0) continue;
      if (files.count(stem))
        throw std::runtime_error(dir + ": two depth files with the name '" + stem + "' (" + files[stem] + ", " +
                                 e.path().string() + ")");
      files[stem] = e.path().string();
    }
    if (files.empty()) throw std::runtime_error(dir + ": no .png or .npy depth files in the " + what + " folder");
    return files;
  };
  const auto pred = list(pred_dir, "prediction");
  const auto gt = list(gt_dir, "ground-truth");
  std::vector<DepthFilePair> pairs;
  for (const auto& [stem, path] : gt) {
    const auto it = pred.find(stem);
    if (it == pred.end())
      throw std::runtime_error("mismatched depth folders: " + pred_dir + " has " + std::to_string(pred.size()) +
                               " files, " + gt_dir + " has " + std::to_string(gt.size()) + "; no prediction for '" +
                               stem + "'");
    pairs.push_back({stem, it->second, path});
  }
  for (const auto& [stem, path] : pred)
    if (!gt.count(stem))
      throw std::runtime_error("mismatched depth folders: " + pred_dir + " has " + std::to_string(pred.size()) +
                               " files, " + gt_dir + " has " + std::to_string(gt.size()) + "; no ground truth for '" +
                               stem + "'");
  return pairs;
}

DepthSummary EvaluateDepthFolders(const std::string& pred_dir, const std::string& gt_dir,
                                  const DepthEvalOptions& options) {
  options.Check();
  std::vector<DepthImageResult> results;
  for (const auto& pair : MatchDepthFiles(pred_dir, gt_dir))
    results.push_back(
        EvaluateDepthImage(ReadDepthFile(pair.pred_path), ReadDepthFile(pair.gt_path), options, pair.gt_path));
  for (auto& r : results) r.name = fs::path(r.name).stem().string();
  return Summarize(std::move(results), options.median_scaling);
}

std::string FormatDepthTable(const DepthSummary& s) {
  std::string out;
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%10s %10s %10s %10s %10s %10s %10s\n", "abs_rel", "sq_rel", "rmse", "rmse_log",
                "a1", "a2", "a3");
  out += buf;
  const DepthMetrics& m = s.mean;
  std::snprintf(buf, sizeof(buf), "%10.4f %10.4f %10.4f %10.4f %10.4f %10.4f %10.4f\n", m.abs_rel, m.sq_rel, m.rmse,
                m.rmse_log, m.a1, m.a2, m.a3);
  out += buf;
  std::snprintf(buf, sizeof(buf), "(%lld images, %lld valid pixels)\n", static_cast<long long>(s.num_images),
                static_cast<long long>(s.num_pixels));
  out += buf;
  if (s.median_scaling) {
    std::snprintf(buf, sizeof(buf), "median scaling ratios: mean %.4f  std %.4f  median %.4f\n", s.ratio_mean,
                  s.ratio_std, s.ratio_median);
    out += buf;
  }
  return out;
}

nlohmann::json ToJson(const DepthSummary& s, bool with_images) {
  auto metrics = [](const DepthMetrics& m) {
    nlohmann::json j;
    const auto names = DepthMetrics::Names();
    const auto values = m.Values();
    for (size_t k = 0; k < names.size(); ++k) j[names[k]] = values[k];
    return j;
  };
  nlohmann::json j;
  j["metrics"] = metrics(s.mean);
  j["num_images"] = s.num_images;
  j["num_pixels"] = s.num_pixels;
  j["median_scaling"] = s.median_scaling;
  j["ratio"] = {{"mean", s.ratio_mean}, {"std", s.ratio_std}, {"median", s.ratio_median}};
  if (with_images) {
    j["images"] = nlohmann::json::array();
    for (const auto& im : s.images)
      j["images"].push_back({{"name", im.name},
                             {"valid_pixels", im.valid_pixels},
                             {"scale_ratio", im.scale_ratio},
                             {"metrics", metrics(im.metrics)}});
  }
  return j;
}

}  // namespace rdvo::eval
