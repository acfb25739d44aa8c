// Depth evaluation with the Eigen et al. protocol as SfMLearner / monodepth2 compute it.
//
// Per image: valid = min_depth < gt < max_depth inside the crop; the prediction (depth in metres) is
// resized to the GT size (bilinear with half-pixel centres and edge clamping, i.e.
// cv::resize INTER_LINEAR's sampling, in double precision, stored as float32), optionally scaled by
// median(gt)/median(pred) over the valid pixels (numpy median: mean of the two middle values for an even
// count), clamped to [min_depth, max_depth], and scored; metrics are then averaged over images.
// Crops (rows x cols as fractions of the GT size, truncated to integers like numpy's astype(int32)):
//   garg : rows [0.40810811 H, 0.99189189 H), cols [0.03594771 W, 0.96405229 W)
//   eigen: rows [0.3324324 H, 0.91351351 H),  cols [0.0359477 W, 0.96405229 W)
//   none : the whole image.
#pragma once

#include <opencv2/core/mat.hpp>

#include "common/atomic_file.h"

#include <cstdint>
#include <string>
#include <vector>

namespace rdvo::eval {

// np.median of a non-empty list: the middle value, or the mean of the two middle ones for an even count.
double NumpyMedian(std::vector<double> v);

enum class DepthCrop { kNone, kGarg, kEigen };
DepthCrop ParseDepthCrop(const std::string& name);  // "none" | "garg" | "eigen"
std::string ToString(DepthCrop crop);

struct DepthEvalOptions {
  double min_depth = 1e-3;
  double max_depth = 80.0;
  DepthCrop crop = DepthCrop::kGarg;
  bool median_scaling = false;

  void Check() const;  // 0 < min_depth < max_depth, finite
};

struct DepthMetrics {
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0, a2 = 0, a3 = 0;

  static std::vector<std::string> Names();  // abs_rel sq_rel rmse rmse_log a1 a2 a3
  std::vector<double> Values() const;
};

struct DepthImageResult {
  std::string name;
  DepthMetrics metrics;
  int64_t valid_pixels = 0;
  double scale_ratio = 1.0;  // median(gt)/median(pred) when median scaling is on, else 1
};

struct DepthSummary {
  DepthMetrics mean;  // per-image metrics averaged over images
  int64_t num_images = 0;
  int64_t num_pixels = 0;
  bool median_scaling = false;
  double ratio_mean = 1.0, ratio_std = 0.0, ratio_median = 1.0;  // population std (np.std)
  std::vector<DepthImageResult> images;
};

// Crop mask (CV_8U, 255 inside) for an image of the given size.
cv::Mat CropMask(int height, int width, DepthCrop crop);

// pred: CV_32F depth in metres, any size (resized to gt); gt: CV_32F metres, 0 = missing.
// Throws std::invalid_argument (prefixed with `name`) on empty inputs, non-finite values or no valid pixel.
DepthImageResult EvaluateDepthImage(const cv::Mat& pred, const cv::Mat& gt, const DepthEvalOptions& options,
                                    const std::string& name = "image");

// Averages per-image results (throws on an empty list).
DepthSummary Summarize(std::vector<DepthImageResult> images, bool median_scaling);

// Reads a depth file: *.png (uint16, value / 256, 0 = missing) or *.npy (float32/float64 metres) -> CV_32F.
// Throws naming the file when missing, unreadable, of another type or containing NaN/Inf.
cv::Mat ReadDepthFile(const std::string& path);
// Writes CV_32F metres as uint16 PNG (round(Z * 256), clamped to [0, 65535]; non-finite or <= 0 -> 0),
// atomically (common/atomic_file.h).
void WriteDepthPng(const std::string& path, const cv::Mat& depth,
                   files::Durability durability = files::Durability::kSync);

struct DepthFilePair {
  std::string name;  // shared file stem
  std::string pred_path, gt_path;
};
// Pairs *.png / *.npy files of two folders by file stem. Throws when a folder is missing or empty, when a
// stem appears twice in one folder, or when the two folders' stems differ (naming the first unmatched one).
std::vector<DepthFilePair> MatchDepthFiles(const std::string& pred_dir, const std::string& gt_dir);

// MatchDepthFiles + ReadDepthFile + EvaluateDepthImage + Summarize.
DepthSummary EvaluateDepthFolders(const std::string& pred_dir, const std::string& gt_dir,
                                  const DepthEvalOptions& options);

// Fixed-width table (one header line, one value line) as monodepth2 prints it.
std::string FormatDepthTable(const DepthSummary& summary);

}  // namespace rdvo::eval

#include <nlohmann/json.hpp>

namespace rdvo::eval {
// {"metrics": {...}, "num_images", "num_pixels", "median_scaling", "ratio": {"mean", "std", "median"},
//  "images": [{"name", "valid_pixels", "scale_ratio", "metrics"}]} (images only when with_images).
nlohmann::json ToJson(const DepthSummary& summary, bool with_images = false);
}  // namespace rdvo::eval
