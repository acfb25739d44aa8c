// ResizeArea against its reference, cv::resize(INTER_AREA): bit for bit, on the real KITTI frames
// (gray odometry, colour raw) at the sizes users train on and on random images of many shapes.
#include "preprocess/area_resize.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

cv::Mat Reference(const cv::Mat& src, int width, int height) {
  cv::Mat out;
  cv::resize(src, out, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  return out;
}

// Differing pixels (0 = identical); also checks type and size.
int Mismatches(const cv::Mat& got, const cv::Mat& want) {
  EXPECT_EQ(got.type(), want.type());
  EXPECT_EQ(got.size(), want.size());
  if (got.type() != want.type() || got.size() != want.size()) return -1;
  cv::Mat diff;
  cv::absdiff(got, want, diff);
  return cv::countNonZero(diff.reshape(1));
}

TEST(ResizeArea, EqualsOpenCvOnKittiFrames) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const std::vector<fs::path> files = {
      data / "kitti_odom_seq/KITTI_sequence_1/image_r/000006.png",                              // gray 1241x376
      data / "kitti_raw_tiny/2011_09_26/2011_09_26_drive_0023_sync/image_03/data/0000000002.png"};  // colour
  for (const fs::path& f : files) {
    SCOPED_TRACE(f.string());
    ASSERT_TRUE(fs::exists(f));
    for (const int flags : {cv::IMREAD_UNCHANGED, cv::IMREAD_COLOR}) {
      const cv::Mat src = cv::imread(f.string(), flags);
      ASSERT_FALSE(src.empty());
      for (const cv::Size size : {cv::Size(416, 128), cv::Size(640, 192), cv::Size(832, 256), cv::Size(1024, 320),
                                  cv::Size(207, 64)}) {
        SCOPED_TRACE(std::to_string(src.channels()) + " channels -> " + std::to_string(size.width) + "x" +
                     std::to_string(size.height));
        EXPECT_EQ(Mismatches(ResizeArea(src, size.width, size.height), Reference(src, size.width, size.height)), 0);
      }
    }
  }
}

TEST(ResizeArea, EqualsOpenCvOnRandomImages) {
  std::mt19937 rng(7);
  int own_path = 0;  // cases that went through ResizeArea's own code, not cv::resize
  for (int i = 0; i < 400; ++i) {
    std::uniform_int_distribution<int> size(1, 260), channels(1, 4);
    const int sw = size(rng), sh = size(rng), cn = channels(rng);
    const int dw = std::uniform_int_distribution<int>(1, sw)(rng), dh = std::uniform_int_distribution<int>(1, sh)(rng);
    cv::Mat src(sh, sw, CV_8UC(cn));
    cv::randu(src, 0, 256);
    if (i % 3 == 0) cv::GaussianBlur(src, src, cv::Size(3, 3), 0);  // smooth content as well as noise
    SCOPED_TRACE(std::to_string(sw) + "x" + std::to_string(sh) + "x" + std::to_string(cn) + " -> " +
                 std::to_string(dw) + "x" + std::to_string(dh));
    ASSERT_EQ(Mismatches(ResizeArea(src, dw, dh), Reference(src, dw, dh)), 0);
    own_path += (sw % dw != 0 || sh % dh != 0);
  }
  EXPECT_GT(own_path, 300);
}

// The tables are kept per thread for the last sizes: changing any one of the four sizes alone must
// rebuild them.
TEST(ResizeArea, EachSizeChangeAloneIsFollowed) {
  cv::Mat big(380, 1244, CV_8UC1);
  cv::randu(big, 0, 256);
  const struct { int src_cols, src_rows, width, height; } steps[] = {
      {1241, 376, 416, 128}, {1241, 376, 416, 100}, {1241, 376, 400, 100}, {1243, 376, 400, 100},
      {1243, 379, 400, 100}, {1243, 379, 400, 100}, {1241, 376, 416, 128}};
  for (const auto& s : steps) {
    const cv::Mat src = big(cv::Rect(0, 0, s.src_cols, s.src_rows));
    SCOPED_TRACE(std::to_string(s.src_cols) + "x" + std::to_string(s.src_rows) + " -> " + std::to_string(s.width) +
                 "x" + std::to_string(s.height));
    EXPECT_EQ(Mismatches(ResizeArea(src, s.width, s.height), Reference(src, s.width, s.height)), 0);
  }
}

TEST(ResizeArea, SaturatedAndConstantImagesStayExact) {
  // All-255 images: the weights sum to 1 only up to float rounding, and the rounding must match.
  for (const int v : {0, 1, 128, 254, 255}) {
    const cv::Mat src(376, 1241, CV_8UC3, cv::Scalar::all(v));
    const cv::Mat got = ResizeArea(src, 416, 128);
    EXPECT_EQ(Mismatches(got, Reference(src, 416, 128)), 0) << v;
    EXPECT_EQ(cv::norm(got, cv::NORM_INF), v);
  }
}

TEST(ResizeArea, UpscaleIntegerFactorAndSameSizeGoThroughOpenCv) {
  cv::Mat src(40, 60, CV_8UC3);
  cv::randu(src, 0, 256);
  for (const cv::Size s : {cv::Size(120, 80), cv::Size(30, 20), cv::Size(15, 10), cv::Size(60, 40), cv::Size(90, 20)})
    EXPECT_EQ(Mismatches(ResizeArea(src, s.width, s.height), Reference(src, s.width, s.height)), 0) << s;
  const cv::Mat same = ResizeArea(src, 60, 40);
  EXPECT_NE(same.data, src.data);  // a copy
}

TEST(ResizeArea, RejectsWhatItCannotResize) {
  EXPECT_THROW(ResizeArea(cv::Mat(10, 10, CV_16UC1, cv::Scalar(0)), 5, 5), std::invalid_argument);
  EXPECT_THROW(ResizeArea(cv::Mat(10, 10, CV_8UC1, cv::Scalar(0)), 0, 5), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::preprocess
