// rdvo demo: the whole mission on rdvo's embedded default (a synthetic scene), or on real KITTI data:
// synth (training sequences + a held-out sequence from seeds training never sees) → preprocess (0.3 m
// keyframes, 10-frame windows, shards) → mpirun -np 2 train (tiny config, `rdvo` preset, supervised) →
// infer on the held-out sequence → eval-depth + eval-odom → inspect of a shard and of the checkpoint;
// writes OUT/report.md with the metrics next to the demo's targets (issue 13), the commands it ran and
// links to the outputs. --check-targets makes a missed target an error (CI runs it that way).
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

#include <nlohmann/json.hpp>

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
DECLARE_int32(ranks);  // apps/shared_flags.cc
DEFINE_string(demo_preset, "rdvo", "Training preset of the demo (paper | official | rdvo)");
// The demo's short schedule (issue 13, BENCHMARKS.md "Learning"): 3-frame windows at lr 2e-3 for 1300
// steps beat the preset's 10-frame windows at lr 1e-3 (and 5-frame windows) for the same minutes of
// training; inference still streams the whole held-out sequence with the LSTM states carried.
DEFINE_string(demo_lr, "2e-3", "Adam learning rate of the demo (\"\" = the preset's)");
DEFINE_int32(demo_seq_len, 3, "Window length of the demo's synthetic shards (preprocess --seq-len)");
DEFINE_int32(train_steps, 1300, "Training steps of the demo");
DEFINE_int32(synth_sequences, 16, "Synthetic training sequences (seeds --seed ...); the held-out one has seed 1000");
DEFINE_int32(synth_frames, 100, "Frames per synthetic training sequence");
DECLARE_int32(test_frames);   // apps/shared_flags.cc (demo default 300)
DECLARE_int32(synth_height);  // (demo default 64)
DECLARE_int32(synth_width);   // (demo default 208)
DEFINE_int32(demo_height, 32, "Image height of the demo's shards (the tiny config's input)");
DEFINE_int32(demo_width, 104, "Image width of the demo's shards (the tiny config's input)");
DEFINE_bool(check_targets, false,
            "Exit with status 1 when a held-out metric misses the demo's target (AbsRel <= 0.12, delta < 1.25 >= "
            "0.85, t_err <= 20 %); the report shows them either way");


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

// The demo's targets (issue 13) and the measured values, from the eval stages' --json output.
struct TargetCheck {
  std::string metric, relation;
  double target = 0, value = 0;
  bool known = false;
  bool met() const { return known && (relation == "<=" ? value <= target : value >= target); }
};

std::vector<TargetCheck> CheckTargets(const DemoRunner& runner) {
  std::vector<TargetCheck> out = {{"AbsRel", "<=", 0.12}, {"δ < 1.25", ">=", 0.85}, {"t_err (%, 7-DoF)", "<=", 20.0}};
  try {
    const auto d = nlohmann::json::parse(runner.ReadLog("depth metrics (json)"));
    out[0].value = d.at("metrics").at("abs_rel").get<double>();
    out[1].value = d.at("metrics").at("a1").get<double>();
    out[0].known = out[1].known = true;
  } catch (const std::exception&) {
  }
  try {
    const auto o = nlohmann::json::parse(runner.ReadLog("odometry metrics (json)"));
    const auto& s = o.at("sequences").at(0);
    if (s.at("num_segments").get<int64_t>() > 0) {
      out[2].value = s.at("t_err_percent").get<double>();
      out[2].known = true;
    }
  } catch (const std::exception&) {
  }
  return out;
}

