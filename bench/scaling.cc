#include "bench/scaling.h"

#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <tuple>
#include <sstream>
#include <stdexcept>

#include "bench/scaling_model.h"
#include "common/atomic_file.h"
#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "preprocess/keyframes.h"
#include "train/train_options.h"
#include "train/transport.h"

namespace rdvo::bench {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr int64_t kChunk = int64_t{1} << 22;  // train::Communicator::AllreduceSum's floats per MPI call
constexpr double kMB = 1e6;
// The latency regime of the fit (bench/scaling_model.h FitLinkTwoRegimes): the sizes up to 1 MB. The
// bandwidth regime starts at ScalingBenchOptions::bandwidth_min_mb (or at the full buffer when smaller).
constexpr double kLatencyMaxBytes = 1e6;

double Median(std::vector<double> v) {
  if (v.empty()) throw std::invalid_argument("median of no values");
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string ShellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Runs `cmd` through the shell; throws std::runtime_error with `what` and the output's tail on failure.
void RunOrThrow(const std::string& cmd, const std::string& what) {
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) throw std::runtime_error(what + ": cannot start '" + cmd + "'");
  std::string output;
  char buf[4096];
  for (size_t n; (n = fread(buf, 1, sizeof(buf), pipe)) > 0;) output.append(buf, n);
  const int status = pclose(pipe);
  if (status != 0) {
    if (output.size() > 4000) output = "..." + output.substr(output.size() - 4000);
    throw std::runtime_error(what + " failed (status " + std::to_string(status) + "): " + cmd + "\n" + output);
  }
}

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  try {
    return json::parse(in);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not JSON: " + e.what());
  }
}

std::string MpirunPrefix(const ScalingBenchOptions& o, int ranks, train::MpiTransport transport) {
  // Each rank on a core of its own where there are enough: two ranks sharing a core hand every message
  // over through the scheduler (a 4 ms tick per small allreduce measured on the loaded 2-core machine).
  const bool own_cores = sysconf(_SC_NPROCESSORS_ONLN) >= ranks;
  std::string cmd = "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 " + ShellQuote(o.mpirun) + " -np " +
                    std::to_string(ranks) + (own_cores ? " --bind-to core" : " --oversubscribe --bind-to none");
  for (const auto& a : train::MpirunTransportArgs(transport)) cmd += " " + a;
  return cmd + " -x OMP_NUM_THREADS=" + std::to_string(o.threads);
}

model::ModelConfig BenchConfig(const ScalingBenchOptions& o) {
  model::ModelConfig c = model::ModelConfig::Preset(o.config);
  if (o.height > 0) c.height = o.height;
  if (o.width > 0) c.width = o.width;
  if (o.width_mult > 0) c.width_mult = o.width_mult;
  c.Check();
  return c;
}

// Values in the trainer's fused allreduce buffer: every trainable parameter's gradient and every
// floating-point buffer (train::GradientSynchronizer; its few scalars and flags are left out).
struct BufferSize {
  int64_t parameters = 0, buffers = 0;
  int64_t floats() const { return parameters + buffers; }
};
BufferSize FusedBufferSize(const model::ModelConfig& c) {
  model::DepthNet depth(c);
  model::PoseNet pose(c);
  const auto state = train::GradientSynchronizer::CollectState({depth.ptr().get(), pose.ptr().get()});
  BufferSize b;
  for (const auto& p : state.first) b.parameters += p.numel();
  for (const auto& t : state.second) b.buffers += t.numel();
  return b;
}

struct TransportSweep {
  train::MpiTransport transport;
  json worker;                           // the worker's JSON
  std::vector<AllreduceSample> samples;  // the fastest of the repeats (other load only adds time)
  std::vector<double> median_s;
  LinkFit fit;
};

