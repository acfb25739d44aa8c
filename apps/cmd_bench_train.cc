// rdvo bench train | infer | gemm | ranks | train-rank (dispatched from apps/cmd_bench.cc).
//
// train:   one optimiser step of the trainer's path (zero_grad, S_fw + S_bw as one batch of 2 through
//          DepthNet + PoseNet, pose vectors -> P_{t->t-1}, every loss term of train/losses.h, backward,
//          Adam) on a rendered synthetic window, per frame; with --python the same step in Python
//          torch eager (bench/train_ref.py) from the SAME weights and input (rdvo's export), whose
//          first-step loss terms must match rdvo's. --profile K prints the top ops of both sides.
//          The timed step, its FLOP count and the op profile are bench/train_step.h; this file holds the
//          flags and the tables.
// infer:   streaming inference (SequenceRunner, eval mode, c10::InferenceMode, batch 1) frames/s and
//          peak RSS.
// gemm:    torch::mm 2048x2048 GFLOP/s (the machine's SGEMM peak at --threads) vs the convolution
//          FLOP rate of a training step.
// ranks:   the real Trainer (rank 0's metrics.jsonl) under mpirun: 1 rank x 2 threads vs 2 ranks x 1
//          thread (and 1 x 1), throughput and allreduce share. (`bench scaling`, the scaling model, is
//          bench/scaling.h; it launches train-rank too.)
#include <gflags/gflags.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/bench_commands.h"
#include "apps/command.h"
#include "bench/scaling.h"
#include "bench/train_step.h"
#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/precision.h"
#include "model/runtime.h"
#include "model/sequence.h"
#include "train/comm.h"
#include "train/test_scene.h"
#include "train/trainer.h"
#include "rdvo_source_dir.h"  // RDVO_SOURCE_DIR (generated)

DECLARE_string(config);
DECLARE_string(mode);
DECLARE_int32(frames);
DECLARE_int32(height);
DECLARE_int32(width);
DECLARE_int32(iters);
DECLARE_int32(warmup);
DECLARE_int32(threads);
DECLARE_double(width_mult);
DECLARE_bool(python);
DECLARE_string(python_bin);
DECLARE_string(out);
DECLARE_int32(profile);
DECLARE_bool(python_tuned);
DECLARE_string(train_preset);
DECLARE_string(precision);
DEFINE_bool(bench_multi_view, true,
            "bench train-rank: the curriculum's multi-view stage (false: the consecutive-view stage, as in the "
            "paper preset's first 20 epochs)");

namespace rdvo::cli::bench {

namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;
using nlohmann::json;
using rdvo::bench::BenchTrainOptions;
using rdvo::bench::ConvForwardMacs;
using rdvo::bench::ConvMs;
using rdvo::bench::LossJson;
using rdvo::bench::PrintOps;
using rdvo::bench::SceneBatch;
using rdvo::bench::TimeTrainStep;
using rdvo::bench::TrainTiming;

std::string RunCapture(const std::string& cmd) {
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) throw std::runtime_error("cannot run " + cmd);
  std::string output;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) output.append(buf, n);
  const int status = pclose(pipe);
  if (status != 0) throw std::runtime_error("'" + cmd + "' failed (status " + std::to_string(status) + "):\n" + output);
  return output;
}

