// rdvo bench learn: flags only; the benchmark is bench/learn.h.
#include <gflags/gflags.h>

#include <cstdio>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "apps/bench_commands.h"
#include "apps/command.h"
#include "bench/learn.h"

DECLARE_string(out);
DECLARE_int32(threads);
DEFINE_string(configs, "tiny", "bench learn: model configs (comma-separated: tiny,small,...)");
DEFINE_string(presets, "rdvo", "bench learn: training presets (comma-separated: paper,official,rdvo)");
DEFINE_string(modes, "supervised", "bench learn: training modes (comma-separated: supervised,unsupervised)");
DEFINE_int64(steps, 600, "bench learn: training steps of every run");
DEFINE_int64(eval_every, 100, "bench learn: checkpoint and held-out evaluation every N steps (and at the end)");
DECLARE_int32(ranks);  // apps/shared_flags.cc
DEFINE_string(train_args, "", "bench learn: extra `rdvo train` flags for every run (e.g. \"--lr 5e-4\")");
DEFINE_string(run_name, "", "bench learn: name prefix of the runs (default: config-preset-mode)");
DEFINE_int32(train_sequences, 16, "bench learn: synthetic training sequences");
DEFINE_int32(train_frames, 120, "bench learn: frames per training sequence");
DEFINE_int32(test_sequences, 2, "bench learn: held-out sequences (seeds --test-seed ...)");
DECLARE_int32(test_frames);  // apps/shared_flags.cc
DEFINE_uint64(data_seed, 100, "bench learn: seed of the first training sequence");
DEFINE_uint64(test_seed, 9000, "bench learn: seed of the first held-out sequence");
DEFINE_int32(learn_seq_len, 10, "bench learn: training window length (preprocess --seq-len)");
DEFINE_uint64(train_seed, 1, "bench learn: `rdvo train --seed` (initialisation and shuffling)");
DECLARE_int32(synth_height);
DECLARE_int32(synth_width);
DECLARE_string(windows);  // apps/shared_flags.cc
DEFINE_string(cache, "", "bench learn: folder of the synthetic data (default OUT/data; reused when it matches)");
DEFINE_int32(eval_context, 0,
             "bench learn: also score every checkpoint with this `rdvo infer --context` (e.g. the --learn-seq-len; "
             "0 = only the streaming evaluation)");
DEFINE_bool(learn_keep_checkpoints, false, "bench learn: keep every checkpoint (default: only the last of each run)");

namespace rdvo::cli::bench {

int BenchLearn(int argc, char** argv) {
  if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
  rdvo::bench::LearnBenchOptions o;
  o.data.train_sequences = FLAGS_train_sequences;
  o.data.train_frames = FLAGS_train_frames;
  o.data.test_sequences = FLAGS_test_sequences;
  o.data.test_frames = FLAGS_test_frames > 0 ? FLAGS_test_frames : 300;
  o.data.seed = FLAGS_data_seed;
  o.data.test_seed = FLAGS_test_seed;
  o.data.synth_height = FLAGS_synth_height > 0 ? FLAGS_synth_height : 128;
  o.data.synth_width = FLAGS_synth_width > 0 ? FLAGS_synth_width : 416;
  o.data.seq_len = FLAGS_learn_seq_len;
  o.eval_every = FLAGS_eval_every;
  o.ranks = FLAGS_ranks;
  o.threads = FLAGS_threads > 0 ? FLAGS_threads : 1;
  o.seed = FLAGS_train_seed;
  o.out_dir = FLAGS_out.empty() ? "bench_learn" : FLAGS_out;
  o.cache_dir = FLAGS_cache;
  o.keep_checkpoints = FLAGS_learn_keep_checkpoints;
  o.eval_context = FLAGS_eval_context;
  o.rdvo_bin = std::filesystem::read_symlink("/proc/self/exe").string();
  for (const auto& w : SplitList(FLAGS_windows)) o.windows.push_back(std::stoi(w));
  const std::vector<std::string> extra = SplitList(FLAGS_train_args, ' ');
  for (const auto& config : SplitList(FLAGS_configs))
    for (const auto& preset : SplitList(FLAGS_presets))
      for (const auto& mode : SplitList(FLAGS_modes)) {
        rdvo::bench::LearnRun r;
        r.config = config;
        r.preset = preset;
        r.mode = mode;
        r.steps = FLAGS_steps;
        r.train_args = extra;
        r.name = (FLAGS_run_name.empty() ? "" : FLAGS_run_name + "-") + config + "-" + preset + "-" + mode;
        o.runs.push_back(r);
      }
  return rdvo::bench::RunLearnBenchmark(o);
}

}  // namespace rdvo::cli::bench
