// The learning benchmark (`rdvo bench learn`, issue 13): does training produce depth and ego-motion a user
// would trust? Trains from scratch on `rdvo synth` sequences through the real CLI (mpirun + `rdvo train`,
// checkpoints at fixed steps) and scores every checkpoint on held-out synthetic sequences rendered from
// seeds the training never saw: Eigen-protocol depth metrics against the exact depth, KITTI-devkit t_err /
// r_err and ATE against the exact poses (7-DoF aligned), streaming over each whole sequence with the LSTM
// states carried, as `rdvo infer` does. Prints a table, writes JSON lines and PNG plots of every metric
// against steps and against training wall time.
#pragma once

#include <Eigen/Core>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace rdvo::bench {

// The synthetic data: `train_sequences` sequences rendered from seeds seed, seed+1, ... and
// `test_sequences` from test_seed, test_seed+1, ... (disjoint ranges are checked).
struct LearnDataOptions {
  int train_sequences = 16;
  int train_frames = 120;
  int test_sequences = 2;
  int test_frames = 300;
  uint64_t seed = 100;
  uint64_t test_seed = 9000;
  int synth_height = 128;  // rendering size; the shards are resized to the model's input
  int synth_width = 416;
  double speed_spread = 0.5;
  double speed_jitter = 0.3;
  bool stops = true;
  bool turns = true;
  int jobs = 2;  // rendering threads
  int seq_len = 10;  // training window length (preprocess --seq-len)

  void Check() const;
  nlohmann::json ToJson() const;
};

// One held-out sequence in the KITTI odometry layout written by `rdvo synth`.
struct HeldOutSequence {
  std::string name;                     // "NN"
  std::vector<std::string> images;      // image_2/*.png
  std::vector<std::string> depths;      // depth/*.png (uint16 metres * 256)
  std::vector<Eigen::Matrix4d> T_world_cam;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // at the images' resolution
  std::string poses_path;
};
// Reads every sequence of a synth folder. Throws naming the file when one is missing or malformed.
std::vector<HeldOutSequence> LoadHeldOut(const std::string& synth_dir);

struct LearnData {
  std::string train_synth, test_synth;  // synth folders
  std::string train_shards;             // manifest folder at the requested size
  std::vector<HeldOutSequence> test;
};
// Renders (or reuses, when synth.json matches) the train and test sequences under cache_dir and
// preprocesses the train sequences to height x width shards (0.3 m keyframes, 10-frame windows).
LearnData PrepareLearnData(const LearnDataOptions& options, const std::string& cache_dir, int height, int width);

struct HeldOutMetrics {
  // Depth: per-image Eigen metrics (crop none, 1e-3 < gt < 80 m) averaged over every `depth_every`-th
  // frame of every sequence.
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0;
  int64_t depth_images = 0;
  // Odometry (7-DoF aligned per sequence): t_err (%), r_err (deg/100 m) pooled over all segments of all
  // sequences (as the devkit pools sequences), ATE (m) averaged over sequences. "_net": the pose net's own
  // poses, without the photometric refinement (equal to the others when the model has none).
  double t_err = 0, r_err = 0, ate = 0;
  double t_err_net = 0, r_err_net = 0, ate_net = 0;
  int64_t segments = 0;
  bool refined = false;
  nlohmann::json ToJson() const;
};

struct EvalOptions {
  bool median_scaling = false;  // per-image median scaling (unsupervised models)
  int depth_every = 2;          // score every n-th frame's depth
  int context = 0;              // eval::StreamingInference context (0 = states carried over the whole sequence)
  double max_depth = 80;
};
HeldOutMetrics EvaluateCheckpoint(const std::string& checkpoint_dir, const std::vector<HeldOutSequence>& sequences,
                                  const EvalOptions& options);

// Window-size ablation (the paper's multi-view vs single-view claim): for every `every`-th frame t >= w-1,
// the depth of frame t from freshly reset states run over frames t-w+1 .. t. Returns (w, AbsRel) pairs, all
// scored on the same frames (those with t >= max(windows) - 1).
std::vector<std::pair<int, double>> WindowAblation(const std::string& checkpoint_dir,
                                                   const std::vector<HeldOutSequence>& sequences,
                                                   const std::vector<int>& windows, int every, bool median_scaling);

struct LearnRun {
  std::string name;    // label in tables and plots
  std::string config;  // tiny | small | paper | official
  std::string preset;  // paper | official | rdvo
  std::string mode;    // supervised | unsupervised
  int64_t steps = 600;
  std::vector<std::string> train_args;  // extra `rdvo train` flags
};

struct LearnBenchOptions {
  LearnDataOptions data;
  std::vector<LearnRun> runs;
  int64_t eval_every = 100;      // checkpoint + held-out evaluation every this many steps (and at the end)
  int ranks = 2, threads = 1;    // mpirun -np ranks, --threads per rank
  uint64_t seed = 1;             // training seed (init + shuffling)
  std::vector<int> windows;      // window ablation on each run's last checkpoint (empty = none)
  int eval_context = 0;          // also score every checkpoint with this inference context (`rdvo infer --context`)
  std::string out_dir;           // runs, learn.jsonl, plots
  std::string cache_dir;         // synthetic data (default out_dir/data)
  std::string rdvo_bin;          // the `rdvo` binary that trains
  bool keep_checkpoints = false; // otherwise all but the last are deleted after their evaluation
  void Check() const;
};

// Runs every training, evaluates, prints a Markdown table per run and writes out_dir/learn.jsonl and
// out_dir/plots/*.png. Returns 0, or throws with the failing command and its log's tail.
int RunLearnBenchmark(const LearnBenchOptions& options);

}  // namespace rdvo::bench
