#include "eval/depth_preview.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <vector>

namespace rdvo::eval {

cv::Mat InverseDepthPreview(const cv::Mat& inv_depth) {
  std::vector<float> v(inv_depth.begin<float>(), inv_depth.end<float>());
  std::nth_element(v.begin(), v.begin() + v.size() * 95 / 100, v.end());
  const double hi = std::max(1e-6f, v[v.size() * 95 / 100]);
  cv::Mat u8, colour;
  inv_depth.convertTo(u8, CV_8U, 255.0 / hi);
  cv::applyColorMap(u8, colour, cv::COLORMAP_MAGMA);
  return colour;
}

}  // namespace rdvo::eval