namespace {

double Seconds(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// --precision as a comma-separated list (bench train/infer time each, in this order, in one run); throws for
// an unknown name or bf16 on a CPU that cannot run it (model::CheckPrecision).
std::vector<model::Precision> Precisions() {
  std::vector<model::Precision> out;
  for (const auto& name : SplitList(FLAGS_precision.empty() ? "fp32" : FLAGS_precision, ','))
    out.push_back(model::ParsePrecision(name));
  for (const auto p : out) model::CheckPrecision(p, model::DetectBf16Isa());  // throws where bf16 cannot run
  if (out.empty()) throw std::invalid_argument("--precision lists no precision");
  return out;
}

// "CPU <model>; bf16 ISA <amx-bf16|avx512-bf16|avx512-emulated|none>; ATen CPU capability <in use>":
// every benchmark states the machine it ran on, since the machines differ.
void PrintMachine(const std::vector<model::Precision>& precisions) {
  const model::Bf16Isa isa = model::DetectBf16Isa();
  const std::string cpu = rdvo::bench::CpuDescription().at("model").get<std::string>();
  std::printf("machine: CPU %s; bf16 ISA %s; ATen CPU capability %s\n", cpu.c_str(), model::ToString(isa).c_str(),
              model::CpuCapabilityReport().c_str());
  for (const auto p : precisions)
    if (const std::string w = model::CheckPrecision(p, isa); !w.empty()) std::printf("%s\n", w.c_str());
}

// The presets of --config with --height/--width/--width_mult overrides (defaults: `fallback`).
std::vector<model::ModelConfig> Configs(const std::string& fallback, int default_height = 0, int default_width = 0) {
  std::vector<model::ModelConfig> out;
  for (const auto& name : SplitList(FLAGS_config.empty() ? fallback : FLAGS_config, ',')) {
    model::ModelConfig c = model::ModelConfig::Preset(name);
    if (default_height > 0) c.height = default_height;
    if (default_width > 0) c.width = default_width;
    if (FLAGS_height > 0) c.height = FLAGS_height;
    if (FLAGS_width > 0) c.width = FLAGS_width;
    if (FLAGS_width_mult > 0) c.width_mult = FLAGS_width_mult;
    c.Check();
    out.push_back(c);
  }
  if (out.empty()) throw std::invalid_argument("--config lists no preset");
  return out;
}

std::string TempPath(const std::string& stem) {
  return (fs::temp_directory_path() / ("rdvo-bench-" + std::to_string(::getpid()) + "-" + stem)).string();
}

// The configs (--config, default small,paper) and the training options of the train-step benchmarks;
// prints the error and returns false on a bad flag.
bool LoadBenchSetup(const char* what, std::vector<model::ModelConfig>* configs, train::TrainOptions* o) {
  try {
    *configs = Configs("small,paper");
    *o = BenchTrainOptions(FLAGS_train_preset, FLAGS_mode);
    return true;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", what, e.what());
    return false;
  }
}

}  // namespace

int BenchTrain(int argc, char** argv) {
  const int frames = FLAGS_frames == 0 ? 3 : FLAGS_frames;
  if (frames < 2 || FLAGS_iters < 1 || FLAGS_warmup < 1) {
    std::fprintf(stderr, "rdvo bench train: --frames must be >= 2, --iters >= 1, --warmup >= 1\n");
    return 1;
  }
  std::vector<model::ModelConfig> configs;
  train::TrainOptions o;
  if (!LoadBenchSetup("rdvo bench train", &configs, &o)) return 1;
  std::vector<model::Precision> precisions;
  try {
    precisions = Precisions();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench train: %s\n", e.what());
    return 1;
  }
  const int threads = ApplyThreads();
  std::printf("rdvo bench train: threads %d, window T=%d, batch 1 (fw + bw = 2 sequences), loss preset %s (%s, "
              "multi-view), Adam; iters %d (+%d warmup)\n",
              threads, frames, FLAGS_train_preset.c_str(), train::ToString(o.mode).c_str(), FLAGS_iters,
              FLAGS_warmup);
  PrintMachine(precisions);
  std::printf("step ms = fastest timed step (robust to other load), median = median step; ms/frame = step ms / T.\n"
              "conv GF/s = convolution FLOPs (fwd + 2x for bwd) / step time.\n\n");
  std::printf("%-7s %-8s %-4s | %9s %9s %8s %8s %7s", "config", "HxW", "prec", "step ms", "median", "ms/frame",
              "RSS MB", "conv GF/s");
  if (FLAGS_python)
    std::printf(" | %9s %9s %8s %8s | %7s %9s", "py step", "py median", "py ms/fr", "py RSS", "ratio x", "max rel d");
  if (FLAGS_python && FLAGS_python_tuned) std::printf(" | %9s %7s", "py malloc", "ratio x");
  std::printf("\n");
  int rc = 0;
  for (const auto& c : configs) {
    const std::string size = std::to_string(c.height) + "x" + std::to_string(c.width);
    train::TrainBatch batch;  // one rendered window, timed in every precision
    try {
      batch = SceneBatch(c, frames, 7);
      if (o.loss.supervised && !batch.depth.defined()) throw std::runtime_error("the scene has no depth");
    } catch (const std::exception& e) {
      std::fprintf(stderr, "rdvo bench train: %s failed: %s\n", c.name.c_str(), e.what());
      return 1;
    }
    double fp32_step_ms = 0;
    for (const model::Precision precision : precisions) {
      const std::string prec = model::ToString(precision);
      const std::string weights = TempPath("weights.pt"), input = TempPath("input.pt");
      const std::string cfg_json = TempPath("config.json"), loss_json = TempPath("loss.json");
      TrainTiming t;
      json py, py_tuned;
      std::string py_profile;
      try {
        rdvo::bench::TimeTrainStepOptions to;
        to.iters = FLAGS_iters;
        to.warmup = FLAGS_warmup;
        to.profile = FLAGS_profile > 0;
        to.trace_path = TempPath("profile.json");
        to.export_path = FLAGS_python ? weights : "";
        to.precision = precision;
        t = TimeTrainStep(c, o, batch, to);
        if (FLAGS_python) {
          c10::Dict<std::string, torch::Tensor> in;
          in.insert("images", batch.images.contiguous());
          in.insert("K", batch.K.contiguous());
          if (batch.depth.defined()) in.insert("depth", batch.depth.contiguous());
          const auto bytes = torch::pickle_save(c10::IValue(in));
          std::ofstream(input, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
          std::ofstream(cfg_json) << c.ToJson().dump();
          std::ofstream(loss_json) << LossJson(o).dump();
          auto run = [&](const std::string& env, int profile, std::string* text) {
            const std::string out = RunCapture(
                env + FLAGS_python_bin + " " RDVO_SOURCE_DIR "/bench/train_ref.py --config-json " + cfg_json +
                " --loss-json " + loss_json + " --weights " + weights + " --input " + input + " --threads " +
                std::to_string(threads) + " --iters " + std::to_string(FLAGS_iters) + " --warmup " +
                std::to_string(FLAGS_warmup) + " --profile " + std::to_string(profile) + " --precision " + prec);
            const auto pos = out.rfind("\n{");
            if (text != nullptr && pos != std::string::npos) *text = out.substr(0, pos);
            return json::parse(pos == std::string::npos ? out : out.substr(pos + 1));
          };
          py = run("", FLAGS_profile, &py_profile);
          // The same allocator settings as rdvo's (model/runtime.h), through glibc's tunables.
          if (FLAGS_python_tuned)
            py_tuned = run("GLIBC_TUNABLES=glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=1073741824:"
                           "glibc.malloc.top_pad=67108864 ",
                           0, nullptr);
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rdvo bench train: %s failed: %s\n", c.name.c_str(), e.what());
        for (const auto& f : {weights, input, cfg_json, loss_json}) fs::remove(f);
        return 1;
      }
      for (const auto& f : {weights, input, cfg_json, loss_json}) fs::remove(f);
      const double conv_flops = 3.0 * 2.0 * ConvForwardMacs(c) * 2 * frames;  // fwd + bwd, 2 sequences
      std::printf("%-7s %-8s %-4s | %9.1f %9.1f %8.1f %8.0f %7.1f", c.name.c_str(), size.c_str(), prec.c_str(),
                  t.step_ms, t.median_ms, t.step_ms / frames, t.peak_rss_mb, conv_flops / (t.step_ms * 1e6));
      if (FLAGS_python) {
        const double ps = py.at("step_ms");
        double max_rel = 0;
        const bool comparable = FLAGS_train_preset != "official";
        // bf16 rounds the convolutions' inputs differently on the two sides (the same kernels, but rdvo's
        // zero-state ConvLSTM skips the h half, and its fused BatchNorm rounds in another order): the first-step
        // terms agree to bf16's precision only. fb_consistency, a difference of the fw and bw predictions,
        // moves by up to ~2 % under float-rounding-level changes in bf16 (BENCHMARKS.md, issue 16, notebook 16).
        const double tolerance = precision == model::Precision::kBf16 ? 5e-2 : 1e-3;
        for (const auto& [k, v] : t.first_terms) {
          if (!comparable) break;
          if (!py.at("terms").contains(k)) {
            std::printf("\n  WARNING: Python has no loss term '%s'", k.c_str());
            rc = 1;
            continue;
          }
          const double pv = py.at("terms").at(k);
          max_rel = std::max(max_rel, std::abs(pv - v) / std::max(1e-12, std::abs(v)));
        }
        std::printf(" | %9.1f %9.1f %8.1f %8.0f | %7.2f %9.1e", ps, py.at("median_step_ms").get<double>(), ps / frames,
                    py.at("peak_rss_mb").get<double>(), ps / t.step_ms, max_rel);
        if (FLAGS_python_tuned) {
          const double pt = py_tuned.at("step_ms");
          std::printf(" | %9.1f %7.2f", pt, pt / t.step_ms);
        }
        if (!comparable) std::printf("\n  note: official's loss graph is not in bench/train_ref.py: terms not compared");
        if (max_rel > tolerance) {
          std::printf("\n  WARNING: the first-step loss terms differ between rdvo and Python:");
          for (const auto& [k, v] : t.first_terms)
            std::printf(" %s %.6g/%.6g", k.c_str(), v, py.at("terms").value(k, std::nan("")));
          rc = 1;
        }
      }
      if (precision == model::Precision::kFp32) fp32_step_ms = t.step_ms;
      if (precision != model::Precision::kFp32 && fp32_step_ms > 0)
        std::printf("\n  %s: %.2fx rdvo fp32's step", prec.c_str(), fp32_step_ms / t.step_ms);
      std::printf("\n");
      if (FLAGS_profile > 0) {
        std::printf("\n  rdvo, one profiled step (%.0f ms with the profiler on; conv fwd+bwd %.0f ms = %.1f GFLOP/s):\n",
                    t.profiled_ms, ConvMs(t.ops), conv_flops / (ConvMs(t.ops) * 1e6));
        PrintOps(t.ops, t.profiled_ms, FLAGS_profile);
        if (FLAGS_python) std::printf("\n  Python, one profiled step:\n%s\n", py_profile.c_str());
        std::printf("\n");
      }
      std::fflush(stdout);
    }
  }
  if (precisions.size() > 1)
    std::printf("\nprec = the nets' precision (model/precision.h; Python: autocast around each net call and each "
                "sequence, the same casts). RSS MB after the first precision includes the heap it kept (model/runtime.h): compare peak "
                "RSS from separate runs.\n");
  if (FLAGS_python)
    std::printf("\nratio x = Python step / rdvo step (> 1: rdvo is faster); max rel d = largest relative difference of "
                "the first step's loss terms (same weights and input); py malloc = Python with rdvo's allocator "
                "settings (GLIBC_TUNABLES, model/runtime.h)\n");
  return rc;
}

// ------------------------------------------------------------------ inference
int BenchInfer(int argc, char** argv) {
  const int frames = FLAGS_frames == 0 ? 20 : FLAGS_frames;
  if (frames < 1 || FLAGS_warmup < 0) {
    std::fprintf(stderr, "rdvo bench infer: --frames must be >= 1, --warmup >= 0\n");
    return 1;
  }
  std::vector<model::ModelConfig> configs;
  std::vector<model::Precision> precisions;
  try {
    configs = Configs("small,paper", 128, 416);
    precisions = Precisions();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench infer: %s\n", e.what());
    return 1;
  }
  const int threads = ApplyThreads();
  std::printf("rdvo bench infer: streaming (SequenceRunner, state carried), eval mode, InferenceMode, batch 1, "
              "threads %d, %d frames (+%d warmup)\n",
              threads, frames, FLAGS_warmup);
  PrintMachine(precisions);
  std::printf("\n%-7s %-8s %-4s %8s %8s %10s %8s\n", "config", "HxW", "prec", "ms/frame", "frames/s", "median fps",
              "RSS MB");
  for (const auto& c : configs) {
    for (const model::Precision precision : precisions) {
      ResetPeakRss();
      torch::manual_seed(0);
      model::DepthNet depth(c);
      model::PoseNet pose(c);
      depth->eval();
      pose->eval();
      model::SetPrecision(depth, pose, precision);
      const torch::Tensor video = torch::rand({frames + FLAGS_warmup, 1, 3, c.height, c.width});
      double ms = 0;
      std::vector<double> per_frame;
      {
        c10::InferenceMode guard;
        model::SequenceRunner runner(depth, pose);
        for (int i = 0; i < FLAGS_warmup; ++i) runner.Step(video[i]);
        const auto t_all = Clock::now();
        for (int i = 0; i < frames; ++i) {
          const auto t0 = Clock::now();
          const auto out = runner.Step(video[FLAGS_warmup + i]);
          (void)out.inv_depth.data_ptr<float>();
          per_frame.push_back(Seconds(t0) * 1e3);
        }
        ms = Seconds(t_all) * 1e3 / frames;
      }
      std::sort(per_frame.begin(), per_frame.end());
      const std::string size = std::to_string(c.height) + "x" + std::to_string(c.width);
      std::printf("%-7s %-8s %-4s %8.1f %8.1f %10.1f %8.0f\n", c.name.c_str(), size.c_str(),
                  model::ToString(precision).c_str(), ms, 1e3 / ms, 1e3 / per_frame[per_frame.size() / 2],
                  PeakRssMb());
      std::fflush(stdout);
    }
  }
  return 0;
}

// ------------------------------------------------------------------ GEMM peak vs convolution rate
int BenchGemm(int argc, char** argv) {
  const int threads = ApplyThreads();
  const int64_t n = 2048;
  const torch::Tensor a = torch::rand({n, n}), b = torch::rand({n, n});
  for (int i = 0; i < 2; ++i) torch::mm(a, b);
  const int iters = std::max(5, FLAGS_iters);
  const auto t0 = Clock::now();
  for (int i = 0; i < iters; ++i) torch::mm(a, b);
  const double gemm = 2.0 * n * n * n * iters / Seconds(t0) / 1e9;
  std::printf("rdvo bench gemm: torch::mm %lldx%lld float32, threads %d: %.1f GFLOP/s (the SGEMM peak below)\n",
              static_cast<long long>(n), static_cast<long long>(n), threads, gemm);
  if (FLAGS_python) {
    const std::string out = RunCapture(
        FLAGS_python_bin + " -c \"import time, torch; torch.set_num_threads(" + std::to_string(threads) +
        "); a = torch.rand(2048, 2048); b = torch.rand(2048, 2048); [torch.mm(a, b) for _ in range(2)]; "
        "t = time.perf_counter(); [torch.mm(a, b) for _ in range(" + std::to_string(iters) +
        ")]; print(2 * 2048 ** 3 * " + std::to_string(iters) + " / (time.perf_counter() - t) / 1e9)\"");
    std::printf("  Python torch.mm, same threads: %.1f GFLOP/s\n", std::atof(out.c_str()));
  }
  // Convolution rate of the training step (fwd + bwd) of each config.
  std::vector<model::ModelConfig> configs;
  train::TrainOptions o;
  if (!LoadBenchSetup("rdvo bench gemm", &configs, &o)) return 1;
  const int frames = FLAGS_frames == 0 ? 3 : FLAGS_frames;
  std::printf("\n%-7s %-8s %10s %9s %10s %9s %8s %10s %8s\n", "config", "HxW", "conv GFLOP", "step ms", "GF/s step",
              "% peak", "conv ms", "GF/s conv", "% peak");
  for (const auto& c : configs) {
    const train::TrainBatch batch = SceneBatch(c, frames, 7);
    rdvo::bench::TimeTrainStepOptions to;
    to.iters = std::max(1, FLAGS_iters);
    to.warmup = std::max(1, FLAGS_warmup);
    to.profile = true;
    to.trace_path = TempPath("profile.json");
    const TrainTiming t = TimeTrainStep(c, o, batch, to);
    const double flops = 3.0 * 2.0 * ConvForwardMacs(c) * 2 * frames;
    const double conv_ms = ConvMs(t.ops);
    const std::string size = std::to_string(c.height) + "x" + std::to_string(c.width);
    std::printf("%-7s %-8s %10.1f %9.1f %10.1f %8.1f%% %8.1f %10.1f %7.1f%%\n", c.name.c_str(), size.c_str(),
                flops / 1e9, t.step_ms, flops / (t.step_ms * 1e6), 100.0 * flops / (t.step_ms * 1e6) / gemm, conv_ms,
                flops / (conv_ms * 1e6), 100.0 * flops / (conv_ms * 1e6) / gemm);
    std::fflush(stdout);
  }
  std::printf("\nconv GFLOP = 2 x multiply-adds of every convolution, x3 for forward + backward (input and weight\n"
              "gradients), over the fw and bw sequences. GF/s step = over the whole step; GF/s conv = over the time\n"
              "the profiler attributes to aten::convolution + aten::convolution_backward (profiled step).\n");
  return 0;
}

// ------------------------------------------------------------------ data-parallel scaling
int BenchTrainRank(int argc, char** argv) {
  train::MpiSession session(&argc, &argv);
  train::Communicator comm;
  try {
    if (FLAGS_out.empty()) throw std::invalid_argument("--out is required");
    const model::ModelConfig c = Configs("small").front();
    const int threads = ApplyThreads();
    (void)threads;
    const int frames = FLAGS_frames == 0 ? 3 : FLAGS_frames;
    train::TrainOptions o = BenchTrainOptions(FLAGS_train_preset, FLAGS_mode);
    o.quiet = true;
    o.epochs = 1000;
    o.max_steps = FLAGS_warmup + FLAGS_iters;
    if (!FLAGS_bench_multi_view) o.consecutive_epochs = o.epochs;  // every step in the consecutive-view stage
    train::testing::SceneOptions so;
    so.height = c.height;
    so.width = c.width;
    so.frames = frames;
    auto data = std::make_shared<train::VectorWindowSource>(train::testing::SceneWindows(so, 4, 1 + 100 * comm.rank()));
    train::Trainer trainer(o, c, data, nullptr, comm, FLAGS_out);
    trainer.Run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench train-rank (rank %d): %s\n", comm.rank(), e.what());
    return 1;
  }
  return 0;
}

int BenchRanks(int argc, char** argv) {
  const int frames = FLAGS_frames == 0 ? 3 : FLAGS_frames;
  const int iters = FLAGS_iters, warmup = std::max(1, FLAGS_warmup);
  std::vector<model::ModelConfig> configs;
  try {
    configs = Configs("small");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo bench ranks: %s\n", e.what());
    return 1;
  }
  const std::string self = fs::read_symlink("/proc/self/exe").string();
  std::printf("rdvo bench ranks: the Trainer (loss preset %s, multi-view, batch 1 window of T=%d per rank), "
              "%d steps after %d warmup; step and allreduce times from rank 0's metrics.jsonl\n\n",
              FLAGS_train_preset.c_str(), frames, iters, warmup);
  std::printf("%-7s %-8s %-14s | %9s %10s %11s %12s\n", "config", "HxW", "ranks x thr", "step ms", "frames/s",
              "allreduce", "vs 1x2");
  for (const auto& c : configs) {
    const std::string size = std::to_string(c.height) + "x" + std::to_string(c.width);
    double base_fps = 0;
    for (const auto& [np, thr] : std::vector<std::pair<int, int>>{{1, 2}, {2, 1}, {1, 1}}) {
      const std::string out = TempPath("scaling-" + std::to_string(np) + "x" + std::to_string(thr));
      fs::remove_all(out);
      fs::create_directories(out);
      std::ostringstream cmd;
      cmd << "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun -np " << np
          << " --oversubscribe --bind-to none " << self << " bench train-rank --config " << c.name << " --height "
          << c.height << " --width " << c.width << " --width_mult " << c.width_mult << " --frames " << frames
          << " --threads " << thr << " --iters " << iters << " --warmup " << warmup << " --mode "
          << (FLAGS_mode.empty() ? "unsupervised" : FLAGS_mode) << " --train_preset " << FLAGS_train_preset
          << " --out " << out;
      double step = 0, allreduce = 0;
      try {
        RunCapture(cmd.str());
        const rdvo::bench::TrainerStepTimes t = rdvo::bench::ReadTrainerStepTimes(out + "/metrics.jsonl", warmup);
        step = t.step_mean_s;
        allreduce = t.allreduce_mean_s;
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rdvo bench ranks: %s\n", e.what());
        fs::remove_all(out);
        return 1;
      }
      fs::remove_all(out);
      const double fps = np * frames / step;
      if (np == 1 && thr == 2) base_fps = fps;
      const std::string rt = std::to_string(np) + " x " + std::to_string(thr);
      std::printf("%-7s %-8s %-14s | %9.1f %10.2f %10.2f%% %11.1f%%\n", c.name.c_str(), size.c_str(), rt.c_str(),
                  step * 1e3, fps, 100.0 * allreduce / step, 100.0 * fps / base_fps);
      std::fflush(stdout);
    }
  }
  std::printf("\nframes/s = ranks x T / step time (global window frames per second); vs 1x2 = throughput relative to "
              "1 rank x 2 threads (the data-parallel efficiency of 2 ranks x 1 thread)\n");
  return 0;
}

}  // namespace rdvo::cli::bench
