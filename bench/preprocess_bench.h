// `rdvo bench preprocess`: the preprocessing path's frame rate against decoding the same images alone,
// on the same number of threads (the flags live in apps/cmd_bench.cc).
#pragma once

#include <cstdint>

#include "preprocess/preprocess.h"

namespace rdvo::bench {

struct PreprocessBenchResult {
  int64_t frames = 0;
  int threads = 1;
  double decode_fps = 0;      // the decode the path starts with (preprocess::DecodeFrameOnly), alone
  double preprocess_fps = 0;  // everything: decode, resize, RGB, compress, HDF5 write, windows, manifest
  double shard_bytes_per_frame = 0;
};

// Decodes every frame of options' source on options.threads threads, then preprocesses them all
// (min_baseline 0, so every frame takes the whole path) into a fresh folder under options.out_dir,
// removed afterwards.
PreprocessBenchResult BenchPreprocess(const preprocess::PreprocessOptions& options);

}  // namespace rdvo::bench
