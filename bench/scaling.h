// `rdvo bench scaling` (issue 17): a scaling model a user can plan with, measured in one run.
//
// 1. Allreduce time vs buffer size (1 MB ... the config's full fused gradient buffer) over shared memory
//    and over TCP (loopback): two 2-rank runs of `rdvo bench allreduce-rank` (RunAllreduceWorker) under
//    mpirun with the transports' arguments (train/transport.h), each timing rdvo's own chunked in-place
//    allreduce (train::Communicator::AllreduceSum) and proving from inside which transport carried it.
// 2. The step time of the real Trainer (`rdvo bench train-rank`, rank 0's metrics.jsonl): 1 rank at the
//    given threads in both curriculum stages (consecutive views, multi-view) = the compute of a step, and
//    2 ranks over each transport = the measured points the model is checked against.
// 3. Fits latency and bandwidth to (1) (bench/scaling_model.h) and prints: the measured allreduce points
//    next to the fit, the measured 2-rank steps next to compute + t_ar, the predicted step time and
//    efficiency for 2..max ranks at the stated bandwidths (ring allreduce, the TCP fit's latency, no
//    overlap: rdvo runs one fused allreduce after backward; the overlap bound is printed as not built),
//    and the projected wall time of the paper's schedule on the Eigen-Zhou train split.
// Everything also goes to a JSON file.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "train/comm.h"

namespace rdvo::bench {

struct ScalingBenchOptions {
  std::string config = "paper";  // model preset (parameter count, step size)
  int height = 0, width = 0;     // 0 = the preset's
  double width_mult = 0;         // 0 = the preset's
  int seq_len = 10;              // window length (preprocess --seq-len)
  int stride = 1;                // window stride (preprocess --stride), for counting the split's windows
  int threads = 1;               // per rank, every run
  std::string train_preset = "paper";
  std::string mode = "unsupervised";
  // MB = 1e6 bytes; those below the full buffer, then the buffer. 4 KB and 64 KB pin the latency.
  std::vector<double> sizes_mb = {0.004, 0.064, 1, 4, 16, 64, 256};
  int repeats = 10, warmup = 2;                        // timed / untimed allreduces per size
  // The fit's bandwidth regime: sizes from here up (beyond the caches; 16 MB in one call still ran 2-3x
  // faster than 64 MB on the 2-core EPYC). The latency regime is the sizes up to 1 MB.
  double bandwidth_min_mb = 64;
  int train_iters = 3, train_warmup = 1;               // timed / untimed Trainer steps per run
  std::vector<double> bandwidths_gbit = {10, 25, 100};
  double latency_s = -1;           // alpha of the predicted networks; < 0 = the TCP-loopback fit's
  double compute_s = 0;            // > 0: the multi-view step to plan with (another machine); 0 = measured
  int max_ranks = 256;
  std::vector<int> schedule_ranks = {8, 32, 128};
  std::string split_file;          // KITTI split list ("<date>/<drive> <frame> <l|r>" lines)
  double backward_fraction = 2.0 / 3.0;  // of the compute: the part overlap could hide (not built)
  std::string rdvo_bin;            // the rdvo binary (launched for the workers)
  std::string mpirun = "mpirun";
  std::string out_json;            // "" = no JSON file

  // Throws std::invalid_argument naming the offending option.
  void Check() const;
};

// Runs the benchmark, prints its tables to stdout and writes out_json; returns the exit status.
// Throws std::runtime_error naming the step that failed (a worker's output is in the message).
int RunScalingBenchmark(const ScalingBenchOptions& options);

struct AllreduceWorkerOptions {
  std::vector<int64_t> floats;  // buffer sizes, in floats
  int repeats = 10, warmup = 2;
  std::string out_json;         // written by rank 0
  void Check() const;
};
// One rank of the allreduce sweep (collective: every rank of the job calls it). Per size: `warmup`
// untimed calls, then `repeats` timed ones (10 x as many up to 1 MB: microseconds each, and more tries
// find one that no other process on a loaded machine preempted), each after a barrier, the slowest
// rank's time; rank 0 writes
// {"points": [{"floats", "bytes", "messages", "median_s", "min_s", "times_s"}], "transport": {...}}.
void RunAllreduceWorker(const train::Communicator& comm, const AllreduceWorkerOptions& options);

// Frames, sequences and windows of a KITTI split list as rdvo preprocess would cut them: every
// (drive, camera) of the list is one sequence, its listed frames taken as its keyframes in frame order
// (the list names no poses to apply the 0.3 m rule to), windows of seq_len consecutive keyframes at the
// given stride (preprocess::MakeWindows). Throws std::runtime_error naming the file and line of a line
// it cannot read.
struct SplitWindows {
  int64_t frames = 0, sequences = 0, windows = 0;
};
SplitWindows CountSplitWindows(const std::string& path, int seq_len, int stride);

// Median and mean of step_time and allreduce_time over the steps after `warmup` in a Trainer's
// metrics.jsonl. Throws std::runtime_error when no such step is logged.
struct TrainerStepTimes {
  int steps = 0;
  double step_median_s = 0, step_mean_s = 0, allreduce_median_s = 0, allreduce_mean_s = 0;
};
TrainerStepTimes ReadTrainerStepTimes(const std::string& metrics_jsonl, int warmup);

// "model name" of /proc/cpuinfo and the vector ISA extensions it lists (avx2, avx512f, ...).
nlohmann::json CpuDescription();

}  // namespace rdvo::bench
