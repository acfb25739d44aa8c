// rdvo bench: Measure speed and memory (model, train step, preprocess, inference).
//
// `rdvo bench WHAT [flags]`: WHAT selects an entry of the dispatch table below; add a benchmark by
// writing `int BenchFoo(int argc, char** argv)` and adding {"foo", "summary", BenchFoo} to Benchmarks().
#include <gflags/gflags.h>
#include <sys/resource.h>
#include <torch/version.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/bench_commands.h"
#include "apps/command.h"
#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/sequence.h"
#include "model/summary.h"
#include "bench/preprocess_bench.h"
#include "preprocess/preprocess.h"
#include "rdvo_source_dir.h"  // RDVO_SOURCE_DIR (generated)

// --config (bench model: comma-separated presets, default tiny,small), --frames (default 4), --height,
// --width (0 = the preset's) are defined once in apps/shared_flags.cc.
DECLARE_string(config);
DECLARE_int32(frames);
DECLARE_int32(height);
DECLARE_int32(width);
DECLARE_int32(compression);  // apps/cmd_preprocess.cc
DEFINE_int32(iters, 3, "bench model: timed repetitions (after --warmup)");
DEFINE_int32(warmup, 1, "bench model: untimed repetitions first");
DEFINE_double(width_mult, 0, "bench model: width multiplier override (0 = the preset's)");
DEFINE_bool(python, false, "bench model: also run bench/model_ref.py (Python torch eager) with the same settings");
DECLARE_string(python_bin);  // apps/shared_flags.cc
DEFINE_bool(python_tuned, true, "bench train: also run Python with rdvo's malloc settings (model/runtime.h)");
DEFINE_int32(profile, 0, "bench train: also print the top-K ops by self time of one profiled step (both sides)");
DEFINE_string(train_preset, "paper", "bench train/gemm/ranks/scaling: loss preset (paper | official), multi-view stage");

namespace {

using Clock = std::chrono::steady_clock;

using rdvo::cli::bench::PeakRssMb;
using rdvo::cli::bench::ResetPeakRss;

struct ModelTiming {
  double forward_ms = 0, fwbw_ms = 0, peak_rss_mb = 0;
};

ModelTiming TimeModel(const rdvo::model::ModelConfig& c, int frames, int iters, int warmup) {
  using namespace rdvo::model;
  ResetPeakRss();
  torch::manual_seed(0);
  DepthNet depth(c);
  PoseNet pose(c);
  const torch::Tensor images = torch::rand({1, frames, 3, c.height, c.width});
  ModelTiming r;
  {
    depth->eval();
    pose->eval();
    torch::NoGradGuard no_grad;
    for (int i = 0; i < warmup; ++i) RunSequence(depth, pose, images);
    const auto t0 = Clock::now();
    for (int i = 0; i < iters; ++i) RunSequence(depth, pose, images);
    r.forward_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / (iters * frames);
  }
  depth->train();
  pose->train();
  auto step = [&] {
    const ForwardBackwardOutput out = RunForwardBackward(depth, pose, images);
    const torch::Tensor loss = out.forward.inv_depth.mean() + out.backward.inv_depth.mean() +
                               out.forward.pose_vec.abs().mean() + out.backward.pose_vec.abs().mean();
    depth->zero_grad();
    pose->zero_grad();
    loss.backward();
  };
  for (int i = 0; i < warmup; ++i) step();
  const auto t0 = Clock::now();
  for (int i = 0; i < iters; ++i) step();
  r.fwbw_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / (iters * frames);
  r.peak_rss_mb = PeakRssMb();
  return r;
}

// Runs bench/model_ref.py; returns its JSON line (throws with its output on failure).
nlohmann::json RunPython(const rdvo::model::ModelConfig& c, int threads, int frames, int iters, int warmup) {
  namespace fs = std::filesystem;
  std::string script = RDVO_SOURCE_DIR "/bench/model_ref.py";
  if (const char* env = std::getenv("RDVO_MODEL_REF")) script = env;
  if (!fs::exists(script)) throw std::runtime_error("Python reference " + script + " not found");
  const fs::path cfg_path = fs::temp_directory_path() / ("rdvo-bench-" + std::to_string(::getpid()) + ".json");
  std::ofstream(cfg_path) << c.ToJson().dump();
  const std::string cmd = FLAGS_python_bin + " " + script + " --config-json " + cfg_path.string() +
                          " --threads " + std::to_string(threads) + " --frames " + std::to_string(frames) +
                          " --iters " + std::to_string(iters) + " --warmup " + std::to_string(warmup) + " 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  if (!pipe) throw std::runtime_error("cannot run " + cmd);
  std::string output;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) output.append(buf, n);
  const int status = pclose(pipe);
  fs::remove(cfg_path);
  if (status != 0) throw std::runtime_error("'" + cmd + "' failed:\n" + output);
  const auto pos = output.rfind('{');
  if (pos == std::string::npos) throw std::runtime_error("no JSON in the output of '" + cmd + "':\n" + output);
  return nlohmann::json::parse(output.substr(pos));
}

