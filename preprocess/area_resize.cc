#include "preprocess/area_resize.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#if defined(__SSE2__)
#include <immintrin.h>
#endif

// Built with -ffp-contract=off (preprocess/CMakeLists.txt): a fused multiply-add would round differently
// from OpenCV's separate multiply and add.

namespace rdvo::preprocess {
namespace {

// One axis of the area filter: destination index d averages source indices first[d] .. first[d]+taps-1
// with weights weight[d*taps + t]. OpenCV's weights, and in OpenCV's order; a destination with fewer
// taps than `taps` has zero weights at the start or the end of its window (x + 0*s == x exactly, so the
// padding does not change a single rounding).
struct AxisTaps {
  int taps = 0;
  std::vector<int> first;
  std::vector<float> weight;
};

// The cell of destination index d is [d*scale, d*scale + scale) in source coordinates, scale the inverse
// of OpenCV's dsize/ssize factor (computed as it does, in double). Each source pixel contributes the part
// of it inside the cell divided by the cell's width; a partial pixel of at most 1e-3 is left out, and the
// last cell is clipped to the image, as in cv::resize.
AxisTaps AreaTaps(int ssize, int dsize) {
  const double scale = 1.0 / (static_cast<double>(dsize) / ssize);
  std::vector<std::vector<std::pair<int, float>>> cells(dsize);
  for (int d = 0; d < dsize; ++d) {
    const double begin = d * scale, end = begin + scale;
    const double cell = std::min(scale, ssize - begin);
    int hi = std::min(static_cast<int>(std::floor(end)), ssize - 1);
    const int lo = std::min(static_cast<int>(std::ceil(begin)), hi);
    auto& c = cells[d];
    if (lo - begin > 1e-3) c.emplace_back(lo - 1, static_cast<float>((lo - begin) / cell));
    for (int s = lo; s < hi; ++s) c.emplace_back(s, static_cast<float>(1.0 / cell));
    if (end - hi > 1e-3) c.emplace_back(hi, static_cast<float>(std::min(std::min(end - hi, 1.0), cell) / cell));
  }
  AxisTaps t;
  for (const auto& c : cells) t.taps = std::max(t.taps, static_cast<int>(c.size()));
  t.first.resize(dsize);
  t.weight.assign(static_cast<size_t>(dsize) * t.taps, 0.f);
  for (int d = 0; d < dsize; ++d) {
    const auto& c = cells[d];
    if (c.empty()) throw std::logic_error("ResizeArea: empty cell");
    for (size_t k = 1; k < c.size(); ++k)
      if (c[k].first != c[k - 1].first + 1) throw std::logic_error("ResizeArea: cell taps not contiguous");
    // Shift the window left where it would run past the image; the padding weights then lead.
    const int first = std::min(c.front().first, ssize - t.taps);
    t.first[d] = first;
    for (const auto& [s, w] : c) t.weight[static_cast<size_t>(d) * t.taps + (s - first)] = w;
  }
  return t;
}

inline uint8_t RoundToU8(float v) {
#if defined(__SSE2__)
  const int i = _mm_cvtss_si32(_mm_set_ss(v));  // round half to even, as cvRound
#else
  const int i = static_cast<int>(std::lrint(v));
#endif
  return static_cast<uint8_t>(i < 0 ? 0 : i > 255 ? 255 : i);
}

// Horizontal sums of destination pixels [begin, end) of one source row (one channel).
void HorizontalScalar(const uint8_t* src, const AxisTaps& x, int begin, int end, float* out) {
  const int taps = x.taps;
  for (int d = begin; d < end; ++d) {
    const uint8_t* s = src + x.first[d];
    const float* w = x.weight.data() + static_cast<size_t>(d) * taps;
    float acc = 0.f;
    for (int t = 0; t < taps; ++t) acc = acc + static_cast<float>(s[t]) * w[t];
    out[d] = acc;
  }
}

// Rows `window` (y.taps of them, `len` sums each) weighted by `wy` and rounded, elements [begin, len).
void VerticalScalar(const float* const* window, const float* wy, int taps, int begin, int len, uint8_t* dst) {
  for (int i = begin; i < len; ++i) {
    float sum = wy[0] * window[0][i];
    for (int t = 1; t < taps; ++t) sum = sum + wy[t] * window[t][i];
    dst[i] = RoundToU8(sum);
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#define RDVO_AREA_AVX2 1
// The x axis as groups of 4 destination pixels whose taps all lie in 16 source bytes from base[g]: one
// 16-byte load, then per tap a byte shuffle puts each pixel's t-th source byte into a 32-bit lane, which
// is converted to float, multiplied by its weight and added: the scalar code's operations, 8 pixels at
// a time (two groups in the two 128-bit lanes of an AVX2 register).
struct XGroups {
  int pairs = 0;  // group pairs (8 destination pixels each) from pixel 0; the rest is scalar
  std::vector<int> base;
  std::vector<uint8_t> shuffle;  // [group][tap][16]
  std::vector<float> weight;     // [group][tap][4]
};

XGroups MakeGroups(const AxisTaps& x, int src_len) {
  XGroups g;
  const int dw = static_cast<int>(x.first.size()), T = x.taps;
  int groups = 0;
  for (int d0 = 0; d0 + 4 <= dw; d0 += 4) {
    const int base = x.first[d0];
    if (base + 16 > src_len || x.first[d0 + 3] - base + T - 1 > 15) break;
    g.base.push_back(base);
    for (int t = 0; t < T; ++t) {
      for (int k = 0; k < 4; ++k) {
        const uint8_t lane[4] = {static_cast<uint8_t>(x.first[d0 + k] - base + t), 0x80, 0x80, 0x80};
        g.shuffle.insert(g.shuffle.end(), lane, lane + 4);
      }
      for (int k = 0; k < 4; ++k) g.weight.push_back(x.weight[static_cast<size_t>(d0 + k) * T + t]);
    }
    ++groups;
  }
  g.pairs = groups / 2;
  return g;
}

__attribute__((target("avx2"))) void HorizontalAvx2(const uint8_t* src, const AxisTaps& x, const XGroups& g,
                                                    float* out) {
  const int T = x.taps;
  for (int p = 0; p < g.pairs; ++p) {
    const int g0 = 2 * p, g1 = g0 + 1;
    const __m256i bytes = _mm256_inserti128_si256(
        _mm256_castsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(src + g.base[g0]))),
        _mm_loadu_si128(reinterpret_cast<const __m128i*>(src + g.base[g1])), 1);
    __m256 acc = _mm256_setzero_ps();
    for (int t = 0; t < T; ++t) {
      const __m256i control = _mm256_inserti128_si256(
          _mm256_castsi128_si256(
              _mm_loadu_si128(reinterpret_cast<const __m128i*>(g.shuffle.data() + (static_cast<size_t>(g0) * T + t) * 16))),
          _mm_loadu_si128(reinterpret_cast<const __m128i*>(g.shuffle.data() + (static_cast<size_t>(g1) * T + t) * 16)), 1);
      const __m256 w = _mm256_insertf128_ps(
          _mm256_castps128_ps256(_mm_loadu_ps(g.weight.data() + (static_cast<size_t>(g0) * T + t) * 4)),
          _mm_loadu_ps(g.weight.data() + (static_cast<size_t>(g1) * T + t) * 4), 1);
      const __m256 v = _mm256_cvtepi32_ps(_mm256_shuffle_epi8(bytes, control));
      acc = _mm256_add_ps(acc, _mm256_mul_ps(v, w));
    }
    _mm256_storeu_ps(out + 8 * p, acc);
  }
  HorizontalScalar(src, x, 8 * g.pairs, static_cast<int>(x.first.size()), out);
}

__attribute__((target("avx2"))) void VerticalAvx2(const float* const* window, const float* wy, int taps, int len,
                                                  uint8_t* dst) {
  int i = 0;
  for (; i + 8 <= len; i += 8) {
    __m256 sum = _mm256_mul_ps(_mm256_set1_ps(wy[0]), _mm256_loadu_ps(window[0] + i));
    for (int t = 1; t < taps; ++t)
      sum = _mm256_add_ps(sum, _mm256_mul_ps(_mm256_set1_ps(wy[t]), _mm256_loadu_ps(window[t] + i)));
    const __m256i r = _mm256_cvtps_epi32(sum);  // round half to even (the default MXCSR mode), as cvRound
    const __m128i s16 = _mm_packs_epi32(_mm256_castsi256_si128(r), _mm256_extracti128_si256(r, 1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(dst + i), _mm_packus_epi16(s16, s16));  // clamp to 0..255
  }
  VerticalScalar(window, wy, taps, i, len, dst);
}

bool HaveAvx2() {
  static const bool have = __builtin_cpu_supports("avx2");
  return have;
}
#endif

// The tables of one source size -> destination size: the same for every frame of a drive, so built once
// per thread and size (building them was ~15 % of a 1241x376 -> 416x128 resize).
struct AreaPlan {
  int src_cols = 0, src_rows = 0, width = 0, height = 0;
  AxisTaps x, y;
#if defined(RDVO_AREA_AVX2)
  bool avx2 = false;
  XGroups groups;
#endif
};

const AreaPlan& PlanFor(int src_cols, int src_rows, int width, int height) {
  thread_local AreaPlan plan;
  if (plan.src_cols != src_cols || plan.src_rows != src_rows || plan.width != width || plan.height != height) {
    plan = AreaPlan{};
    plan.x = AreaTaps(src_cols, width);
    plan.y = AreaTaps(src_rows, height);
#if defined(RDVO_AREA_AVX2)
    plan.avx2 = HaveAvx2();
    if (plan.avx2) plan.groups = MakeGroups(plan.x, src_cols);
#endif
    plan.src_cols = src_cols;
    plan.src_rows = src_rows;
    plan.width = width;
    plan.height = height;
  }
  return plan;
}

// src -> out (same channel count). A colour row is split into its channels first (a row at a time, in
// cache); channels are independent sums, so each one gets exactly the single-channel operations.
void ResizeRows(const cv::Mat& src, const AreaPlan& plan, cv::Mat& out) {
  const int cn = src.channels(), width = out.cols, height = out.rows, cols = src.cols;
  const AxisTaps& x = plan.x;
  const AxisTaps& y = plan.y;
#if defined(RDVO_AREA_AVX2)
  const bool avx2 = plan.avx2;
  const XGroups& groups = plan.groups;
#endif
  // Horizontal sums of the last y.taps source rows per channel, row r in slot r % y.taps (rows are needed
  // in increasing order and each destination row's window starts no earlier than the previous one's).
  const size_t slot_len = static_cast<size_t>(width), channel_len = slot_len * y.taps;
  std::vector<float> sums(channel_len * cn);
  std::vector<const float*> window(y.taps);
  std::vector<cv::Mat> planes(cn), small(cn);  // one source row / one destination row per channel
  for (int c = 0; c < cn && cn > 1; ++c) {
    planes[c].create(1, cols, CV_8UC1);
    small[c].create(1, width, CV_8UC1);
  }
  int computed = 0;  // source rows [0, computed) have been summed (the ones still needed are in `sums`)
  for (int d = 0; d < height; ++d) {
    const int first = y.first[d];
    for (int r = std::max(computed, first); r < first + y.taps; ++r) {
      if (cn > 1) cv::split(src.row(r), planes.data());
      for (int c = 0; c < cn; ++c) {
        const uint8_t* row = cn == 1 ? src.ptr<uint8_t>(r) : planes[c].ptr<uint8_t>();
        float* dst = sums.data() + c * channel_len + static_cast<size_t>(r % y.taps) * slot_len;
#if defined(RDVO_AREA_AVX2)
        if (avx2) {
          HorizontalAvx2(row, x, groups, dst);
          continue;
        }
#endif
        HorizontalScalar(row, x, 0, width, dst);
      }
    }
    computed = std::max(computed, first + y.taps);
    const float* wy = y.weight.data() + static_cast<size_t>(d) * y.taps;
    for (int c = 0; c < cn; ++c) {
      for (int t = 0; t < y.taps; ++t)
        window[t] = sums.data() + c * channel_len + static_cast<size_t>((first + t) % y.taps) * slot_len;
      uint8_t* dst = cn == 1 ? out.ptr<uint8_t>(d) : small[c].ptr<uint8_t>();
#if defined(RDVO_AREA_AVX2)
      if (avx2) {
        VerticalAvx2(window.data(), wy, y.taps, width, dst);
        continue;
      }
#endif
      VerticalScalar(window.data(), wy, y.taps, 0, width, dst);
    }
    if (cn > 1) {
      cv::Mat row = out.row(d);
      cv::merge(small, row);
    }
  }
}

}  // namespace

cv::Mat ResizeArea(const cv::Mat& src, int width, int height) {
  if (src.depth() != CV_8U || src.channels() < 1 || src.channels() > 4 || src.dims != 2)
    throw std::invalid_argument("ResizeArea: expects an 8-bit image of 1-4 channels, got type " +
                                std::to_string(src.type()));
  if (width <= 0 || height <= 0) throw std::invalid_argument("ResizeArea: target size must be positive");
  if (src.cols == width && src.rows == height) return src.clone();
  // cv::resize's own choice of path: factors as it computes them.
  const double scale_x = 1.0 / (static_cast<double>(width) / src.cols);
  const double scale_y = 1.0 / (static_cast<double>(height) / src.rows);
  const bool integer_factors = std::abs(scale_x - std::lround(scale_x)) < DBL_EPSILON &&
                               std::abs(scale_y - std::lround(scale_y)) < DBL_EPSILON;
  if (scale_x < 1 || scale_y < 1 || integer_factors) {
    cv::Mat out;
    cv::resize(src, out, cv::Size(width, height), 0, 0, cv::INTER_AREA);
    return out;
  }
  cv::Mat out(height, width, src.type());
  ResizeRows(src, PlanFor(src.cols, src.rows, width, height), out);
  return out;
}

}  // namespace rdvo::preprocess
