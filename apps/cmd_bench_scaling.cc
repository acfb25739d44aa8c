// rdvo bench scaling | allreduce-rank: flags only; the benchmark is bench/scaling.h, its model
// bench/scaling_model.h.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "apps/bench_commands.h"
#include "apps/command.h"
#include "bench/scaling.h"
#include "train/comm.h"
#include "rdvo_source_dir.h"  // RDVO_SOURCE_DIR (generated)

DECLARE_string(config);
DECLARE_int32(height);
DECLARE_int32(width);
DECLARE_double(width_mult);
DECLARE_int32(seq_len);  // apps/cmd_preprocess.cc
DECLARE_int32(stride);   // apps/cmd_preprocess.cc
DECLARE_int32(threads);
DECLARE_int32(iters);
DECLARE_int32(warmup);
DECLARE_string(out);
DECLARE_string(mode);
DECLARE_string(train_preset);
DEFINE_string(sizes_mb, "0.004,0.064,1,4,16,64,256",
              "bench scaling: allreduce sizes in MB (1e6 bytes): those below the config's fused gradient buffer, "
              "then the buffer itself");
DEFINE_int32(repeats, 10, "bench scaling, allreduce-rank: timed allreduces per size (their median is used)");
DEFINE_int32(ar_warmup, 2, "bench scaling, allreduce-rank: untimed allreduces per size before the timed ones");
DEFINE_double(bandwidth_min_mb, 64,
              "bench scaling: the bandwidth is fitted to the sizes from this many MB up (beyond the caches; capped at "
              "the full buffer), the latency to those up to 1 MB");
DEFINE_string(bandwidths, "10,25,100", "bench scaling: network line rates (Gbit/s) of the predicted tables");
DEFINE_double(latency_us, -1,
              "bench scaling: latency alpha of one ring step of the predicted networks, microseconds (< 0: the TCP "
              "loopback fit's, a lower bound: a real network adds its wire and switch latency)");
DEFINE_double(compute_s, 0,
              "bench scaling: a step's compute (multi-view stage, s) to plan with instead of this machine's measured "
              "one, e.g. a faster node's `rdvo bench train-rank` step; the consecutive-view stage scales with it");
DEFINE_int32(max_ranks, 256, "bench scaling: the prediction table covers 2, 4, 8, ... up to this many ranks");
DEFINE_string(schedule_ranks, "8,32,128", "bench scaling: rank counts of the projected schedule wall time");
DEFINE_string(train_split, "",
              "bench scaling: KITTI split list of the projected schedule (default "
              "../shared/data/splits/eigen_zhou_train_files.txt)");
DEFINE_double(backward_fraction, 2.0 / 3.0,
              "bench scaling: share of a step's compute that is backward (what an overlapped allreduce could hide; "
              "overlap is not built, this only bounds it)");
DEFINE_string(mpirun, "mpirun", "bench scaling: the mpirun of the 2-rank runs");
DEFINE_string(floats, "", "(internal) bench allreduce-rank: buffer sizes in floats, comma-separated");

namespace rdvo::cli::bench {

namespace {

template <typename T>
std::vector<T> NumberList(const std::string& flag, const std::string& value) {
  std::vector<T> out;
  for (const auto& item : SplitList(value)) {
    try {
      size_t used = 0;
      const double v = std::stod(item, &used);
      if (used != item.size()) throw std::invalid_argument(item);
      out.push_back(static_cast<T>(v));
    } catch (const std::exception&) {
      throw std::invalid_argument("--" + flag + ": '" + item + "' is not a number");
    }
  }
  return out;
}

}  // namespace

int BenchScaling(int argc, char** argv) {
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    rdvo::bench::ScalingBenchOptions o;
    if (!FLAGS_config.empty()) o.config = FLAGS_config;
    o.height = FLAGS_height;
    o.width = FLAGS_width;
    o.width_mult = FLAGS_width_mult;
    o.seq_len = FLAGS_seq_len;
    o.stride = FLAGS_stride;
    o.threads = FLAGS_threads > 0 ? FLAGS_threads : 1;
    o.train_preset = FLAGS_train_preset;
    if (!FLAGS_mode.empty()) o.mode = FLAGS_mode;
    o.sizes_mb = NumberList<double>("sizes-mb", FLAGS_sizes_mb);
    o.repeats = FLAGS_repeats;
    o.warmup = FLAGS_ar_warmup;
    o.bandwidth_min_mb = FLAGS_bandwidth_min_mb;
    o.train_iters = FLAGS_iters;
    o.train_warmup = FLAGS_warmup;
    o.bandwidths_gbit = NumberList<double>("bandwidths", FLAGS_bandwidths);
    o.latency_s = FLAGS_latency_us < 0 ? -1 : FLAGS_latency_us * 1e-6;
    o.compute_s = FLAGS_compute_s;
    o.max_ranks = FLAGS_max_ranks;
    o.schedule_ranks = NumberList<int>("schedule-ranks", FLAGS_schedule_ranks);
    o.split_file = FLAGS_train_split.empty() ? RDVO_SOURCE_DIR "/../shared/data/splits/eigen_zhou_train_files.txt"
                                             : FLAGS_train_split;
    o.backward_fraction = FLAGS_backward_fraction;
    o.rdvo_bin = std::filesystem::read_symlink("/proc/self/exe").string();
    o.mpirun = FLAGS_mpirun;
    o.out_json = FLAGS_out;
    return rdvo::bench::RunScalingBenchmark(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench scaling: error: %s\n", e.what());
    return 1;
  }
}

int BenchAllreduceRank(int argc, char** argv) {
  train::MpiSession session(&argc, &argv);
  train::Communicator comm;
  try {
    rdvo::bench::AllreduceWorkerOptions o;
    o.floats = NumberList<int64_t>("floats", FLAGS_floats);
    o.repeats = FLAGS_repeats;
    o.warmup = FLAGS_ar_warmup;
    o.out_json = FLAGS_out;
    rdvo::bench::RunAllreduceWorker(comm, o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench allreduce-rank (rank %d): error: %s\n", comm.rank(), e.what());
    comm.Abort(1);  // the other ranks may be inside a collective
  }
  return 0;
}

}  // namespace rdvo::cli::bench