TransportSweep SweepAllreduce(const ScalingBenchOptions& o, train::MpiTransport transport,
                              const std::vector<int64_t>& floats, double bandwidth_min_bytes, const fs::path& tmp) {
  TransportSweep s;
  s.transport = transport;
  const std::string out = (tmp / ("allreduce-" + train::ToString(transport) + ".json")).string();
  std::string list;
  for (const int64_t f : floats) list += (list.empty() ? "" : ",") + std::to_string(f);
  RunOrThrow(MpirunPrefix(o, 2, transport) + " " + ShellQuote(o.rdvo_bin) + " bench allreduce-rank --floats " + list +
                 " --repeats " + std::to_string(o.repeats) + " --ar_warmup " + std::to_string(o.warmup) +
                 " --out " + ShellQuote(out),
             "the allreduce sweep over " + train::ToString(transport));
  s.worker = ReadJson(out);
  // The run must have used the transport it is labelled with (train/transport.h).
  const json& seen = s.worker.at("transport");
  const bool tcp = seen.at("ranks_with_tcp_peer").get<int>() == 2 && seen.at("ranks_with_shared_memory").get<int>() == 0;
  const bool shm = seen.at("ranks_with_shared_memory").get<int>() == 2 && seen.at("ranks_with_tcp_peer").get<int>() == 0;
  if ((transport == train::MpiTransport::kTcp && !tcp) || (transport == train::MpiTransport::kSharedMemory && !shm))
    throw std::runtime_error("the " + train::ToString(transport) + " allreduce sweep ran over another transport: " +
                             seen.at("describe").get<std::string>());
  for (const auto& p : s.worker.at("points")) {
    s.samples.push_back({p.at("bytes").get<double>(), 2, p.at("messages").get<int64_t>(), p.at("min_s").get<double>()});
    s.median_s.push_back(p.at("median_s").get<double>());
  }
  try {
    s.fit = FitLinkTwoRegimes(s.samples, kLatencyMaxBytes, bandwidth_min_bytes);
  } catch (const std::exception& e) {
    std::string points;
    for (const auto& a : s.samples)
      points += " " + std::to_string(a.bytes / kMB) + " MB: " + std::to_string(a.seconds * 1e3) + " ms;";
    throw std::runtime_error("fitting the " + train::ToString(transport) + " allreduce times (" + points +
                             "): " + e.what());
  }
  return s;
}

// One Trainer run of `rdvo bench train-rank` (1 rank without mpirun, else under mpirun with `transport`).
TrainerStepTimes TrainerRun(const ScalingBenchOptions& o, const model::ModelConfig& c, int ranks,
                            train::MpiTransport transport, bool multi_view, const fs::path& dir) {
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ostringstream cmd;
  if (ranks > 1) cmd << MpirunPrefix(o, ranks, transport) << " ";
  cmd << ShellQuote(o.rdvo_bin) << " bench train-rank --config " << c.name << " --height " << c.height << " --width "
      << c.width << " --width_mult " << c.width_mult << " --frames " << o.seq_len << " --threads " << o.threads
      << " --iters " << o.train_iters << " --warmup " << o.train_warmup << " --mode " << o.mode << " --train_preset "
      << o.train_preset << " --bench_multi_view=" << (multi_view ? "true" : "false") << " --out "
      << ShellQuote(dir.string());
  RunOrThrow(cmd.str(), "the Trainer run on " + std::to_string(ranks) + " rank(s)");
  const TrainerStepTimes t = ReadTrainerStepTimes((dir / "metrics.jsonl").string(), o.train_warmup);
  fs::remove_all(dir);
  return t;
}

json StepJson(const StepPrediction& p) {
  return {{"ranks", p.ranks},         {"compute_s", p.compute_s},           {"allreduce_s", p.allreduce_s},
          {"step_s", p.step_s},       {"efficiency", p.efficiency},         {"overlap_step_s", p.overlap_step_s},
          {"overlap_efficiency", p.overlap_efficiency}};
}

json LinkJson(const LinkFit& f) {
  return {{"alpha_s", f.link.alpha_s},
          {"bandwidth_bytes_per_s", f.link.bandwidth},
          {"bandwidth_gbit_per_s", f.link.bandwidth * 8 / 1e9},
          {"max_relative_error", f.max_relative_error},
          {"alpha_clamped", f.alpha_clamped}};
}