int BenchModel(int argc, char** argv) {
  using namespace rdvo::model;
  const int frames = FLAGS_frames == 0 ? 4 : FLAGS_frames;
  const std::string config_list = FLAGS_config.empty() ? "tiny,small" : FLAGS_config;
  if (frames < 1 || FLAGS_iters < 1 || FLAGS_warmup < 0) {
    std::fprintf(stderr, "rdvo bench model: --frames and --iters must be >= 1, --warmup >= 0\n");
    return 1;
  }
  std::vector<ModelConfig> configs;
  try {
    for (const auto& name : rdvo::cli::bench::SplitList(config_list, ',')) {
      ModelConfig c = ModelConfig::Preset(name);
      if (FLAGS_height > 0) c.height = FLAGS_height;
      if (FLAGS_width > 0) c.width = FLAGS_width;
      if (FLAGS_width_mult > 0) c.width_mult = FLAGS_width_mult;
      c.Check();
      configs.push_back(c);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench model: %s\n", e.what());
    return 1;
  }
  if (configs.empty()) {
    std::fprintf(stderr, "rdvo bench model: --config lists no preset\n");
    return 1;
  }
  const int threads = rdvo::cli::ApplyThreads();
  std::printf("rdvo bench model: threads %d, frames %d, iters %d (+%d warmup), libtorch %s\n", threads,
              frames, FLAGS_iters, FLAGS_warmup, TORCH_VERSION);
  std::printf("forward = eval mode, no grad, batch 1; fwbw = train mode, forward + reversed sequence as batch 2,\n"
              "forward + backward; both per input frame. RSS = peak resident set during that config.\n\n");
  std::printf("%-9s %-8s %9s %9s | %11s %11s %8s", "config", "HxW", "depth M", "pose M", "fwd ms/fr", "fwbw ms/fr",
              "RSS MB");
  if (FLAGS_python) std::printf(" | %11s %11s %8s | %8s %8s", "py fwd", "py fwbw", "py RSS", "fwd x", "fwbw x");
  std::printf("\n");
  int rc = 0;
  for (const ModelConfig& c : configs) {
    const ParameterCounts n = CountModelParameters(c);
    ModelTiming t;
    try {
      t = TimeModel(c, frames, FLAGS_iters, FLAGS_warmup);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "rdvo bench model: %s failed: %s\n", c.name.c_str(), e.what());
      return 1;
    }
    const std::string size = std::to_string(c.height) + "x" + std::to_string(c.width);
    std::printf("%-9s %-8s %9.3f %9.3f | %11.2f %11.2f %8.0f", c.name.c_str(), size.c_str(), n.depth / 1e6,
                n.pose / 1e6, t.forward_ms, t.fwbw_ms, t.peak_rss_mb);
    if (FLAGS_python) {
      try {
        const nlohmann::json py = RunPython(c, threads, frames, FLAGS_iters, FLAGS_warmup);
        const double pf = py.at("forward_ms_per_frame"), pb = py.at("fwbw_ms_per_frame");
        std::printf(" | %11.2f %11.2f %8.0f | %8.2f %8.2f", pf, pb, py.at("peak_rss_mb").get<double>(),
                    pf / t.forward_ms, pb / t.fwbw_ms);
        if (py.at("params_depth").get<int64_t>() != n.depth || py.at("params_pose").get<int64_t>() != n.pose) {
          std::printf("\n  WARNING: Python parameter counts differ: depth %lld, pose %lld",
                      static_cast<long long>(py.at("params_depth").get<int64_t>()),
                      static_cast<long long>(py.at("params_pose").get<int64_t>()));
          rc = 1;
        }
      } catch (const std::exception& e) {
        std::printf("\n");
        std::fprintf(stderr, "rdvo bench model: Python reference failed: %s\n", e.what());
        return 1;
      }
    }
    std::printf("\n");
    std::fflush(stdout);
  }
  if (FLAGS_python) std::printf("\nratio x = Python ms / rdvo ms (> 1: rdvo is faster)\n");
  return rc;
}

