// Micro-benchmarks of the model's building blocks (not tests): ConvLSTM cell and one DepthNet/PoseNet
// frame for the reduced presets. Run: build-*/bench/bench_model [--benchmark_filter=...]
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "model/config.h"
#include "model/conv_lstm.h"
#include "model/depth_net.h"
#include "model/pose_net.h"

namespace {

using namespace rdvo::model;

void BM_ConvLSTMCell(benchmark::State& state) {
  torch::set_num_threads(1);
  const int64_t ch = state.range(0), hw = state.range(1);
  ConvLSTMCell cell(ConvLSTMCellOptions(ch, ch, 3));
  const auto x = torch::rand({2, ch, hw, hw});
  ConvLSTMState s{torch::rand({2, ch, hw, hw}), torch::rand({2, ch, hw, hw})};
  torch::NoGradGuard no_grad;
  for (auto _ : state) benchmark::DoNotOptimize(cell->forward(x, s).first);
  // 2 * MACs of the gate convolution.
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * 2 * hw * hw * (2 * ch) * (4 * ch) * 9,
                                                 benchmark::Counter::kIsIterationInvariantRate,
                                                 benchmark::Counter::kIs1000);
}
BENCHMARK(BM_ConvLSTMCell)->Args({32, 64})->Args({128, 16})->Args({512, 2})->Unit(benchmark::kMillisecond);

void BM_Frame(benchmark::State& state, const char* preset) {
  torch::set_num_threads(1);
  const ModelConfig c = ModelConfig::Preset(preset);
  DepthNet depth(c);
  PoseNet pose(c);
  depth->eval();
  pose->eval();
  const auto frame = torch::rand({1, 3, c.height, c.width});
  torch::NoGradGuard no_grad;
  auto [xi, ds] = depth->forward(frame);
  auto [p, ps] = pose->forward(frame, xi);
  for (auto _ : state) {
    auto d = depth->forward(frame, ds);
    benchmark::DoNotOptimize(pose->forward(frame, d.first, ps).first);
  }
}
BENCHMARK_CAPTURE(BM_Frame, tiny, "tiny")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Frame, small, "small")->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
