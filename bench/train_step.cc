#include "bench/train_step.h"

#include <sys/resource.h>
#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <utility>

#include "model/depth_net.h"
#include "model/export.h"
#include "model/layers.h"
#include "model/pose_net.h"
#include "model/sequence.h"
#include "train/test_scene.h"

namespace rdvo::bench {

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double Seconds(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

}  // namespace

void ResetPeakRss() { std::ofstream("/proc/self/clear_refs") << "5"; }

double PeakRssMb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

double ConvForwardMacs(const model::ModelConfig& c) {
  using model::HalfSize;
  auto conv = [](int64_t cin, int64_t cout, int64_t k, int64_t h, int64_t w) {
    return static_cast<double>(cin) * cout * k * k * h * w;
  };
  double m = 0;
  // DepthNet encoder: a stride-2 convolution, then the ConvLSTM's gate convolution over cat[x, h].
  std::vector<int64_t> hs, ws, enc_c;
  int64_t h = c.height, w = c.width, in = 3;
  for (int l = 0; l < model::DepthNetImpl::kLevels; ++l) {
    const int64_t ch = c.Scaled(c.depth_enc_channels[l]);
    h = HalfSize(h);
    w = HalfSize(w);
    m += conv(in, ch, 3, h, w) + conv(2 * ch, 4 * ch, c.lstm_kernel, h, w);
    hs.push_back(h);
    ws.push_back(w);
    enc_c.push_back(ch);
    in = ch;
  }
  // Decoder: deconv at the current size, then a 3x3 conv at the skip's size.
  for (int j = 0; j < model::DepthNetImpl::kLevels - 1; ++j) {
    const int64_t ch = c.Scaled(c.depth_dec_channels[j]);
    const int s = model::DepthNetImpl::kLevels - 2 - j;
    m += conv(in, ch, 3, h, w);
    h = hs[s];
    w = ws[s];
    m += conv(ch + enc_c[s], ch, 3, h, w);
    in = ch;
  }
  // Head: deconv to the input size, then `rdvo` Conv 3x3 -> 1, or `official` Conv 3x3 + norm + act (out_dec)
  // and Conv 1x1 -> 1.
  const int64_t out_ch = c.Scaled(c.depth_out_channels);
  m += conv(in, out_ch, 3, h, w);
  if (c.depth_head == "official")
    m += conv(out_ch, out_ch, 3, c.height, c.width) + conv(out_ch, 1, 1, c.height, c.width);
  else
    m += conv(out_ch, 1, 3, c.height, c.width);
  // PoseNet.
  h = c.height;
  w = c.width;
  in = 4;
  for (int l = 0; l < model::PoseNetImpl::kLevels; ++l) {
    const int64_t conv_ch = c.Scaled(c.pose_conv_channels[l]), lstm_ch = c.Scaled(c.pose_lstm_channels[l]);
    h = HalfSize(h);
    w = HalfSize(w);
    m += conv(in, conv_ch, c.pose_kernels[l], h, w) + conv(conv_ch + lstm_ch, 4 * lstm_ch, c.lstm_kernel, h, w);
    in = lstm_ch;
  }
  m += conv(in, 6, 1, h, w);
  return m;
}

train::TrainOptions BenchTrainOptions(const std::string& preset, const std::string& mode) {
  train::TrainOptions o = train::TrainOptions::Preset(preset);
  o.mode = train::ParseTrainMode(mode.empty() ? "unsupervised" : mode);
  o.loss.supervised = o.mode == train::TrainMode::kSupervised;
  o.loss.reprojection.multi_view = true;  // the full loss (the curriculum's second stage)
  o.consecutive_epochs = 0;
  o.batch = 1;
  // bench/train_ref.py implements rdvo's loss graph with the rdvo reduction (per-window means): the
  // reduction is a few scalar factors and does not change the step's work, so the timed step uses it
  // for every preset. It does not implement `official`'s masks and per-image SSIM (their reference is
  // train/official_loss_ref.py, pinned by train_losses_ref_test): with --train-preset official and
  // --python the Python side times the rdvo graph and the terms are not compared.
  o.loss.reduction = train::LossReduction::kRdvo;
  return o;
}

json LossJson(const train::TrainOptions& o) {
  // The keys bench/train_ref.py reads, taken from the training options' own JSON (train/train_options.h).
  const json t = o.ToJson();
  const json& loss = t.at("loss");
  json reprojection = {{"multi_view", o.loss.reprojection.multi_view}};
  for (const char* k : {"photometric", "ssim_alpha", "view_weights", "self_weight", "min_depth"})
    reprojection[k] = loss.at(k);
  return {{"reprojection", reprojection},
          {"weights", loss.at("weights")},
          {"supervised", o.loss.supervised},
          {"grad_similarity_spacings", loss.at("grad_similarity_spacings")},
          {"lr", t.at("lr")},
          {"beta1", t.at("beta1")},
          {"beta2", t.at("beta2")},
          {"adam_eps", t.at("adam_eps")}};
}

train::TrainBatch SceneBatch(const model::ModelConfig& c, int frames, uint64_t seed) {
  train::testing::SceneOptions so;
  so.height = c.height;
  so.width = c.width;
  so.frames = frames;
  return train::MakeBatch(train::testing::SceneWindows(so, 1, seed));
}

std::vector<OpStat> ProfileOps(const std::function<void()>& fn, const std::string& trace_path, double* wall_s) {
  const auto t0 = Clock::now();
  {
    torch::autograd::profiler::RecordProfile guard(trace_path);
    fn();
  }
  *wall_s = Seconds(t0);
  json events;
  {
    std::ifstream in(trace_path);
    try {
      events = json::parse(in);
    } catch (const std::exception& e) {
      std::filesystem::remove(trace_path);
      throw std::runtime_error("cannot parse the profiler trace " + trace_path + ": " + e.what());
    }
  }
  std::filesystem::remove(trace_path);
  struct Ev {
    std::string name;
    double ts, dur;
    std::string tid;
  };
  std::vector<Ev> evs;
  for (const auto& e : events) {
    if (e.value("ph", "") != "X") continue;
    evs.push_back({e.at("name").get<std::string>(), e.at("ts").get<double>(), e.at("dur").get<double>(),
                   e.at("tid").dump()});
  }
  std::sort(evs.begin(), evs.end(), [](const Ev& a, const Ev& b) {
    if (a.tid != b.tid) return a.tid < b.tid;
    if (a.ts != b.ts) return a.ts < b.ts;
    return a.dur > b.dur;
  });
  std::map<std::string, OpStat> stats;
  std::vector<std::pair<size_t, double>> stack;  // (event index, end)
  std::vector<double> self(evs.size());
  std::string tid;
  for (size_t i = 0; i < evs.size(); ++i) {
    if (evs[i].tid != tid) {
      stack.clear();
      tid = evs[i].tid;
    }
    while (!stack.empty() && stack.back().second <= evs[i].ts) stack.pop_back();
    self[i] = evs[i].dur;
    if (!stack.empty()) self[stack.back().first] -= evs[i].dur;
    stack.push_back({i, evs[i].ts + evs[i].dur});
  }
  for (size_t i = 0; i < evs.size(); ++i) {
    OpStat& s = stats[evs[i].name];
    s.name = evs[i].name;
    ++s.calls;
    s.self_us += self[i];
    s.total_us += evs[i].dur;
  }
  std::vector<OpStat> out;
  for (auto& [k, v] : stats) out.push_back(v);
  std::sort(out.begin(), out.end(), [](const OpStat& a, const OpStat& b) { return a.self_us > b.self_us; });
  return out;
}

void PrintOps(const std::vector<OpStat>& ops, double step_ms, int top) {
  std::printf("  %-44s %7s %10s %7s %10s\n", "op (self time)", "calls", "self ms", "% step", "total ms");
  for (int i = 0; i < top && i < static_cast<int>(ops.size()); ++i)
    std::printf("  %-44s %7lld %10.1f %6.1f%% %10.1f\n", ops[i].name.substr(0, 44).c_str(),
                static_cast<long long>(ops[i].calls), ops[i].self_us / 1e3, 100.0 * ops[i].self_us / 1e3 / step_ms,
                ops[i].total_us / 1e3);
}

double ConvMs(const std::vector<OpStat>& ops) {
  double us = 0;
  for (const auto& o : ops)
    if (o.name == "aten::convolution" || o.name == "aten::convolution_backward") us += o.total_us;
  return us / 1e3;
}

TrainTiming TimeTrainStep(const model::ModelConfig& c, const train::TrainOptions& o, const train::TrainBatch& batch,
                          const TimeTrainStepOptions& options) {
  if (options.iters < 1 || options.warmup < 1)
    throw std::invalid_argument("TimeTrainStep: iters and warmup must be >= 1 (got " + std::to_string(options.iters) +
                                ", " + std::to_string(options.warmup) + ")");
  if (options.profile && options.trace_path.empty())
    throw std::invalid_argument("TimeTrainStep: profile needs a trace_path");
  ResetPeakRss();
  torch::manual_seed(0);
  model::DepthNet depth(c);
  model::PoseNet pose(c);
  depth->train();
  pose->train();
  model::SetPrecision(depth, pose, options.precision);
  if (!options.export_path.empty()) model::ExportForPython(options.export_path, depth, pose);
  std::vector<torch::Tensor> params = depth->parameters();
  for (const auto& p : pose->parameters()) params.push_back(p);
  torch::optim::Adam adam(params, torch::optim::AdamOptions(o.lr).betas({o.beta1, o.beta2}).eps(o.adam_eps));
  auto step = [&] {
    adam.zero_grad();
    const train::LossTerms terms = train::TrainingLoss(depth, pose, batch, o.loss, c.rotation);
    terms.total.backward();
    adam.step();
    return terms;
  };
  TrainTiming r;
  for (const auto& [k, v] : step().terms) r.first_terms[k] = v.item<double>();
  for (int i = 1; i < options.warmup; ++i) step();
  std::vector<double> ms;
  for (int i = 0; i < options.iters; ++i) {
    const auto t0 = Clock::now();
    step();
    ms.push_back(Seconds(t0) * 1e3);
  }
  std::sort(ms.begin(), ms.end());
  r.step_ms = ms.front();
  r.median_ms = ms[ms.size() / 2];
  r.peak_rss_mb = PeakRssMb();
  if (options.profile) {
    double wall = 0;
    r.ops = ProfileOps([&] { step(); }, options.trace_path, &wall);
    r.profiled_ms = wall * 1e3;
  }
  return r;
}

}  // namespace rdvo::bench
