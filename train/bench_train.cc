// Training-step benchmark (not a test): `mpirun -np R rdvo_train_bench [steps] [config] [frames]`.
// Runs `steps` timed steps (after 2 warm-up steps) of the trainer on synthetic windows, 1 thread per
// rank, and prints (rank 0) the step time, time per frame and the share spent in the allreduce.
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <unistd.h>

#include "model/runtime.h"
#include "train/comm.h"
#include "train/test_scene.h"
#include "train/trainer.h"

int main(int argc, char** argv) {
  using namespace rdvo::train;
  rdvo::model::ConfigureAllocator();
  MpiSession session(&argc, &argv);
  Communicator comm;
  const int steps = argc > 1 ? std::atoi(argv[1]) : 5;
  const std::string config = argc > 2 ? argv[2] : "tiny";
  const int frames = argc > 3 ? std::atoi(argv[3]) : 3;
  if (steps <= 0 || frames < 2) {
    if (comm.is_root())
      std::fprintf(stderr, "usage: [mpirun -np R] rdvo_train_bench [steps>0 = 5] [config = tiny] [frames>=2 = 3]\n");
    return 2;
  }
  const int threads = std::getenv("RDVO_BENCH_THREADS") ? std::atoi(std::getenv("RDVO_BENCH_THREADS")) : 1;
  torch::set_num_threads(threads);
  auto cfg = rdvo::model::ModelConfig::Preset(config);
  testing::SceneOptions so;
  so.height = cfg.height;
  so.width = cfg.width;
  so.frames = frames;
  auto data = std::make_shared<VectorWindowSource>(testing::SceneWindows(so, 8, 1 + 100 * comm.rank()));
  const std::string out = (std::filesystem::temp_directory_path() / ("rdvo-bench-train-" + std::to_string(getpid()))).string();
  std::string shared_out = out;
  comm.BroadcastString(shared_out);
  TrainOptions o = TrainOptions::Preset("paper");
  o.quiet = true;
  o.epochs = 1000;
  Trainer t(o, cfg, data, nullptr, comm, shared_out);
  for (int i = 0; i < 2; ++i) t.Step();
  double step_s = 0, allreduce_s = 0;
  for (int i = 0; i < steps; ++i) {
    const auto log = t.Step();
    step_s += log.step_seconds;
    allreduce_s += log.allreduce_seconds;
  }
  step_s = comm.MaxOverRanks(step_s) / steps;
  allreduce_s = comm.MaxOverRanks(allreduce_s) / steps;
  if (comm.is_root()) {
    const int per_rank_frames = o.batch * frames;
    std::printf("config %s %dx%d, T=%d, batch %d/rank, %d rank(s) x %d thread(s): step %.3f s, %.3f s per frame "
                "per rank (fw+bw), %.1f global frames/s, allreduce %.4f s (%.2f%%)\n",
                config.c_str(), cfg.height, cfg.width, frames, o.batch, comm.world(), threads, step_s,
                step_s / per_rank_frames, comm.world() * per_rank_frames / step_s, allreduce_s,
                100.0 * allreduce_s / step_s);
    std::filesystem::remove_all(shared_out);
  }
  return 0;
}
