// The timed training step behind `rdvo bench train | gemm | ranks` (the flags and the tables live in
// apps/cmd_bench_train.cc): one optimiser step of the trainer's path (zero_grad, S_fw + S_bw as one batch of
// 2 through DepthNet + PoseNet, every loss term of train/losses.h, backward, Adam) on a rendered window,
// the convolution FLOP count it is compared against, and a per-op profile of one step.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "model/config.h"
#include "model/precision.h"
#include "train/trainer.h"

namespace rdvo::bench {

// Peak resident set size since the last ResetPeakRss() (VmHWM of /proc/self/status; falls back to
// ru_maxrss), MB.
void ResetPeakRss();
double PeakRssMb();

// Forward multiply-adds of every convolution of DepthNet + PoseNet for one frame of batch 1 with a ConvLSTM
// state (the h half of each gate convolution counted), from the architecture of model/depth_net.h and
// model/pose_net.h; a transposed convolution counts per input pixel. Both depth heads (`rdvo`, `official`).
double ConvForwardMacs(const model::ModelConfig& c);

// The training options the step benchmarks time: `preset` (train::TrainOptions::Preset) with `mode`
// ("" = unsupervised), the multi-view stage's full loss, batch 1, and the rdvo loss reduction (the one
// bench/train_ref.py implements; it does not change the step's work).
train::TrainOptions BenchTrainOptions(const std::string& preset, const std::string& mode);

// The loss options bench/train_ref.py reads (--loss-json).
nlohmann::json LossJson(const train::TrainOptions& o);

// One rendered synthetic window (train/test_scene.h) at the config's size, with depth and poses.
train::TrainBatch SceneBatch(const model::ModelConfig& c, int frames, uint64_t seed);

// Self and inclusive time per op name of one call of `fn` under the legacy autograd profiler (its chrome
// trace, written to `trace_path` and removed; self = duration minus the direct children's).
struct OpStat {
  std::string name;
  int64_t calls = 0;
  double self_us = 0, total_us = 0;
};
std::vector<OpStat> ProfileOps(const std::function<void()>& fn, const std::string& trace_path, double* wall_s);
void PrintOps(const std::vector<OpStat>& ops, double step_ms, int top);
// Inclusive time of the top-level convolution ops (forward and backward), ms.
double ConvMs(const std::vector<OpStat>& ops);

struct TrainTiming {
  double step_ms = 0, median_ms = 0, peak_rss_mb = 0;  // fastest and median of the timed steps
  std::map<std::string, double> first_terms;           // the first (warm-up) step's loss terms
  std::vector<OpStat> ops;                             // with profile > 0: one profiled step
  double profiled_ms = 0;
};
struct TimeTrainStepOptions {
  int iters = 3, warmup = 1;  // timed steps; warm-up steps (>= 1: the first gives first_terms)
  bool profile = false;       // one more step under the profiler (trace at trace_path)
  std::string trace_path;
  std::string export_path;  // non-empty: the initial weights for bench/train_ref.py (model::ExportForPython)
  model::Precision precision = model::Precision::kFp32;
};
// Builds the nets from torch::manual_seed(0) and times o's step on `batch`. Throws std::invalid_argument
// for iters or warmup < 1.
TrainTiming TimeTrainStep(const model::ModelConfig& c, const train::TrainOptions& o, const train::TrainBatch& batch,
                          const TimeTrainStepOptions& options);

}  // namespace rdvo::bench
