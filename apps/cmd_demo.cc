// rdvo demo: the whole mission on rdvo's embedded default (a synthetic scene), or on real KITTI data:
// synth → preprocess (0.3 m keyframes, 10-frame windows, shards) → mpirun -np 2 train (tiny config,
// supervised) → infer on a held-out sequence → eval-depth + eval-odom → inspect of a shard and of the
// checkpoint; writes OUT/report.md with the metrics, the commands it ran and links to the outputs.
//
// Every stage runs this same binary as a subprocess (exactly the command a user would type, logged in
// the report), so the demo exercises the real CLI.
#include <gflags/gflags.h>
#include <glog/logging.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "common/atomic_file.h"

// Shared (apps/shared_flags.cc): --out (default demo_out), --kitti-raw / --kitti-odom (run the demo on
// real data instead of the synthetic scene), --config (default tiny), --mode (default supervised).
DECLARE_string(out);
DECLARE_string(kitti_raw);
DECLARE_string(kitti_odom);
DECLARE_string(config);
DECLARE_string(mode);
DEFINE_string(demo_sequences, "00", "With --kitti-odom: the sequences to train on (the last one is also inferred)");
DEFINE_int32(ranks, 2, "MPI ranks for the demo's training");
DEFINE_string(demo_lr, "2e-3", "Adam learning rate of the demo (higher than the paper's 2e-4 so a few hundred steps learn)");
DEFINE_int32(train_steps, 300, "Training steps of the demo");
DEFINE_int32(synth_frames, 160, "Frames per synthetic sequence");
DEFINE_int32(demo_height, 32, "Image height of the demo's shards (the tiny config's input)");
DEFINE_int32(demo_width, 104, "Image width of the demo's shards (the tiny config's input)");

namespace fs = std::filesystem;

namespace {

std::string SelfExe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("rdvo") : p.string();
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct Stage {
  std::string name;
  std::string command;
  double weight;  // expected share of the total time, for the ETA
  std::string log;
};

class DemoRunner {
 public:
  explicit DemoRunner(fs::path out) : out_(std::move(out)) {}

  void Add(const std::string& name, const std::string& command, double weight) {
    stages_.push_back({name, command, weight, (out_ / "logs" / (Slug(name) + ".log")).string()});
  }

  // Runs all stages; returns false at the first failure (its log tail is printed).
  bool RunAll() {
    fs::create_directories(out_ / "logs");
    double total = 0, done = 0;
    for (const Stage& s : stages_) total += s.weight;
    const auto start = std::chrono::steady_clock::now();
    for (size_t i = 0; i < stages_.size(); ++i) {
      const Stage& s = stages_[i];
      const double elapsed = Seconds(start);
      const double eta = done > 0 ? elapsed / done * (total - done) : -1;
      std::fprintf(stderr, "[demo %zu/%zu] %-28s elapsed %5.0fs  ETA %s\n", i + 1, stages_.size(),
                   s.name.c_str(), elapsed, eta < 0 ? "?" : (std::to_string(static_cast<int>(eta)) + "s").c_str());
      const auto t0 = std::chrono::steady_clock::now();
      const int rc = std::system((s.command + " > " + Quote(s.log) + " 2>&1").c_str());
      const int code = WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + WTERMSIG(rc);
      timings_.push_back(Seconds(t0));
      if (code != 0) {
        std::fprintf(stderr, "rdvo demo: stage '%s' failed (exit %d). Command:\n  %s\nLast lines of %s:\n",
                     s.name.c_str(), code, s.command.c_str(), s.log.c_str());
        std::system(("tail -n 25 " + Quote(s.log) + " >&2").c_str());
        return false;
      }
      done += s.weight;
    }
    std::fprintf(stderr, "[demo] all %zu stages done in %.0fs\n", stages_.size(), Seconds(start));
    return true;
  }

  const std::vector<Stage>& stages() const { return stages_; }
  const std::vector<double>& timings() const { return timings_; }

