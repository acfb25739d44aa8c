// Area-averaging downscale of 8-bit images, pixel for pixel what cv::resize(INTER_AREA) returns, faster.
//
// For a non-integer downscale (KITTI's 1241x376 or 1242x375 -> 416x128) OpenCV's INTER_AREA walks a
// table of (source pixel, destination pixel, weight) entries with a read-modify-write of the destination
// sum per entry: 0.63 ms a gray KITTI frame here, a fifth of the PNG decode (BENCHMARKS "Preprocessing").
// ResizeArea computes the same sums in the same order (each destination pixel's horizontal taps left to
// right in float, then the rows' weighted sum top to bottom, rounded half to even) with the taps held
// per destination pixel, so the result is bit-identical (area_resize_test compares with cv::resize on
// real KITTI frames and on random images of many sizes and channel counts).
//
// Only the non-integer downscale is computed here; an upscale in either direction (INTER_AREA is then
// bilinear) and an integer factor (OpenCV's own vectorised path) go to cv::resize.
#pragma once

#include <opencv2/core.hpp>

namespace rdvo::preprocess {

// `src`: CV_8UC1..CV_8UC4, any size. Returns a new width x height image of the same type (a copy when
// the size is unchanged).
cv::Mat ResizeArea(const cv::Mat& src, int width, int height);

}  // namespace rdvo::preprocess
