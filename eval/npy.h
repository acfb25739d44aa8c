// Minimal NumPy .npy reader/writer (format versions 1.0-3.0, little-endian, C order) for float32/float64
// and (u)int8/16/32/64 arrays. Enough for depth maps and small tensors; no object arrays, no Fortran order.
#pragma once

#include <opencv2/core/mat.hpp>

#include "common/atomic_file.h"

#include <cstdint>
#include <string>
#include <vector>

namespace rdvo::eval {

struct NpyArray {
  std::string dtype;             // numpy descr, e.g. "<f4", "<f8", "<u2", "|u1"
  std::vector<int64_t> shape;    // C order
  std::vector<char> data;        // raw little-endian bytes, prod(shape) * item size

  int64_t numel() const;
  size_t item_size() const;
  // All elements converted to double (throws for unsupported dtypes).
  std::vector<double> ToDouble() const;
};

// Throws std::runtime_error naming the file on any malformed header, unsupported dtype, Fortran order
// or truncated data.
NpyArray ReadNpy(const std::string& path);
// Writes atomically (common/atomic_file.h). data.size() must equal prod(shape) * item size of dtype.
void WriteNpy(const std::string& path, const NpyArray& array,
              files::Durability durability = files::Durability::kSync);

// A 2-D depth map [H, W] (also [1, H, W], [H, W, 1]) of float32/float64/uint16 -> CV_32F.
// uint16 arrays are taken as raw values (no /256 scaling).
cv::Mat ReadNpyImage(const std::string& path);
// CV_32F single-channel -> float32 [H, W].
void WriteNpyImage(const std::string& path, const cv::Mat& image,
                   files::Durability durability = files::Durability::kSync);

}  // namespace rdvo::eval