std::string Duration(double s) {
  char b[64];
  if (s < 120)
    std::snprintf(b, sizeof(b), "%.1f s", s);
  else if (s < 2 * 3600)
    std::snprintf(b, sizeof(b), "%.1f min", s / 60);
  else if (s < 3 * 86400)
    std::snprintf(b, sizeof(b), "%.1f h", s / 3600);
  else
    std::snprintf(b, sizeof(b), "%.1f d", s / 86400);
  return b;
}

// The 1-minute load average (/proc/loadavg); -1 when unreadable.
double LoadAverage() {
  std::ifstream in("/proc/loadavg");
  double load = -1;
  in >> load;
  return load;
}

}  // namespace

void ScalingBenchOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument(m); };
  if (seq_len < 2) fail("--seq-len must be >= 2, got " + std::to_string(seq_len));
  if (stride < 1) fail("--stride must be >= 1, got " + std::to_string(stride));
  if (threads < 1) fail("--threads must be >= 1, got " + std::to_string(threads));
  if (repeats < 1 || warmup < 0) fail("--repeats must be >= 1 and --ar-warmup >= 0");
  if (train_iters < 1 || train_warmup < 1) fail("--iters and --warmup must be >= 1 (the first step is never timed)");
  for (double mb : sizes_mb)
    if (!(mb > 0)) fail("--sizes-mb must list sizes > 0, got " + std::to_string(mb));
  if (bandwidths_gbit.empty()) fail("--bandwidths lists no bandwidth");
  for (double g : bandwidths_gbit)
    if (!(g > 0)) fail("--bandwidths must list values > 0 Gbit/s, got " + std::to_string(g));
  if (max_ranks < 2) fail("--max-ranks must be >= 2, got " + std::to_string(max_ranks));
  for (int r : schedule_ranks)
    if (r < 1) fail("--schedule-ranks must list rank counts >= 1, got " + std::to_string(r));
  if (!(backward_fraction >= 0 && backward_fraction <= 1))
    fail("--backward-fraction must be in [0, 1], got " + std::to_string(backward_fraction));
  if (!(bandwidth_min_mb > 1)) fail("--bandwidth-min-mb must be > 1 (the latency regime ends at 1 MB)");
  if (!(compute_s >= 0)) fail("--compute-s must be >= 0 (0 = measured), got " + std::to_string(compute_s));
  if (split_file.empty() || !fs::is_regular_file(split_file)) fail("--train-split: no file '" + split_file + "'");
  if (rdvo_bin.empty()) fail("the rdvo binary to launch is not set");
}

void AllreduceWorkerOptions::Check() const {
  if (floats.empty()) throw std::invalid_argument("--floats lists no buffer size");
  for (int64_t f : floats)
    if (f < 1) throw std::invalid_argument("--floats must list sizes >= 1, got " + std::to_string(f));
  if (repeats < 1 || warmup < 0) throw std::invalid_argument("--repeats must be >= 1 and --ar-warmup >= 0");
  if (out_json.empty()) throw std::invalid_argument("--out (the JSON file rank 0 writes) is required");
}

