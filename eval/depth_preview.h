// The colour-mapped inverse-depth picture rdvo shows people: `rdvo infer`'s out/preview/*.png and the
// depth images of `rdvo train`'s TensorBoard events.
#pragma once

#include <opencv2/core.hpp>

namespace rdvo::eval {

// inv_depth: CV_32F inverse depth (1/m). Scaled so that its 95th percentile is the top of the MAGMA
// colour map (near = bright), clipped above; returns CV_8UC3 BGR.
cv::Mat InverseDepthPreview(const cv::Mat& inv_depth);

}  // namespace rdvo::eval