  std::string ReadLog(const std::string& stage_name) const {
    for (const Stage& s : stages_)
      if (s.name == stage_name) {
        std::ifstream in(s.log);
        std::stringstream ss;
        ss << in.rdbuf();
        return ss.str();
      }
    return {};
  }

 private:
  static double Seconds(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  static std::string Slug(const std::string& name) {
    std::string s;
    for (char c : name) s += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
    return s;
  }

  fs::path out_;
  std::vector<Stage> stages_;
  std::vector<double> timings_;
};

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteReport(const fs::path& out, const DemoRunner& runner, const std::string& data_desc) {
  std::ostringstream r;
  {
    r << "# rdvo demo report\n\n";
    r << "Data: " << data_desc << ". Model config `" << FLAGS_config << "`, " << FLAGS_ranks
      << " MPI ranks, " << FLAGS_train_steps << " steps, mode " << FLAGS_mode << ".\n\n";
    r << "## Depth (Eigen protocol, held-out sequence)\n\n```\n" << runner.ReadLog("evaluate depth") << "```\n\n";
    r << "## Odometry (KITTI devkit metrics, held-out sequence)\n\n```\n" << runner.ReadLog("evaluate odometry")
      << "```\n\n";
    r << "Trajectory plots: [top view](odom_plots/) — depth previews: [pred/](pred/)\n\n";
    r << "## Shard\n\n```\n" << runner.ReadLog("inspect shard") << "```\n\n";
    r << "## Checkpoint\n\n```\n" << runner.ReadLog("inspect checkpoint") << "```\n\n";
    r << "## Commands\n\n| stage | seconds | command |\n|---|---|---|\n";
    for (size_t i = 0; i < runner.stages().size(); ++i) {
      const auto& s = runner.stages()[i];
      const double t = i < runner.timings().size() ? runner.timings()[i] : 0.0;
      r << "| " << s.name << " | " << static_cast<int>(t + 0.5) << " | `" << s.command << "` |\n";
    }
    r << "\nLogs of every stage: [logs/](logs/)\n";
  }
  rdvo::files::WriteFileAtomic((out / "report.md").string(), r.str());
}

int Run(int argc, char** argv) {
  if (FLAGS_out.empty()) FLAGS_out = "demo_out";
  if (FLAGS_config.empty()) FLAGS_config = "tiny";
  if (FLAGS_mode.empty()) FLAGS_mode = "supervised";
  if (!FLAGS_kitti_raw.empty() && !FLAGS_kitti_odom.empty())
    LOG(FATAL) << "rdvo demo: give at most one of --kitti-raw and --kitti-odom";
  if (FLAGS_ranks < 1) LOG(FATAL) << "rdvo demo: --ranks must be >= 1 (got " << FLAGS_ranks << ")";
  if (FLAGS_train_steps < 1) LOG(FATAL) << "rdvo demo: --train-steps must be >= 1";
  const fs::path out = fs::absolute(FLAGS_out);
  fs::create_directories(out);
  const std::string rdvo = Quote(SelfExe());
  const int threads_per_rank = std::max(1, rdvo::cli::RequestedThreads() / std::max(1, FLAGS_ranks));
  const std::string size = " --height " + std::to_string(FLAGS_demo_height) + " --width " +
                           std::to_string(FLAGS_demo_width);
  DemoRunner runner(out);
  std::string data_desc, infer_input, gt_depth, gt_poses;
  const std::string shards = Quote((out / "shards").string());
  if (FLAGS_kitti_odom.empty() && FLAGS_kitti_raw.empty()) {
    data_desc = "synthetic scene from `rdvo synth` (sequences 00-01 train, 02 held out)";
    runner.Add("synthesise scene",
               rdvo + " synth --out " + Quote((out / "synth").string()) + " --num-sequences 3 --frames " +
                   std::to_string(FLAGS_synth_frames) + " --seed 7 --stops --turns",
               1);
    runner.Add("preprocess", rdvo + " preprocess --kitti-odom " + Quote((out / "synth").string()) +
                                 " --sequences 00,01 --out " + shards + size + " --min-baseline 0.3 --seq-len 10",
               1);
    infer_input = (out / "synth" / "sequences" / "02" / "image_2").string();
    gt_depth = (out / "synth" / "sequences" / "02" / "depth").string();
    gt_poses = (out / "synth" / "poses" / "02.txt").string();
  } else if (!FLAGS_kitti_odom.empty()) {
    data_desc = "KITTI odometry at `" + FLAGS_kitti_odom + "`, sequences " + FLAGS_demo_sequences;
    runner.Add("preprocess", rdvo + " preprocess --kitti-odom " + Quote(FLAGS_kitti_odom) + " --sequences " +
                                 FLAGS_demo_sequences + " --out " + shards + size,
               1);
    const std::string last = FLAGS_demo_sequences.substr(FLAGS_demo_sequences.find_last_of(',') + 1);
    infer_input = (fs::path(FLAGS_kitti_odom) / "sequences" / last / "image_2").string();
    gt_poses = (fs::path(FLAGS_kitti_odom) / "poses" / (last + ".txt")).string();
  } else {
    data_desc = "KITTI raw at `" + FLAGS_kitti_raw + "`";
    runner.Add("preprocess",
               rdvo + " preprocess --kitti-raw " + Quote(FLAGS_kitti_raw) + " --out " + shards + size, 1);
    infer_input = (out / "shards").string();  // infer streams the shard's keyframes
  }
  runner.Add("inspect shard", rdvo + " inspect " + shards + " --verify", 0.2);
  const std::string run = Quote((out / "run").string());
  runner.Add("train (" + std::to_string(FLAGS_ranks) + " ranks)",
             "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun -np " +
                 std::to_string(FLAGS_ranks) + " --oversubscribe --bind-to none " + rdvo + " train --data " +
                 shards + " --out " + run + " --config " + FLAGS_config + " --mode " + FLAGS_mode +
                 " --max-steps " + std::to_string(FLAGS_train_steps) + " --epochs 100000 --lr " + FLAGS_demo_lr +
                 " --threads " +
                 std::to_string(threads_per_rank),
             12);
  // The trainer names its newest checkpoint directory in RUN/latest.
  const std::string ckpt = "\"" + (out / "run").string() + "/$(cat " + Quote((out / "run" / "latest").string()) + ")\"";
  runner.Add("inspect checkpoint", rdvo + " inspect " + ckpt, 0.2);
  const std::string pred = Quote((out / "pred").string());
  runner.Add("infer", rdvo + " infer --checkpoint " + ckpt + " --input " + Quote(infer_input) + " --out " + pred, 1);
  if (!gt_depth.empty())
    runner.Add("evaluate depth", rdvo + " eval-depth --pred " + Quote((out / "pred" / "depth").string()) +
                                     " --gt " + Quote(gt_depth) + " --crop none --max-depth 80" +
                                     (FLAGS_mode == "unsupervised" ? " --median-scaling" : ""),
               0.3);
  if (!gt_poses.empty())
    runner.Add("evaluate odometry", rdvo + " eval-odom --gt " + Quote(gt_poses) + " --pred " +
                                        Quote((out / "pred" / "poses_kitti.txt").string()) +
                                        " --align 7dof --plot " + Quote((out / "odom_plots").string()),
               0.3);
  const bool ok = runner.RunAll();
  WriteReport(out, runner, data_desc);
  std::fprintf(stderr, "rdvo demo: report at %s\n", (out / "report.md").c_str());
  if (ok) std::cout << ReadFile(out / "report.md");
  return ok ? 0 : 1;
}

}  // namespace

RDVO_REGISTER_COMMAND("demo",
                      "Run the whole mission on a synthetic scene: synth, preprocess, 2-rank training, infer, eval",
                      "rdvo demo [--out DIR] [--kitti-odom ROOT --demo-sequences 00 | --kitti-raw ROOT]", Run);
