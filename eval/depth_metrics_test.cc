// Depth metrics: hand-computed cases, crops, file IO, errors, and agreement with an independent NumPy
// implementation (eval/depth_metrics_ref.py) on random inputs.
#include "eval/depth_metrics.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <fstream>
#include <random>

#include "eval/npy.h"
#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

using rdvo::testing::RunCommand;
using rdvo::testing::TempDir;
using rdvo::testing::ExpectError;


DepthEvalOptions NoCrop() {
  DepthEvalOptions o;
  o.crop = DepthCrop::kNone;
  return o;
}

TEST(DepthMetrics, HandComputedConstantRatio) {
  const cv::Mat gt(4, 6, CV_32F, cv::Scalar(10.0f));
  const cv::Mat pred(4, 6, CV_32F, cv::Scalar(12.5f));
  const DepthImageResult r = EvaluateDepthImage(pred, gt, NoCrop());
  EXPECT_EQ(r.valid_pixels, 24);
  EXPECT_NEAR(r.metrics.abs_rel, 0.25, 1e-12);
  EXPECT_NEAR(r.metrics.sq_rel, 0.625, 1e-12);
  EXPECT_NEAR(r.metrics.rmse, 2.5, 1e-12);
  EXPECT_NEAR(r.metrics.rmse_log, std::log(1.25), 1e-7);
  EXPECT_EQ(r.metrics.a1, 0.0);  // 1.25 is not < 1.25
  EXPECT_EQ(r.metrics.a2, 1.0);
  EXPECT_EQ(r.metrics.a3, 1.0);
}

TEST(DepthMetrics, InvalidGtPixelsAreIgnoredAndPredIsClamped) {
  cv::Mat gt(2, 2, CV_32F, cv::Scalar(20.0f));
  gt.at<float>(0, 0) = 0.0f;   // missing
  gt.at<float>(0, 1) = 90.0f;  // beyond max_depth
  cv::Mat pred(2, 2, CV_32F, cv::Scalar(200.0f));  // clamped to 80
  const DepthImageResult r = EvaluateDepthImage(pred, gt, NoCrop());
  EXPECT_EQ(r.valid_pixels, 2);
  EXPECT_NEAR(r.metrics.abs_rel, 3.0, 1e-12);  // |20 - 80| / 20
  EXPECT_NEAR(r.metrics.rmse, 60.0, 1e-12);
  EXPECT_EQ(r.metrics.a3, 0.0);
}

TEST(DepthMetrics, MedianScalingRemovesAGlobalScale) {
  cv::Mat gt(8, 8, CV_32F);
  cv::randu(gt, 2.0, 50.0);
  const cv::Mat pred = gt * 0.2;
  DepthEvalOptions o = NoCrop();
  const DepthImageResult unscaled = EvaluateDepthImage(pred, gt, o);
  EXPECT_NEAR(unscaled.metrics.abs_rel, 0.8, 1e-6);
  o.median_scaling = true;
  const DepthImageResult r = EvaluateDepthImage(pred, gt, o);
  EXPECT_NEAR(r.scale_ratio, 5.0, 1e-5);
  EXPECT_NEAR(r.metrics.abs_rel, 0.0, 1e-6);
  EXPECT_EQ(r.metrics.a1, 1.0);
  const DepthSummary s = Summarize({r, r}, true);
  EXPECT_NEAR(s.ratio_mean, 5.0, 1e-5);
  EXPECT_NEAR(s.ratio_std, 0.0, 1e-9);
  EXPECT_EQ(s.num_images, 2);
}

TEST(DepthMetrics, CropSizesOnKittiResolution) {
  // garg on 375 x 1242: rows [153, 371), cols [44, 1197).
  EXPECT_EQ(cv::countNonZero(CropMask(375, 1242, DepthCrop::kGarg)), (371 - 153) * (1197 - 44));
  const cv::Mat garg = CropMask(375, 1242, DepthCrop::kGarg);
  EXPECT_EQ(garg.at<uint8_t>(153, 44), 255);
  EXPECT_EQ(garg.at<uint8_t>(152, 44), 0);
  EXPECT_EQ(garg.at<uint8_t>(370, 1196), 255);
  EXPECT_EQ(garg.at<uint8_t>(371, 1196), 0);
  // eigen: rows [124, 342), cols [44, 1197).
  EXPECT_EQ(cv::countNonZero(CropMask(375, 1242, DepthCrop::kEigen)), (342 - 124) * (1197 - 44));
  EXPECT_EQ(cv::countNonZero(CropMask(375, 1242, DepthCrop::kNone)), 375 * 1242);
}