void RunAllreduceWorker(const train::Communicator& comm, const AllreduceWorkerOptions& o) {
  o.Check();
  if (comm.world() < 2) throw std::invalid_argument("the allreduce worker needs >= 2 ranks (run it under mpirun)");
  std::vector<float> buffer(*std::max_element(o.floats.begin(), o.floats.end()), 0.0f);
  json points = json::array();
  for (const int64_t n : o.floats) {
    for (int i = 0; i < o.warmup; ++i) comm.AllreduceSum(buffer.data(), n, kChunk);
    std::vector<double> times;
    const int repeats = 4 * n <= kLatencyMaxBytes ? 10 * o.repeats : o.repeats;
    for (int i = 0; i < repeats; ++i) {
      comm.Barrier();
      const auto t0 = std::chrono::steady_clock::now();
      comm.AllreduceSum(buffer.data(), n, kChunk);
      times.push_back(comm.MaxOverRanks(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()));
    }
    points.push_back({{"floats", n},
                      {"bytes", 4 * n},
                      {"messages", AllreduceMessages(n, kChunk)},
                      {"median_s", Median(times)},
                      {"min_s", *std::min_element(times.begin(), times.end())},
                      {"times_s", times}});
  }
  const train::TransportObservation seen = train::ObserveTransport(comm);
  if (!comm.is_root()) return;
  const char* btl = std::getenv("OMPI_MCA_btl");
  const char* pml = std::getenv("OMPI_MCA_pml");
  const json out = {{"ranks", comm.world()},
                    {"points", points},
                    {"transport",
                     {{"ranks_with_tcp_peer", seen.ranks_with_tcp_peer},
                      {"ranks_with_shared_memory", seen.ranks_with_shared_memory},
                      {"describe", seen.Describe()},
                      {"OMPI_MCA_btl", btl ? btl : ""},
                      {"OMPI_MCA_pml", pml ? pml : ""}}}};
  files::WriteFileAtomic(o.out_json, out.dump(2) + "\n");
}

SplitWindows CountSplitWindows(const std::string& path, int seq_len, int stride) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read the split list " + path);
  std::map<std::string, std::set<int64_t>> sequences;  // "<drive> <camera>" -> frames
  int number = 0;
  for (std::string line; std::getline(in, line);) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream f(line);
    std::string drive, side;
    int64_t frame = -1;
    if (!(f >> drive >> frame >> side) || frame < 0 || (side != "l" && side != "r"))
      throw std::runtime_error(path + ":" + std::to_string(number) + ": expected '<date>/<drive> <frame> <l|r>', got '" +
                               line + "'");
    sequences[drive + " " + side].insert(frame);
  }
  SplitWindows w;
  for (const auto& [name, frames] : sequences) {
    ++w.sequences;
    w.frames += static_cast<int64_t>(frames.size());
    w.windows += static_cast<int64_t>(preprocess::MakeWindows(static_cast<int>(frames.size()), seq_len, stride).size());
  }
  if (w.frames == 0) throw std::runtime_error(path + ": no frames listed");
  return w;
}

TrainerStepTimes ReadTrainerStepTimes(const std::string& metrics_jsonl, int warmup) {
  std::ifstream in(metrics_jsonl);
  if (!in) throw std::runtime_error("cannot read " + metrics_jsonl);
  std::vector<double> step, allreduce;
  for (std::string line; std::getline(in, line);) {
    const json j = json::parse(line);
    if (!j.contains("step_time") || j.at("step").get<int64_t>() <= warmup) continue;
    step.push_back(j.at("step_time").get<double>());
    allreduce.push_back(j.at("allreduce_time").get<double>());
  }
  if (step.empty()) throw std::runtime_error(metrics_jsonl + " logs no step after the " + std::to_string(warmup) + " warm-up step(s)");
  TrainerStepTimes t;
  t.steps = static_cast<int>(step.size());
  t.step_median_s = Median(step);
  t.allreduce_median_s = Median(allreduce);
  for (size_t i = 0; i < step.size(); ++i) {
    t.step_mean_s += step[i] / step.size();
    t.allreduce_mean_s += allreduce[i] / step.size();
  }
  return t;
}

json CpuDescription() {
  std::ifstream in("/proc/cpuinfo");
  std::string model = "unknown", flags, family;
  for (std::string line; std::getline(in, line);) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string key = line.substr(0, line.find_last_not_of(" \t", colon - 1) + 1);
    const std::string value = colon + 2 <= line.size() ? line.substr(colon + 2) : "";
    if (key == "model name" && model == "unknown") model = value;
    if (key == "flags" && flags.empty()) flags = " " + value + " ";
    if (key == "cpu family" && family.empty()) family = value;
  }
  std::vector<std::string> isa;
  for (const char* f : {"sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx512_bf16",
                        "amx_tile"})
    if (flags.find(" " + std::string(f) + " ") != std::string::npos) isa.push_back(f);
  return {{"model", model}, {"family", family}, {"isa", isa}, {"cores", static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN))}};
}

