// `rdvo bench preprocess` (see preprocess_bench.h).
#include "bench/preprocess_bench.h"

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

namespace rdvo::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

}  // namespace

PreprocessBenchResult BenchPreprocess(const preprocess::PreprocessOptions& options) {
  const std::vector<preprocess::DriveSource> drives = preprocess::ListSources(options);
  std::vector<std::pair<const preprocess::DriveSource*, const preprocess::SourceFrame*>> frames;
  for (const auto& d : drives)
    for (const auto& f : d.frames) frames.emplace_back(&d, &f);
  PreprocessBenchResult r;
  r.frames = static_cast<int64_t>(frames.size());
  r.threads = options.threads;
  auto t0 = Clock::now();
  preprocess::ParallelFor(frames.size(), options.threads, [&](size_t i) {
    if (preprocess::DecodeFrameOnly(*frames[i].first, *frames[i].second).empty())
      throw std::runtime_error(frames[i].second->image_path + ": cannot decode image");
  });
  const double decode_s = Seconds(t0, Clock::now());
  preprocess::PreprocessOptions o = options;
  o.task_index = 0;
  o.task_count = 1;
  o.progress = false;
  o.min_baseline = 0;  // every frame goes through the whole path
  // A fresh sub-folder so that nothing is reused; removed afterwards.
  o.out_dir = (fs::path(options.out_dir) / ("bench-" + std::to_string(::getpid()))).string();
  if (fs::exists(o.out_dir)) throw std::runtime_error(o.out_dir + ": exists already");
  t0 = Clock::now();
  const preprocess::PreprocessResult done = preprocess::RunPreprocess(o);
  const double full_s = Seconds(t0, Clock::now());
  int64_t bytes = 0;
  for (const auto& s : done.manifest.shards) bytes += s.bytes;
  fs::remove_all(o.out_dir);
  r.decode_fps = decode_s > 0 ? r.frames / decode_s : 0;
  r.preprocess_fps = full_s > 0 ? r.frames / full_s : 0;
  r.shard_bytes_per_frame = r.frames > 0 ? static_cast<double>(bytes) / r.frames : 0;
  return r;
}

}  // namespace rdvo::bench