void WriteReport(const fs::path& out, const DemoRunner& runner, const std::string& data_desc,
                 const std::vector<TargetCheck>& targets) {
  std::ostringstream r;
  {
    r << "# rdvo demo report\n\n";
    r << "Data: " << data_desc << ". Model config `" << FLAGS_config << "`, preset `" << FLAGS_demo_preset << "`, "
      << FLAGS_ranks << " MPI ranks, " << FLAGS_train_steps << " steps"
      << (FLAGS_demo_lr.empty() ? std::string() : " at lr " + FLAGS_demo_lr) << ", mode " << FLAGS_mode << ".\n\n";
    if (!targets.empty()) {
      r << "## Held-out metrics against the demo's targets\n\n| metric | measured | target | |\n|---|---|---|---|\n";
      for (const auto& t : targets) {
        char line[256];
        if (t.known)
          std::snprintf(line, sizeof(line), "| %s | %.4g | %s %.4g | %s |\n", t.metric.c_str(), t.value,
                        t.relation.c_str(), t.target, t.met() ? "met" : "**missed**");
        else
          std::snprintf(line, sizeof(line), "| %s | n/a | %s %.4g | **not measured** |\n", t.metric.c_str(),
                        t.relation.c_str(), t.target);
        r << line;
      }
      r << "\n";
    }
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
  if (FLAGS_test_frames <= 0) FLAGS_test_frames = 300;
  if (FLAGS_synth_height <= 0) FLAGS_synth_height = 64;
  if (FLAGS_synth_width <= 0) FLAGS_synth_width = 208;
  if (!FLAGS_kitti_raw.empty() && !FLAGS_kitti_odom.empty())
    LOG(FATAL) << "rdvo demo: give at most one of --kitti-raw and --kitti-odom";
  if (FLAGS_ranks < 1) LOG(FATAL) << "rdvo demo: --ranks must be >= 1 (got " << FLAGS_ranks << ")";
  if (FLAGS_train_steps < 1) LOG(FATAL) << "rdvo demo: --train-steps must be >= 1";
  if (FLAGS_demo_seq_len < 2) LOG(FATAL) << "rdvo demo: --demo-seq-len must be >= 2";
  const fs::path out = fs::absolute(FLAGS_out);
  fs::create_directories(out);
  const std::string rdvo = Quote(SelfExe());
  const int threads_per_rank = std::max(1, rdvo::cli::RequestedThreads() / std::max(1, FLAGS_ranks));
  const std::string size = " --height " + std::to_string(FLAGS_demo_height) + " --width " +
                           std::to_string(FLAGS_demo_width);
  DemoRunner runner(out);
  std::string data_desc, infer_input, infer_calib, gt_depth, gt_poses;
  const std::string shards = Quote((out / "shards").string());
  const bool synthetic = FLAGS_kitti_odom.empty() && FLAGS_kitti_raw.empty();
  if (synthetic) {
    data_desc = "synthetic scenes from `rdvo synth`: " + std::to_string(FLAGS_synth_sequences) + " training sequences (seeds 7-" +
                std::to_string(6 + FLAGS_synth_sequences) + ", " + std::to_string(FLAGS_synth_frames) +
                " frames each, cruise speeds 5-15 m/s varying by +-30 %, stops, turns) and one held-out sequence "
                "(seed 1000, " + std::to_string(FLAGS_test_frames) + " frames)";
    const std::string variety = " --stops --turns --speed-spread 0.5 --speed-jitter 0.3 --height " +
                                std::to_string(FLAGS_synth_height) + " --width " + std::to_string(FLAGS_synth_width);
    runner.Add("synthesise scenes",
               rdvo + " synth --out " + Quote((out / "synth").string()) + " --num-sequences " +
                   std::to_string(FLAGS_synth_sequences) + " --frames " + std::to_string(FLAGS_synth_frames) +
                   " --seed 7" + variety,
               1);
    runner.Add("synthesise held-out scene",
               rdvo + " synth --out " + Quote((out / "heldout").string()) + " --num-sequences 1 --frames " +
                   std::to_string(FLAGS_test_frames) + " --seed 1000" + variety,
               0.3);
    std::string seqs;
    for (int k = 0; k < FLAGS_synth_sequences; ++k) {
      char n[16];
      std::snprintf(n, sizeof(n), "%s%02d", k ? "," : "", k);
      seqs += n;
    }
    runner.Add("preprocess", rdvo + " preprocess --kitti-odom " + Quote((out / "synth").string()) +
                                 " --sequences " + seqs + " --out " + shards + size + " --min-baseline 0.3 --seq-len " + std::to_string(FLAGS_demo_seq_len),
               0.3);
    infer_input = (out / "heldout" / "sequences" / "00" / "image_2").string();
    infer_calib = (out / "heldout" / "sequences" / "00" / "calib.txt").string();
    gt_depth = (out / "heldout" / "sequences" / "00" / "depth").string();
    gt_poses = (out / "heldout" / "poses" / "00.txt").string();
  } else if (!FLAGS_kitti_odom.empty()) {
    data_desc = "KITTI odometry at `" + FLAGS_kitti_odom + "`, sequences " + FLAGS_demo_sequences;
    runner.Add("preprocess", rdvo + " preprocess --kitti-odom " + Quote(FLAGS_kitti_odom) + " --sequences " +
                                 FLAGS_demo_sequences + " --out " + shards + size,
               1);
    const std::string last = FLAGS_demo_sequences.substr(FLAGS_demo_sequences.find_last_of(',') + 1);
    infer_input = (fs::path(FLAGS_kitti_odom) / "sequences" / last / "image_2").string();
    infer_calib = (fs::path(FLAGS_kitti_odom) / "sequences" / last / "calib.txt").string();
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
                 shards + " --out " + run + " --config " + FLAGS_config + " --preset " + FLAGS_demo_preset +
                 " --mode " + FLAGS_mode + " --max-steps " + std::to_string(FLAGS_train_steps) + " --epochs 100000" +
                 (FLAGS_demo_lr.empty() ? std::string() : " --lr " + FLAGS_demo_lr) + " --threads " +
                 std::to_string(threads_per_rank),
             12);
  // The trainer names its newest checkpoint directory in RUN/latest.
  const std::string ckpt = "\"" + (out / "run").string() + "/$(cat " + Quote((out / "run" / "latest").string()) + ")\"";
  runner.Add("inspect checkpoint", rdvo + " inspect " + ckpt, 0.2);
  const std::string pred = Quote((out / "pred").string());
  runner.Add("infer", rdvo + " infer --checkpoint " + ckpt + " --input " + Quote(infer_input) +
                          (infer_calib.empty() || (!fs::exists(infer_calib) && !synthetic) ? std::string()
                                                                                         : " --calib " + Quote(infer_calib)) +
                          " --out " + pred,
             1);
  if (!gt_depth.empty()) {
    const std::string cmd = rdvo + " eval-depth --pred " + Quote((out / "pred" / "depth").string()) + " --gt " +
                            Quote(gt_depth) + " --crop none --max-depth 80" +
                            (FLAGS_mode == "unsupervised" ? " --median-scaling" : "");
    runner.Add("evaluate depth", cmd, 0.3);
    runner.Add("depth metrics (json)", cmd + " --json", 0.1);
  }
  if (!gt_poses.empty()) {
    const std::string cmd = rdvo + " eval-odom --gt " + Quote(gt_poses) + " --pred " +
                            Quote((out / "pred" / "poses_kitti.txt").string()) + " --align 7dof";
    runner.Add("evaluate odometry", cmd + " --plot " + Quote((out / "odom_plots").string()), 0.3);
    runner.Add("odometry metrics (json)", cmd + " --json", 0.1);
  }
  const bool ok = runner.RunAll();
  std::vector<TargetCheck> targets;
  if (synthetic && ok) targets = CheckTargets(runner);
  WriteReport(out, runner, data_desc, targets);
  std::fprintf(stderr, "rdvo demo: report at %s\n", (out / "report.md").c_str());
  if (ok) std::cout << ReadFile(out / "report.md");
  if (!ok) return 1;
  bool all_met = true;
  for (const auto& t : targets) {
    if (!t.met())
      std::fprintf(stderr, "rdvo demo: held-out %s = %s, target %s %g: %s\n", t.metric.c_str(),
                   t.known ? std::to_string(t.value).c_str() : "n/a", t.relation.c_str(), t.target,
                   t.known ? "missed" : "not measured");
    all_met = all_met && t.met();
  }
  if (FLAGS_check_targets && !all_met) {
    std::fprintf(stderr, "rdvo demo: error: the held-out metrics miss the demo's targets (--check-targets)\n");
    return 1;
  }
  return 0;
}

}  // namespace

RDVO_REGISTER_COMMAND("demo",
                      "Run the whole mission on a synthetic scene: synth, preprocess, 2-rank training, infer, eval",
                      "rdvo demo [--out DIR] [--kitti-odom ROOT --demo-sequences 00 | --kitti-raw ROOT]", Run);