int RunScalingBenchmark(const ScalingBenchOptions& o) {
  o.Check();
  const model::ModelConfig c = BenchConfig(o);
  const train::TrainOptions preset = train::TrainOptions::Preset(o.train_preset);
  const BufferSize buffer = FusedBufferSize(c);
  const int64_t floats = buffer.floats();
  const double bytes = 4.0 * floats;
  const int64_t messages = AllreduceMessages(floats, kChunk);
  const json cpu = CpuDescription();
  const fs::path tmp = fs::temp_directory_path() / ("rdvo-bench-scaling-" + std::to_string(::getpid()));
  fs::create_directories(tmp);
  struct Cleanup {
    fs::path dir;
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
  } cleanup{tmp};

  const double load_start = LoadAverage();
  std::string isa;
  for (const auto& f : cpu.at("isa")) isa += " " + f.get<std::string>();
  std::printf("rdvo bench scaling: config %s %dx%d, window T=%d, loss preset %s (%s), %d thread(s) per rank\n"
              "CPU: %s (family %s), %d cores, ISA:%s\n"
              "fused allreduce buffer: %.3f M parameters + %.3f M buffers = %.1f MB float32, %lld MPI_Allreduce "
              "call(s) of <= %lld floats (rdvo's chunk)\nload average at the start: %.2f\n\n",
              c.name.c_str(), c.height, c.width, o.seq_len, o.train_preset.c_str(), o.mode.c_str(), o.threads,
              cpu.at("model").get<std::string>().c_str(), cpu.at("family").get<std::string>().c_str(), cpu.at("cores").get<int>(), isa.c_str(), buffer.parameters / 1e6,
              buffer.buffers / 1e6, bytes / kMB, static_cast<long long>(messages), static_cast<long long>(kChunk),
              load_start);
  std::fflush(stdout);

  // 1. Allreduce sweeps.
  std::vector<int64_t> sizes;
  for (double mb : o.sizes_mb) {
    const int64_t n = std::llround(mb * kMB / 4);
    if (n < floats) sizes.push_back(n);
  }
  sizes.push_back(floats);
  std::sort(sizes.begin(), sizes.end());
  sizes.erase(std::unique(sizes.begin(), sizes.end()), sizes.end());
  if (sizes.size() < 2) sizes.insert(sizes.begin(), std::max<int64_t>(1, floats / 16));  // two sizes to fit
  std::vector<TransportSweep> sweeps;
  const double bandwidth_min = std::min(o.bandwidth_min_mb * kMB, bytes);
  for (const auto t : {train::MpiTransport::kSharedMemory, train::MpiTransport::kTcp})
    sweeps.push_back(SweepAllreduce(o, t, sizes, bandwidth_min, tmp));
  const TransportSweep& shm = sweeps[0];
  const TransportSweep& tcp = sweeps[1];
  std::printf("1. allreduce, 2 ranks on this machine, rdvo's chunked in-place MPI_Allreduce (ob1 PML), %d timed "
              "after %d warm-up, the slower rank's time: median and fastest (fitted: other load only adds time); "
              "model = the fit below (ring, R = 2)\n",
              o.repeats, o.warmup);
  std::printf("%10s %5s | %9s %9s %9s %7s | %9s %9s %9s %7s\n", "size MB", "calls", "shm med", "shm min", "model",
              "GB/s", "tcp med", "tcp min", "model", "GB/s");
  for (size_t i = 0; i < sizes.size(); ++i) {
    std::printf("%10.3f %5lld", shm.samples[i].bytes / kMB, static_cast<long long>(shm.samples[i].messages));
    for (const auto* s : {&shm, &tcp}) {
      const AllreduceSample& a = s->samples[i];
      std::printf(" | %9.3f %9.3f %9.3f %7.2f", s->median_s[i] * 1e3, a.seconds * 1e3,
                  RingAllreduceSeconds(s->fit.link, a.bytes, 2, a.messages) * 1e3, a.bytes / a.seconds / 1e9);
    }
    std::printf("%s\n", sizes[i] == floats ? "  <- the full buffer" : "");
  }
  std::printf("(ms; GB/s = bytes / fastest time)\n");
  for (const auto* s : {&shm, &tcp})
    std::printf("fit %-7s: alpha %.2f us per ring step%s (sizes <= 1 MB), bandwidth %.2f GB/s = %.1f Gbit/s (sizes >= "
                "%.0f MB), max relative error there %.0f %%\n",
                s == &shm ? "shm" : "tcp-lo", s->fit.link.alpha_s * 1e6, s->fit.alpha_clamped ? " (clamped: fit < 0)" : "",
                s->fit.link.bandwidth / 1e9, s->fit.link.bandwidth * 8 / 1e9, bandwidth_min / kMB,
                100 * s->fit.max_relative_error);
  std::printf("transports proven from inside the ranks (train/transport.h): shm: %s\n  tcp: %s\n\n",
              shm.worker.at("transport").at("describe").get<std::string>().c_str(),
              tcp.worker.at("transport").at("describe").get<std::string>().c_str());
  std::fflush(stdout);

  // 2. Trainer steps.
  const TrainerStepTimes consecutive = TrainerRun(o, c, 1, train::MpiTransport::kSharedMemory, false, tmp / "t1c");
  const TrainerStepTimes multi = TrainerRun(o, c, 1, train::MpiTransport::kSharedMemory, true, tmp / "t1m");
  const TrainerStepTimes two_shm = TrainerRun(o, c, 2, train::MpiTransport::kSharedMemory, true, tmp / "t2s");
  const TrainerStepTimes two_tcp = TrainerRun(o, c, 2, train::MpiTransport::kTcp, true, tmp / "t2t");
  const double compute = multi.step_median_s;
  const double last_bucket = 4.0 * std::min<int64_t>(kChunk, floats);
  const StepPrediction pred_shm = PredictStep(compute, shm.fit.link, bytes, messages, 2, o.backward_fraction, last_bucket);
  const StepPrediction pred_tcp = PredictStep(compute, tcp.fit.link, bytes, messages, 2, o.backward_fraction, last_bucket);
  std::printf("2. Trainer step (`rdvo bench train-rank`, batch 1 window per rank, rank 0's metrics.jsonl), median of %d "
              "after %d warm-up\n",
              o.train_iters, o.train_warmup);
  std::printf("  1 rank: consecutive-view stage %.3f s, multi-view stage %.3f s = the compute of a step\n",
              consecutive.step_median_s, multi.step_median_s);
  std::printf("%-22s | %10s %12s | %12s %12s | %8s\n", "2 ranks (multi-view)", "step s", "allreduce s",
              "predicted s", "pred. t_ar s", "meas/pred");
  for (const auto& [name, m, p] : {std::make_tuple("shared memory", two_shm, pred_shm),
                                   std::make_tuple("TCP loopback", two_tcp, pred_tcp)})
    std::printf("%-22s | %10.3f %12.3f | %12.3f %12.3f | %8.2f\n", name, m.step_median_s, m.allreduce_median_s,
                p.step_s, p.allreduce_s, m.step_median_s / p.step_s);
  std::printf("  predicted = 1-rank compute + the fit's t_ar(R = 2) of the full buffer. The 2 ranks share this "
              "machine's %d cores and memory bandwidth, and the measured allreduce includes waiting for the "
              "slower rank.\n\n",
              cpu.at("cores").get<int>());
  std::fflush(stdout);

  // 3. Predictions.
  const std::vector<int> ranks = PowersOfTwoRanks(o.max_ranks);
  const double alpha = o.latency_s >= 0 ? o.latency_s : tcp.fit.link.alpha_s;
  // --compute-s plans for another machine: it replaces the multi-view step, the consecutive-view step scales with it.
  const double plan_compute = o.compute_s > 0 ? o.compute_s : compute;
  const double plan_consecutive = consecutive.step_median_s * plan_compute / compute;
  json predictions = json::object();
  std::printf("3. predicted step, ring allreduce of the %.1f MB buffer at the stated bandwidths, latency alpha %.1f us "
              "per ring step (%s), compute %.3f s (%s), no overlap (rdvo: one fused allreduce after backward)\n",
              bytes / kMB, alpha * 1e6, o.latency_s >= 0 ? "--latency-us" : "the TCP loopback fit's", plan_compute,
              o.compute_s > 0 ? "--compute-s" : "the multi-view step measured above");
  std::printf("%6s", "ranks");
  for (double g : o.bandwidths_gbit) std::printf(" | %5.0f Gbit/s: t_ar s  step s   eff  ovl", g);
  std::printf("\n");
  for (int r : ranks) {
    std::printf("%6d", r);
    for (double g : o.bandwidths_gbit) {
      const LinkModel link{alpha, GbitToBytesPerSecond(g)};
      const StepPrediction p = PredictStep(plan_compute, link, bytes, messages, r, o.backward_fraction, last_bucket);
      predictions[std::to_string(static_cast<int>(g))].push_back(StepJson(p));
      std::printf(" | %19.3f %7.3f %4.0f%% %3.0f%%", p.allreduce_s, p.step_s, 100 * p.efficiency,
                  100 * p.overlap_efficiency);
    }
    std::printf("\n");
  }
  std::printf("  eff = compute / step. ovl = the efficiency IF the allreduce overlapped backward (DDP-style buckets: "
              "NOT built in rdvo): at most %.0f %% of the compute (backward) hides allreduce time, the last %.0f MB "
              "bucket never does.\n\n",
              100 * o.backward_fraction, last_bucket / kMB);
  std::fflush(stdout);

  // 4. The schedule.
  const SplitWindows split = CountSplitWindows(o.split_file, o.seq_len, o.stride);
  const int epochs = preset.epochs, consecutive_epochs = std::min(preset.consecutive_epochs, preset.epochs);
  const int batch = preset.batch;
  std::printf("4. projected wall time of the %s schedule: %s: %lld frames in %lld (drive, camera) sequences -> %lld "
              "windows of T=%d (stride %d; the listed frames taken as each sequence's keyframes), %d epochs (%d "
              "consecutive-view + %d multi-view), batch %d window(s) per rank (global batch = ranks x %d: one window "
              "cannot be split across ranks); compute per step = batch x the 1-window step above\n",
              o.train_preset.c_str(), fs::path(o.split_file).filename().string().c_str(),
              static_cast<long long>(split.frames), static_cast<long long>(split.sequences),
              static_cast<long long>(split.windows), o.seq_len, o.stride, epochs, consecutive_epochs,
              epochs - consecutive_epochs, batch, batch);
  auto schedule_seconds = [&](int r, const LinkModel* link) {
    const int64_t steps = StepsPerEpoch(split.windows, r, batch);
    double t = 0;
    for (const auto& [n_epochs, step_compute] : {std::make_pair(consecutive_epochs, plan_consecutive),
                                                 std::make_pair(epochs - consecutive_epochs, plan_compute)}) {
      const double step = batch * step_compute + (link && r > 1 ? RingAllreduceSeconds(*link, bytes, r, messages) : 0.0);
      t += static_cast<double>(n_epochs) * steps * step;
    }
    return t;
  };
  const double one_rank = schedule_seconds(1, nullptr);
  std::printf("  1 rank (no allreduce): %lld steps per epoch, %s\n",
              static_cast<long long>(StepsPerEpoch(split.windows, 1, batch)), Duration(one_rank).c_str());
  json schedule = json::array({{{"ranks", 1}, {"steps_per_epoch", StepsPerEpoch(split.windows, 1, batch)},
                                {"seconds_no_communication", one_rank}}});
  std::printf("%6s %10s", "ranks", "steps/ep");
  for (double g : o.bandwidths_gbit) std::printf(" | %9.0f Gbit/s", g);
  std::printf(" | %16s\n", "no communication");
  for (int r : o.schedule_ranks) {
    if (r < 2) continue;
    json row = {{"ranks", r}, {"steps_per_epoch", StepsPerEpoch(split.windows, r, batch)},
                {"seconds_no_communication", schedule_seconds(r, nullptr)}};
    std::printf("%6d %10lld", r, static_cast<long long>(StepsPerEpoch(split.windows, r, batch)));
    for (double g : o.bandwidths_gbit) {
      const LinkModel link{alpha, GbitToBytesPerSecond(g)};
      const double s = schedule_seconds(r, &link);
      row["seconds"][std::to_string(static_cast<int>(g))] = s;
      std::printf(" | %16s", Duration(s).c_str());
    }
    std::printf(" | %16s\n", Duration(schedule_seconds(r, nullptr)).c_str());
    schedule.push_back(row);
  }
  const double load_end = LoadAverage();
  std::printf("\nload average at the end: %.2f (every other runnable process on this machine inflates the times above)\n",
              load_end);
  std::printf("loopback TCP is not a network: its fit only gives the software latency used above; the network rows "
              "use the stated line rates as the ring's per-link bandwidth (no protocol overhead, no congestion).\n");

  if (!o.out_json.empty()) {
    auto trainer_json = [](const TrainerStepTimes& t) {
      return json{{"steps", t.steps},
                  {"step_median_s", t.step_median_s},
                  {"step_mean_s", t.step_mean_s},
                  {"allreduce_median_s", t.allreduce_median_s},
                  {"allreduce_mean_s", t.allreduce_mean_s}};
    };
    json sweeps_json = json::object();
    for (const auto& s : sweeps)
      sweeps_json[train::ToString(s.transport)] = {{"points", s.worker.at("points")},
                                                   {"transport", s.worker.at("transport")},
                                                   {"fit", LinkJson(s.fit)}};
    const json out = {
        {"config", c.ToJson()},
        {"seq_len", o.seq_len},
        {"threads_per_rank", o.threads},
        {"train_preset", o.train_preset},
        {"mode", o.mode},
        {"cpu", cpu},
        {"load_average", {{"start", load_start}, {"end", load_end}}},
        {"buffer", {{"parameters", buffer.parameters}, {"buffers", buffer.buffers}, {"bytes", bytes},
                    {"messages", messages}, {"chunk_floats", kChunk}}},
        {"allreduce", sweeps_json},
        {"trainer",
         {{"one_rank_consecutive", trainer_json(consecutive)},
          {"one_rank_multi_view", trainer_json(multi)},
          {"two_ranks_shm", trainer_json(two_shm)},
          {"two_ranks_tcp", trainer_json(two_tcp)},
          {"predicted_two_ranks_shm", StepJson(pred_shm)},
          {"predicted_two_ranks_tcp", StepJson(pred_tcp)}}},
        {"model",
         {{"formula", "t_ar(R) = 2(R-1)/R * bytes / bandwidth + 2(R-1) * alpha * messages; step = compute + t_ar"},
          {"overlap", "not built; overlap_* = bound with backward_fraction of the compute hiding allreduce time"},
          {"alpha_s", alpha},
          {"compute_s", plan_compute},
          {"compute_consecutive_s", plan_consecutive},
          {"backward_fraction", o.backward_fraction},
          {"predictions_by_gbit", predictions}}},
        {"schedule",
         {{"split", o.split_file},
          {"frames", split.frames},
          {"sequences", split.sequences},
          {"windows_per_epoch", split.windows},
          {"stride", o.stride},
          {"epochs", epochs},
          {"consecutive_epochs", consecutive_epochs},
          {"batch_per_rank", batch},
          {"rows", schedule}}}};
    files::WriteFileAtomic(o.out_json, out.dump(2) + "\n");
    std::printf("wrote %s\n", o.out_json.c_str());
  }
  return 0;
}

}  // namespace rdvo::bench