// rdvo bench preprocess [SEQ_DIR]: frames/s of the whole preprocessing path vs decoding alone, both on
// --threads threads, on a folder laid out like kitti_odom_seq/* (image_l/, calib.txt, poses.txt).
int BenchPreprocessCmd(int argc, char** argv) {
  namespace fs = std::filesystem;
  rdvo::preprocess::PreprocessOptions o;
  const fs::path seq = argc > 1 ? fs::path(argv[1])
                                : fs::path(RDVO_SOURCE_DIR) / ".." / "shared" / "data" / "kitti_odom_seq" / "KITTI_sequence_1";
  o.folder.images = (seq / "image_l").string();
  o.folder.calib = (seq / "calib.txt").string();
  o.folder.poses = (seq / "poses.txt").string();
  o.height = FLAGS_height > 0 ? FLAGS_height : 128;
  o.width = FLAGS_width > 0 ? FLAGS_width : 416;
  o.compression_level = FLAGS_compression;
  o.out_dir = (fs::temp_directory_path() / ("rdvo-bench-preprocess-" + std::to_string(getpid()))).string();
  try {
    o.threads = rdvo::cli::RequestedThreads();
    const auto r = rdvo::bench::BenchPreprocess(o);
    fs::remove_all(o.out_dir);
    std::printf("preprocess %s: %lld frames -> %dx%d, %d thread(s), --compression %d\n"
                "  decode only: %.1f frames/s\n"
                "  full preprocess: %.1f frames/s (decode, INTER_AREA, compress, HDF5), %.1f KiB/frame stored\n"
                "  ratio: %.2f\n",
                seq.string().c_str(), static_cast<long long>(r.frames), o.width, o.height, r.threads,
                o.compression_level, r.decode_fps, r.preprocess_fps, r.shard_bytes_per_frame / 1024.0,
                r.decode_fps > 0 ? r.preprocess_fps / r.decode_fps : 0.0);
    return 0;
  } catch (const std::exception& e) {
    fs::remove_all(o.out_dir);
    std::fprintf(stderr, "rdvo bench preprocess: error: %s\n", e.what());
    return 1;
  }
}

struct Benchmark {
  std::string what;
  std::string summary;
  std::function<int(int, char**)> run;
};

const std::vector<Benchmark>& Benchmarks() {
  static const std::vector<Benchmark> table = {
      {"model", "DepthNet+PoseNet forward and forward+backward ms/frame, peak RSS [--config --frames --python]",
       BenchModel},
      {"preprocess", "preprocessing frames/s vs decode-only frames/s, same threads [SEQ_DIR --height --width --threads --compression]",
       BenchPreprocessCmd},
      {"train", "train step (fw+bw nets, losses, backward, Adam) ms/frame vs Python [--config --frames --python --profile K "
       "--precision fp32,bf16]",
       rdvo::cli::bench::BenchTrain},
      {"infer", "streaming inference frames/s and peak RSS [--config small,paper --frames --precision fp32,bf16; 128x416 "
       "unless --height/--width]",
       rdvo::cli::bench::BenchInfer},
      {"gemm", "torch::mm 2048^2 GFLOP/s (SGEMM peak) vs the training step's convolution GFLOP/s [--config --python]",
       rdvo::cli::bench::BenchGemm},
      {"learn",
       "train from scratch on rdvo synth, held-out AbsRel/delta/t_err/r_err/ATE vs steps and time [--configs "
       "--presets --modes --steps --eval-every --windows]",
       rdvo::cli::bench::BenchLearn},
      {"ranks", "Trainer throughput 1 rank x 2 threads vs 2 ranks x 1 thread (mpirun), allreduce share [--config]",
       rdvo::cli::bench::BenchRanks},
      {"scaling",
       "scaling model: allreduce vs size over shm and TCP, Trainer steps, predicted step/efficiency for 2..256 "
       "ranks at 10/25/100 Gbit/s, projected paper schedule [--config --seq-len --height --width --out]",
       rdvo::cli::bench::BenchScaling},
      {"train-rank", "(internal) one rank of `bench ranks`/`scaling`: the Trainer for --warmup + --iters steps [--out]",
       rdvo::cli::bench::BenchTrainRank},
      {"allreduce-rank", "(internal) one rank of `bench scaling`'s allreduce sweep [--floats --repeats --out]",
       rdvo::cli::bench::BenchAllreduceRank},
  };
  return table;
}

int Run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: rdvo bench WHAT [flags]; WHAT is one of:\n");
    for (const auto& b : Benchmarks()) std::fprintf(stderr, "  %-10s %s\n", b.what.c_str(), b.summary.c_str());
    return 1;
  }
  const std::string what = argv[1];
  for (const auto& b : Benchmarks())
    if (b.what == what) return b.run(argc - 1, argv + 1);
  std::fprintf(stderr, "rdvo bench: unknown benchmark '%s'; known:", what.c_str());
  for (const auto& b : Benchmarks()) std::fprintf(stderr, " %s", b.what.c_str());
  std::fprintf(stderr, "\n");
  return 1;
}

}  // namespace

RDVO_REGISTER_COMMAND("bench", "Measure speed and memory (model, train step, preprocess, inference)",
                      "rdvo bench WHAT [flags]   (WHAT: model | preprocess | train | infer | gemm | learn | ranks | scaling; e.g. rdvo bench model --config tiny,small --threads 2 --python)",
                      Run);