TEST(DepthMetrics, PredictionIsResizedToGt) {
  const cv::Mat gt(20, 40, CV_32F, cv::Scalar(10.0f));
  const cv::Mat pred(5, 10, CV_32F, cv::Scalar(11.0f));
  const DepthImageResult r = EvaluateDepthImage(pred, gt, NoCrop());
  EXPECT_EQ(r.valid_pixels, 800);
  EXPECT_NEAR(r.metrics.abs_rel, 0.1, 1e-6);
}

TEST(DepthMetrics, RejectsBadInput) {
  const cv::Mat gt(4, 4, CV_32F, cv::Scalar(10.0f));
  cv::Mat nan_pred(4, 4, CV_32F, cv::Scalar(1.0f));
  nan_pred.at<float>(2, 2) = std::nanf("");
  ExpectError([&] { EvaluateDepthImage(nan_pred, gt, NoCrop(), "x"); }, "x: prediction contains NaN");
  ExpectError([&] { EvaluateDepthImage(cv::Mat(), gt, NoCrop(), "x"); }, "x: empty prediction");
  ExpectError([&] { EvaluateDepthImage(gt, cv::Mat(), NoCrop(), "x"); }, "x: empty ground truth");
  ExpectError([&] { EvaluateDepthImage(gt, cv::Mat(4, 4, CV_32F, cv::Scalar(0.0f)), NoCrop(), "x"); },
              "x: no valid ground-truth pixel");
  ExpectError([&] { Summarize({}, false); }, "no images");
  DepthEvalOptions bad;
  bad.min_depth = 90;
  ExpectError([&] { bad.Check(); }, "min_depth < max_depth");
}

TEST(DepthMetrics, Png16RoundTripAndFolders) {
  TempDir tmp("depth");
  std::filesystem::create_directories(tmp / "pred");
  std::filesystem::create_directories(tmp / "gt");
  cv::Mat d(6, 9, CV_32F);
  cv::randu(d, 0.5, 39.0);
  d.at<float>(0, 0) = 0.0f;
  WriteDepthPng((tmp / "gt" / "000001.png").string(), d);
  const cv::Mat back = ReadDepthFile((tmp / "gt" / "000001.png").string());
  EXPECT_LE(cv::norm(back, d, cv::NORM_INF), 0.5 / 256 + 1e-6);
  EXPECT_EQ(back.at<float>(0, 0), 0.0f);
  const cv::Mat raw = cv::imread((tmp / "gt" / "000001.png").string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(raw.type(), CV_16UC1);
  EXPECT_EQ(raw.at<uint16_t>(1, 1), static_cast<uint16_t>(std::lround(d.at<float>(1, 1) * 256)));

  // Prediction as .npy matched to the PNG by name.
  WriteNpyImage((tmp / "pred" / "000001.npy").string(), back * 2.0);
  DepthSummary s = EvaluateDepthFolders((tmp / "pred").string(), (tmp / "gt").string(), NoCrop());
  EXPECT_EQ(s.num_images, 1);
  EXPECT_EQ(s.num_pixels, 6 * 9 - 1);
  EXPECT_NEAR(s.mean.abs_rel, 1.0, 1e-5);  // pred = 2 gt
  // Mismatched folder contents, missing folder, NaN in a file.
  WriteDepthPng((tmp / "gt" / "000002.png").string(), d);
  ExpectError([&] { EvaluateDepthFolders((tmp / "pred").string(), (tmp / "gt").string(), NoCrop()); },
              "no prediction for '000002'");
  ExpectError([&] { MatchDepthFiles((tmp / "nope").string(), (tmp / "gt").string()); }, "does not exist");
  std::filesystem::create_directories(tmp / "empty");
  ExpectError([&] { MatchDepthFiles((tmp / "empty").string(), (tmp / "gt").string()); }, "no .png or .npy");
  cv::Mat n = d.clone();
  n.at<float>(3, 3) = std::nanf("");
  WriteNpyImage((tmp / "nan.npy").string(), n);
  ExpectError([&] { ReadDepthFile((tmp / "nan.npy").string()); }, "nan.npy: depth contains NaN");
  ExpectError([&] { ReadDepthFile((tmp / "gone.png").string()); }, "gone.png: depth file does not exist");
  cv::imwrite((tmp / "rgb.png").string(), cv::Mat(3, 3, CV_8UC3, cv::Scalar(1, 2, 3)));
  ExpectError([&] { ReadDepthFile((tmp / "rgb.png").string()); }, "single-channel uint16");
}

bool HaveNumpy() {
  return std::filesystem::exists("/usr/bin/python3") &&
         RunCommand("/usr/bin/python3 -c 'import numpy'").exit_code == 0;
}

// Random GT (with holes and out-of-range values) and predictions, some at a lower resolution.
void MakeRandomSet(const std::filesystem::path& dir, int n_images, bool resize, unsigned seed) {
  std::filesystem::create_directories(dir / "pred");
  std::filesystem::create_directories(dir / "gt");
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int i = 0; i < n_images; ++i) {
    const int h = 30 + 7 * i, w = 90 + 11 * i;
    cv::Mat gt(h, w, CV_32F), pred;
    for (int k = 0; k < h * w; ++k) {
      const float x = u(rng);
      gt.ptr<float>()[k] = x < 0.3f ? 0.0f : (x > 0.97f ? 85.0f + 10 * u(rng) : 1.0f + 80.0f * u(rng));
    }
    if (resize) {
      pred = cv::Mat(h / 2 + 1, w / 3 + 2, CV_32F);
    } else {
      pred = cv::Mat(h, w, CV_32F);
    }
    for (int k = 0; k < pred.rows * pred.cols; ++k) pred.ptr<float>()[k] = 0.0005f + 120.0f * u(rng) * u(rng);
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.npy", i);
    WriteNpyImage((dir / "gt" / name).string(), gt);
    WriteNpyImage((dir / "pred" / name).string(), pred);
  }
}

