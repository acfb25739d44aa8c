// .npy reader/writer: round trips, header layout numpy accepts, and clear errors.
#include "eval/npy.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include <cstring>
#include <fstream>

#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

using rdvo::testing::TempDir;

TEST(Npy, ImageRoundTrip) {
  TempDir tmp("npy");
  cv::Mat m(7, 5, CV_32F);
  for (int i = 0; i < 35; ++i) m.ptr<float>()[i] = 0.25f * i - 3.0f;
  const std::string p = (tmp / "a.npy").string();
  WriteNpyImage(p, m);
  const NpyArray a = ReadNpy(p);
  EXPECT_EQ(a.dtype, "<f4");
  ASSERT_EQ(a.shape, (std::vector<int64_t>{7, 5}));
  const cv::Mat back = ReadNpyImage(p);
  ASSERT_EQ(back.rows, 7);
  ASSERT_EQ(back.cols, 5);
  EXPECT_EQ(cv::norm(back, m, cv::NORM_INF), 0.0);
  // Header + data: 10-byte preamble + header padded so that data starts at a multiple of 64.
  std::ifstream in(p, std::ios::binary | std::ios::ate);
  EXPECT_EQ(static_cast<int64_t>(in.tellg()), 128 + 35 * 4);
}

TEST(Npy, OtherDtypesAndShapes) {
  TempDir tmp("npy");
  NpyArray a;
  a.dtype = "<u2";
  a.shape = {1, 2, 3};
  const uint16_t v[6] = {0, 1, 256, 512, 65535, 7};
  a.data.resize(12);
  std::memcpy(a.data.data(), v, 12);
  WriteNpy((tmp / "u.npy").string(), a);
  const cv::Mat m = ReadNpyImage((tmp / "u.npy").string());
  EXPECT_EQ(m.rows, 2);
  EXPECT_EQ(m.cols, 3);
  EXPECT_EQ(m.at<float>(1, 1), 65535.0f);
  NpyArray d;
  d.dtype = "<f8";
  d.shape = {4};
  const double dv[4] = {1.5, -2, 3, 1e300};
  d.data.resize(32);
  std::memcpy(d.data.data(), dv, 32);
  WriteNpy((tmp / "d.npy").string(), d);
  const NpyArray back = ReadNpy((tmp / "d.npy").string());
  EXPECT_EQ(back.shape, (std::vector<int64_t>{4}));
  EXPECT_EQ(back.ToDouble()[3], 1e300);
  EXPECT_THROW(ReadNpyImage((tmp / "d.npy").string()), std::runtime_error);  // 1-D is not an image
}

TEST(Npy, Errors) {
  TempDir tmp("npy");
  auto expect = [&](const std::string& file, const std::string& needle) {
    try {
      ReadNpy((tmp / file).string());
      ADD_FAILURE() << file;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    }
  };
  expect("missing.npy", "cannot open");
  std::ofstream(tmp / "bad.npy") << "hello world";
  expect("bad.npy", "bad magic");
  cv::Mat m(4, 4, CV_32F, cv::Scalar(1));
  WriteNpyImage((tmp / "t.npy").string(), m);
  std::filesystem::resize_file(tmp / "t.npy", 128 + 10);
  expect("t.npy", "truncated");
}

}  // namespace
}  // namespace rdvo::eval
