// Keyframe selection and window tables.
#pragma once

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <cstdint>
#include <functional>
#include <vector>

namespace rdvo::preprocess {

// Keeps the first frame, then frame j when ||c_j - c_last_kept|| >= min_baseline (metres).
// Returns the kept positions (indices into camera_centres), increasing.
std::vector<int> SelectKeyframesByBaseline(const std::vector<Eigen::Vector3d>& camera_centres, double min_baseline);

// Image-motion rule for sequences without poses: keeps the first frame, then frame j when the median
// Lucas-Kanade flow magnitude (cv::calcOpticalFlowPyrLK of up to 300 Shi-Tomasi corners of the last
// kept frame) is >= min_flow_px. load_gray(i) returns frame i as CV_8UC1. min_flow_px <= 0 keeps all.
std::vector<int> SelectKeyframesByFlow(int num_frames, const std::function<cv::Mat(int)>& load_gray,
                                       double min_flow_px);
// Median flow magnitude (pixels) from `a` to `b` (both CV_8UC1); 0 when no corner can be tracked.
double MedianSparseFlow(const cv::Mat& a, const cv::Mat& b);

// Windows of seq_len consecutive kept frames starting at 0, stride, 2·stride, ...
std::vector<std::vector<int32_t>> MakeWindows(int num_kept, int seq_len, int stride);

}  // namespace rdvo::preprocess