nlohmann::json RunReference(const std::filesystem::path& dir, const DepthEvalOptions& o) {
  const std::string cmd = "/usr/bin/python3 " + (rdvo::testing::SourceDir() / "eval").string() + "/depth_metrics_ref.py --pred " +
                          (dir / "pred").string() + " --gt " + (dir / "gt").string() + " --crop " +
                          ToString(o.crop) + (o.median_scaling ? " --median-scaling" : "") + " 2>/dev/null";
  const auto r = RunCommand(cmd);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return nlohmann::json::parse(r.output);
}

void CompareWithReference(bool resize, DepthCrop crop, bool median, double tol) {
  TempDir tmp("depth_ref");
  MakeRandomSet(tmp.path(), 4, resize, 17 + static_cast<unsigned>(crop) + 5 * median);
  DepthEvalOptions o;
  o.crop = crop;
  o.median_scaling = median;
  const DepthSummary s = EvaluateDepthFolders((tmp / "pred").string(), (tmp / "gt").string(), o);
  const nlohmann::json ref = RunReference(tmp.path(), o);
  const auto names = DepthMetrics::Names();
  const auto values = s.mean.Values();
  ASSERT_EQ(ref["images"].size(), s.images.size());
  for (size_t k = 0; k < names.size(); ++k)
    EXPECT_NEAR(values[k], ref["metrics"][names[k]].get<double>(), tol) << names[k];
  for (size_t i = 0; i < s.images.size(); ++i) {
    EXPECT_EQ(s.images[i].valid_pixels, ref["images"][i]["valid_pixels"].get<int64_t>());
    EXPECT_NEAR(s.images[i].scale_ratio, ref["images"][i]["scale_ratio"].get<double>(), tol);
  }
  EXPECT_NEAR(s.ratio_std, ref["ratio"]["std"].get<double>(), tol);
  EXPECT_NEAR(s.ratio_mean, ref["ratio"]["mean"].get<double>(), tol);
}

TEST(DepthMetrics, AgreesWithNumpyReference) {
  RDVO_REQUIRE_PREREQUISITE(HaveNumpy(), "/usr/bin/python3 with numpy (the NumPy cross-check)");
  CompareWithReference(false, DepthCrop::kGarg, false, 1e-6);
  CompareWithReference(false, DepthCrop::kNone, true, 1e-6);
  CompareWithReference(false, DepthCrop::kEigen, true, 1e-6);
}

TEST(DepthMetrics, AgreesWithNumpyReferenceWithResize) {
  RDVO_REQUIRE_PREREQUISITE(HaveNumpy(), "/usr/bin/python3 with numpy (the NumPy cross-check)");
  CompareWithReference(true, DepthCrop::kGarg, true, 1e-6);
  CompareWithReference(true, DepthCrop::kNone, false, 1e-6);
}

}  // namespace
}  // namespace rdvo::eval
