// Plot writer: files exist, PNG has the requested size and coloured pixels, SVG carries the polyline.
#include "eval/plot.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <fstream>
#include <sstream>

#include "tests/test_util.h"

namespace rdvo::eval {
namespace {

TEST(Plot, WritesPngAndSvg) {
  rdvo::testing::TempDir tmp("plot");
  PlotSeries a{"gt", {{0, 0}, {10, 5}, {20, 0}}, 0, 0, 255};
  PlotSeries b{"pred", {{0, 0}, {10, 6}}, 255, 0, 0, true};
  PlotOptions o;
  o.title = "top view";
  o.width = 400;
  o.height = 300;
  o.equal_aspect = true;
  WriteLinePlot((tmp / "traj").string(), {a, b}, o);
  const cv::Mat img = cv::imread((tmp / "traj.png").string());
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 400);
  EXPECT_EQ(img.rows, 300);
  int blue = 0, red = 0;
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c) {
      const auto p = img.at<cv::Vec3b>(r, c);
      blue += (p[0] > 200 && p[1] < 60 && p[2] < 60);
      red += (p[2] > 200 && p[1] < 60 && p[0] < 60);
    }
  EXPECT_GT(blue, 100);
  EXPECT_GT(red, 50);
  std::ifstream in(tmp / "traj.svg");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string svg = ss.str();
  EXPECT_EQ(svg.rfind("<svg", 0), 0u);
  EXPECT_NE(svg.find("stroke=\"#0000ff\""), std::string::npos);
  EXPECT_NE(svg.find(">top view</text>"), std::string::npos);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  EXPECT_THROW(WriteLinePlot((tmp / "e").string(), {}, o), std::invalid_argument);
}

TEST(Plot, NiceTicks) {
  EXPECT_EQ(NiceTicks(0, 100, 5), (std::vector<double>{0, 20, 40, 60, 80, 100}));
  EXPECT_EQ(NiceTicks(-3, 7, 5), (std::vector<double>{-2, 0, 2, 4, 6}));
}

}  // namespace
}  // namespace rdvo::eval
