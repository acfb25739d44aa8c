// Sub-pixel rewrite of ConvNormAct's stride-2 transposed convolutions (kept out of layers.h so that
// the many files including it are unaffected).
#pragma once

#include <torch/types.h>

#include <cstdint>

namespace rdvo::model {

// How ConvNormAct runs its stride-2 transposed convolutions (process-wide; the parameters are the same).
//  - kSubPixel (default): the 3x3 stride-2 deconv is rewritten as ONE 2x2 convolution over the input
//    padded by one row/column at the bottom/right, producing the four output phases (even/odd row x
//    even/odd column) as 4 * out channels, then pixel_shuffle(2). Its kernel is assembled from the
//    ConvTranspose2d weight [in, out, 3, 3] on every call (differentiable, so gradients reach that
//    weight). Same values up to float rounding; 16/9 the multiply-adds, but on LibTorch 1.13's oneDNN
//    convolution instead of slow_conv_transpose2d (im2col + col2im), which is ~4x slower per FLOP.
//  - kNative: torch::nn::ConvTranspose2d::forward.
// Only kernel 3 with padding 1 and output_padding 1 is rewritten, and only for inputs of at least
// kSubPixelMinPixels pixels (measured: 1.3-1.5x faster forward+backward from 16x52 up, 3x slower at
// 4x13, where the per-call kernel assembly and oneDNN's overheads dominate).
// Environment RDVO_DECONV=native selects kNative at start-up (for comparisons).
enum class TransposedConvImpl { kSubPixel, kNative };
constexpr int64_t kSubPixelMinPixels = 256;
void SetTransposedConvImpl(TransposedConvImpl impl);
TransposedConvImpl GetTransposedConvImpl();

// y = conv_transpose2d(x, weight [in, out, 3, 3], bias, stride 2, padding 1, output_padding 1) via one
// 2x2 convolution + pixel_shuffle (see kSubPixel). bias may be undefined.
torch::Tensor SubPixelConvTranspose3x3(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

}  // namespace rdvo::model
