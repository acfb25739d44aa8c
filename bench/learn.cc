#include "bench/learn.h"

#include <glog/logging.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <sstream>
#include <stdexcept>

#include "common/atomic_file.h"
#include "eval/depth_metrics.h"
#include "eval/infer.h"
#include "eval/odom_metrics.h"
#include "eval/plot.h"
#include "geometry/pose_io.h"
#include "model/checkpoint.h"
#include "preprocess/preprocess.h"
#include "preprocess/synth.h"

namespace rdvo::bench {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string Tail(const std::string& path, int lines) {
  std::ifstream in(path);
  std::vector<std::string> all;
  for (std::string l; std::getline(in, l);) all.push_back(l);
  std::string out;
  for (size_t i = all.size() > static_cast<size_t>(lines) ? all.size() - lines : 0; i < all.size(); ++i)
    out += all[i] + "\n";
  return out;
}

// Runs `cmd` with stdout+stderr into `log`; throws with the log's tail on failure.
void RunLogged(const std::string& cmd, const std::string& log) {
  const int rc = std::system((cmd + " > " + Quote(log) + " 2>&1").c_str());
  if (rc != 0)
    throw std::runtime_error("'" + cmd + "' failed (status " + std::to_string(rc) + "); last lines of " + log +
                             ":\n" + Tail(log, 20));
}

preprocess::SynthOptions SynthFor(const LearnDataOptions& o, bool test) {
  preprocess::SynthOptions s;
  s.frames = test ? o.test_frames : o.train_frames;
  s.sequences = test ? o.test_sequences : o.train_sequences;
  s.seed = test ? o.test_seed : o.seed;
  s.height = o.synth_height;
  s.width = o.synth_width;
  s.speed_spread = o.speed_spread;
  s.speed_jitter = o.speed_jitter;
  s.stops = o.stops;
  s.turns = o.turns;
  s.jobs = o.jobs;
  return s;
}

// Renders into dir unless dir/synth.json already describes exactly these options.
void EnsureSynth(const preprocess::SynthOptions& s, const std::string& dir) {
  const fs::path meta = fs::path(dir) / "synth.json";
  const json want = preprocess::SynthOptionsJson(s);
  if (fs::exists(meta)) {
    std::ifstream in(meta);
    json have;
    try {
      have = json::parse(in);
    } catch (const std::exception&) {
    }
    if (have == want) return;
    fs::remove_all(dir);
  }
  preprocess::SynthesiseScene(s, dir);
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / v.size();
}

}  // namespace

void LearnDataOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("bench learn: " + m); };
  if (train_sequences < 1 || test_sequences < 1) fail("need at least one train and one test sequence");
  if (train_frames < 12 || test_frames < 12) fail("sequences need at least 12 frames");
  const uint64_t a0 = seed, a1 = seed + train_sequences, b0 = test_seed, b1 = test_seed + test_sequences;
  if (a0 < b1 && b0 < a1)
    fail("the test seeds [" + std::to_string(b0) + ", " + std::to_string(b1) + ") overlap the training seeds [" +
         std::to_string(a0) + ", " + std::to_string(a1) + ")");
  if (jobs < 1) fail("jobs must be >= 1");
  if (seq_len < 2) fail("seq_len must be >= 2");
}

json LearnDataOptions::ToJson() const {
  return {{"train_sequences", train_sequences}, {"train_frames", train_frames}, {"test_sequences", test_sequences},
          {"test_frames", test_frames},         {"seed", seed},                 {"test_seed", test_seed},
          {"synth_height", synth_height},       {"synth_width", synth_width},   {"speed_spread", speed_spread},
          {"speed_jitter", speed_jitter},       {"stops", stops},               {"turns", turns},
          {"seq_len", seq_len}};
}

std::vector<HeldOutSequence> LoadHeldOut(const std::string& synth_dir) {
  std::vector<HeldOutSequence> out;
  const fs::path root(synth_dir);
  if (!fs::is_directory(root / "sequences")) throw std::runtime_error(synth_dir + ": no sequences/ folder");
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(root / "sequences"))
    if (e.is_directory()) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  for (const auto& name : names) {
    HeldOutSequence s;
    s.name = name;
    const fs::path seq = root / "sequences" / name;
    for (const auto& e : fs::directory_iterator(seq / "image_2"))
      if (e.path().extension() == ".png") s.images.push_back(e.path().string());
    std::sort(s.images.begin(), s.images.end());
    for (const auto& img : s.images) {
      const fs::path d = seq / "depth" / fs::path(img).filename();
      if (!fs::exists(d)) throw std::runtime_error(d.string() + ": missing (every image needs its depth)");
      s.depths.push_back(d.string());
    }
    s.poses_path = (root / "poses" / (name + ".txt")).string();
    s.T_world_cam = geometry::ReadPoseFile(s.poses_path).T_world_cam;
    if (s.T_world_cam.size() != s.images.size())
      throw std::runtime_error(s.poses_path + ": " + std::to_string(s.T_world_cam.size()) + " poses for " +
                               std::to_string(s.images.size()) + " images");
    s.K = eval::ReadCalibration((seq / "calib.txt").string());
    out.push_back(std::move(s));
  }
  if (out.empty()) throw std::runtime_error(synth_dir + ": no sequences");
  return out;
}

LearnData PrepareLearnData(const LearnDataOptions& o, const std::string& cache_dir, int height, int width) {
  o.Check();
  LearnData d;
  d.train_synth = (fs::path(cache_dir) / "train").string();
  d.test_synth = (fs::path(cache_dir) / "test").string();
  const double t0 = Now();
  EnsureSynth(SynthFor(o, false), d.train_synth);
  EnsureSynth(SynthFor(o, true), d.test_synth);
  const double t1 = Now();
  preprocess::PreprocessOptions p;
  p.kitti_odom = d.train_synth;
  for (int k = 0; k < o.train_sequences; ++k) {
    char n[16];
    std::snprintf(n, sizeof(n), "%02d", k);
    p.sequences.push_back(n);
  }
  p.out_dir = (fs::path(cache_dir) / ("shards_" + std::to_string(height) + "x" + std::to_string(width) +
                                      (o.seq_len == 10 ? std::string() : "_len" + std::to_string(o.seq_len))))
                  .string();
  p.seq_len = o.seq_len;
  p.height = height;
  p.width = width;
  p.jobs = o.jobs;
  p.progress = false;
  const auto r = preprocess::RunPreprocess(p);  // skips complete shards of an identical earlier run
  d.train_shards = p.out_dir;
  d.test = LoadHeldOut(d.test_synth);
  std::printf("bench learn: data in %s: %d train sequences (%ld keyframes), %d held-out sequences; synth %.0f s, "
              "preprocess %.0f s\n",
              cache_dir.c_str(), o.train_sequences, static_cast<long>(r.kept_frames), o.test_sequences, t1 - t0,
              r.seconds);
  return d;
}

json HeldOutMetrics::ToJson() const {
  return {{"abs_rel", abs_rel}, {"sq_rel", sq_rel},   {"rmse", rmse},         {"rmse_log", rmse_log},
          {"a1", a1},           {"depth_images", depth_images}, {"t_err", t_err}, {"r_err", r_err},
          {"ate", ate},         {"t_err_net", t_err_net}, {"r_err_net", r_err_net}, {"ate_net", ate_net},
          {"segments", segments}, {"refined", refined}};
}

namespace {

struct SequencePrediction {
  std::vector<Eigen::Matrix4d> T_refined, T_net;
  std::vector<eval::DepthImageResult> depth;
};

cv::Mat DepthOf(const torch::Tensor& inv_depth, int H, int W) {
  const torch::Tensor z = (1.0 / inv_depth.reshape({H, W})).to(torch::kFloat32).contiguous();
  return cv::Mat(H, W, CV_32F, const_cast<float*>(z.data_ptr<float>())).clone();
}

SequencePrediction PredictSequence(const model::LoadedModel& m, const HeldOutSequence& s, const EvalOptions& o) {
  const auto& cfg = m.config;
  const cv::Mat first = eval::ReadRgbImage(s.images[0]);
  const Eigen::Matrix3d K_net = eval::ScaleIntrinsics(s.K, first.cols, first.rows, cfg.width, cfg.height);
  eval::StreamingInference stream(m.depth, m.pose, cfg, 0, K_net, o.context);
  Eigen::Matrix4d T_world_cam_net = Eigen::Matrix4d::Identity();  // chained from the pose net's own poses
  eval::DepthEvalOptions eo;
  eo.crop = eval::DepthCrop::kNone;
  eo.max_depth = o.max_depth;
  eo.median_scaling = o.median_scaling;
  SequencePrediction p;
  for (size_t i = 0; i < s.images.size(); ++i) {
    const torch::Tensor x = eval::FrameToTensor(i == 0 ? first : eval::ReadRgbImage(s.images[i]), cfg.height, cfg.width);
    const auto r = stream.Step(x);
    T_world_cam_net = T_world_cam_net * r.T_prev_cur_net;
    p.T_refined.push_back(r.T_world_cam);
    p.T_net.push_back(T_world_cam_net);
    if (static_cast<int>(i) % o.depth_every == 0) {
      const cv::Mat gt = eval::ReadDepthFile(s.depths[i]);
      p.depth.push_back(eval::EvaluateDepthImage(DepthOf(r.inv_depth, cfg.height, cfg.width), gt, eo,
                                                 s.name + "/" + std::to_string(i)));
    }
  }
  return p;
}

}  // namespace

HeldOutMetrics EvaluateCheckpoint(const std::string& checkpoint_dir, const std::vector<HeldOutSequence>& sequences,
                                  const EvalOptions& o) {
  torch::NoGradGuard no_grad;
  model::LoadedModel m = model::LoadModel(checkpoint_dir);
  m.depth->eval();
  m.pose->eval();
  std::vector<eval::DepthImageResult> images;
  HeldOutMetrics h;
  h.refined = m.config.pose_refine();
  double t_sum = 0, r_sum = 0, tn_sum = 0, rn_sum = 0;
  std::vector<double> ate, ate_net;
  eval::OdomEvalOptions oo;
  oo.align = eval::Alignment::k7Dof;
  for (const auto& s : sequences) {
    SequencePrediction p = PredictSequence(m, s, o);
    images.insert(images.end(), p.depth.begin(), p.depth.end());
    geometry::PoseFile gt;
    gt.T_world_cam = s.T_world_cam;
    for (size_t i = 0; i < gt.T_world_cam.size(); ++i) gt.frame_index.push_back(static_cast<int64_t>(i));
    geometry::PoseFile pr = gt, pn = gt;
    pr.T_world_cam = p.T_refined;
    pn.T_world_cam = p.T_net;
    const eval::OdomResult a = eval::EvaluateOdometry(gt, pr, oo, s.name);
    const eval::OdomResult b = eval::EvaluateOdometry(gt, pn, oo, s.name);
    t_sum += a.t_err_percent * a.num_segments;
    r_sum += a.r_err_deg_per_100m * a.num_segments;
    tn_sum += b.t_err_percent * b.num_segments;
    rn_sum += b.r_err_deg_per_100m * b.num_segments;
    h.segments += a.num_segments;
    ate.push_back(a.ate_m);
    ate_net.push_back(b.ate_m);
  }
  const eval::DepthSummary d = eval::Summarize(images, o.median_scaling);
  h.abs_rel = d.mean.abs_rel;
  h.sq_rel = d.mean.sq_rel;
  h.rmse = d.mean.rmse;
  h.rmse_log = d.mean.rmse_log;
  h.a1 = d.mean.a1;
  h.depth_images = d.num_images;
  if (h.segments > 0) {
    h.t_err = t_sum / h.segments;
    h.r_err = r_sum / h.segments;
    h.t_err_net = tn_sum / h.segments;
    h.r_err_net = rn_sum / h.segments;
  }
  h.ate = Mean(ate);
  h.ate_net = Mean(ate_net);
  return h;
}

std::vector<std::pair<int, double>> WindowAblation(const std::string& checkpoint_dir,
                                                   const std::vector<HeldOutSequence>& sequences,
                                                   const std::vector<int>& windows, int every, bool median_scaling) {
  TORCH_CHECK(!windows.empty() && every >= 1, "WindowAblation: need windows and every >= 1");
  torch::NoGradGuard no_grad;
  model::LoadedModel m = model::LoadModel(checkpoint_dir);
  m.depth->eval();
  m.pose->eval();
  const auto& cfg = m.config;
  const int w_max = *std::max_element(windows.begin(), windows.end());
  eval::DepthEvalOptions eo;
  eo.crop = eval::DepthCrop::kNone;
  eo.median_scaling = median_scaling;
  std::map<int, std::vector<eval::DepthImageResult>> per_window;
  for (const auto& s : sequences) {
    std::vector<torch::Tensor> frames;
    for (const auto& img : s.images) frames.push_back(eval::FrameToTensor(eval::ReadRgbImage(img), cfg.height, cfg.width));
    for (int t = w_max - 1; t < static_cast<int>(frames.size()); t += every) {
      const cv::Mat gt = eval::ReadDepthFile(s.depths[t]);
      for (int w : windows) {
        model::SequenceRunner runner(m.depth, m.pose);
        torch::Tensor xi;
        for (int k = t - w + 1; k <= t; ++k) xi = runner.Step(frames[k]).inv_depth;
        per_window[w].push_back(
            eval::EvaluateDepthImage(DepthOf(xi, cfg.height, cfg.width), gt, eo, s.name + "/" + std::to_string(t)));
      }
    }
  }
  std::vector<std::pair<int, double>> out;
  for (int w : windows) out.push_back({w, eval::Summarize(per_window[w], median_scaling).mean.abs_rel});
  return out;
}

void LearnBenchOptions::Check() const {
  data.Check();
  auto fail = [](const std::string& m) { throw std::invalid_argument("bench learn: " + m); };
  if (runs.empty()) fail("no runs");
  if (eval_every < 1) fail("--eval-every must be >= 1");
  if (ranks < 1 || threads < 1) fail("--ranks and --threads must be >= 1");
  if (eval_context < 0 || eval_context == 1) fail("--eval-context must be 0 (off) or >= 2");
  if (out_dir.empty()) fail("--out is required");
  if (rdvo_bin.empty()) fail("the rdvo binary is unknown");
  for (const auto& r : runs)
    if (r.steps < 1) fail("run " + r.name + ": steps must be >= 1");
}

namespace {

// step -> cumulative training seconds (rank 0's step_time), from metrics.jsonl.
std::map<int64_t, double> CumulativeStepTime(const std::string& metrics_path) {
  std::map<int64_t, double> out;
  std::ifstream in(metrics_path);
  double total = 0;
  for (std::string line; std::getline(in, line);) {
    json j;
    try {
      j = json::parse(line);
    } catch (const std::exception&) {
      continue;
    }
    if (!j.contains("step_time")) continue;
    total += j.at("step_time").get<double>();
    out[j.at("step").get<int64_t>()] = total;
  }
  return out;
}

std::vector<std::pair<int64_t, std::string>> Checkpoints(const fs::path& run_dir) {
  std::vector<std::pair<int64_t, std::string>> out;
  const std::regex re(R"(ckpt-(\d+))");
  for (const auto& e : fs::directory_iterator(run_dir)) {
    std::smatch m;
    const std::string n = e.path().filename().string();
    if (std::regex_match(n, m, re) && fs::exists(e.path() / "trainer_state.json"))
      out.push_back({std::stoll(m[1]), e.path().string()});
  }
  std::sort(out.begin(), out.end());
  return out;
}

struct Row {
  std::string run;
  int64_t step = 0;
  double minutes = 0;
  HeldOutMetrics m;
  std::optional<HeldOutMetrics> ctx;  // with the --eval-context inference context
};

void PrintTable(const std::string& title, const std::vector<Row>& rows, int context) {
  std::printf("\n%s\n\n", title.c_str());
  if (context > 0) std::printf("(every row twice: states carried over each whole sequence, then `ctx`: %d-frame context)\n\n", context);
  std::printf("| step | train min | AbsRel | SqRel | RMSE | δ<1.25 | t_err %% | r_err °/100m | ATE m | t_err net %% | r_err net | segments |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& r : rows) {
    const auto print = [&](const char* label, const HeldOutMetrics& m) {
      std::printf("| %ld%s | %.1f | %.4f | %.3f | %.3f | %.3f | %.2f | %.2f | %.2f | %.2f | %.2f | %ld |\n",
                  static_cast<long>(r.step), label, r.minutes, m.abs_rel, m.sq_rel, m.rmse, m.a1, m.t_err, m.r_err,
                  m.ate, m.t_err_net, m.r_err_net, static_cast<long>(m.segments));
    };
    print("", r.m);
    if (r.ctx) print(" ctx", *r.ctx);
  }
  std::fflush(stdout);
}

void WritePlots(const fs::path& dir, const std::vector<Row>& rows, const std::vector<LearnRun>& runs, int context) {
  fs::create_directories(dir);
  static const unsigned char colours[][3] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44}, {214, 39, 40},
                                             {148, 103, 189}, {140, 86, 75}, {227, 119, 194}, {127, 127, 127}};
  const std::vector<std::pair<std::string, std::string>> metrics = {
      {"abs_rel", "AbsRel"}, {"a1", "delta < 1.25"}, {"t_err", "t_err (%, 7-DoF)"}, {"r_err", "r_err (deg/100 m)"},
      {"ate", "ATE (m, 7-DoF)"}};
  for (const auto& [key, label] : metrics) {
    for (const bool by_time : {false, true}) {
      std::vector<eval::PlotSeries> series;
      for (size_t n = 0; n < runs.size() * (context > 0 ? 2 : 1); ++n) {
        const size_t k = n % runs.size();
        const bool with_context = n >= runs.size();
        eval::PlotSeries s;
        s.name = with_context ? runs[k].name + " (" + std::to_string(context) + "-frame context)" : runs[k].name;
        s.r = colours[n % 8][0];
        s.g = colours[n % 8][1];
        s.b = colours[n % 8][2];
        s.markers = true;
        for (const auto& r : rows) {
          if (r.run != runs[k].name || (with_context && !r.ctx)) continue;
          const json j = with_context ? r.ctx->ToJson() : r.m.ToJson();
          const double y = j.at(key).get<double>();
          if ((key == "t_err" || key == "r_err") && j.at("segments").get<int64_t>() == 0) continue;
          s.points.push_back({by_time ? r.minutes : static_cast<double>(r.step), y});
        }
        if (!s.points.empty()) series.push_back(std::move(s));
      }
      if (series.empty()) continue;
      eval::PlotOptions po;
      po.title = label + " on held-out sequences";
      po.x_label = by_time ? "training wall time (min)" : "step";
      po.y_label = label;
      eval::WriteLinePlot((dir / (key + (by_time ? "_vs_minutes" : "_vs_steps"))).string(), series, po);
    }
  }
}

}  // namespace

int RunLearnBenchmark(const LearnBenchOptions& o) {
  o.Check();
  const fs::path out(o.out_dir);
  fs::create_directories(out);
  const std::string cache = o.cache_dir.empty() ? (out / "data").string() : o.cache_dir;
  std::vector<Row> all_rows;
  std::map<std::string, LearnData> data_by_size;
  json summary = json::array();
  for (const auto& run : o.runs) {
    const auto cfg = model::ModelConfig::Preset(run.config);
    const std::string size = std::to_string(cfg.height) + "x" + std::to_string(cfg.width);
    if (!data_by_size.count(size)) data_by_size[size] = PrepareLearnData(o.data, cache, cfg.height, cfg.width);
    const LearnData& data = data_by_size[size];
    const fs::path run_dir = out / "runs" / run.name;
    fs::remove_all(run_dir);
    fs::create_directories(run_dir);
    std::ostringstream cmd;
    cmd << "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun -np " << o.ranks
        << " --oversubscribe --bind-to none " << Quote(o.rdvo_bin) << " train --data " << Quote(data.train_shards)
        << " --out " << Quote((run_dir / "train").string()) << " --config " << run.config << " --preset "
        << run.preset << " --mode " << run.mode << " --max-steps " << run.steps << " --epochs 100000 --threads "
        << o.threads << " --ckpt-every " << o.eval_every
        << " --ckpt-minutes 0 --keep-checkpoints 0 --seed " << o.seed << " --log-every 50";
    for (const auto& a : run.train_args) cmd << " " << a;
    std::printf("\nbench learn: run %s: %s\n", run.name.c_str(), cmd.str().c_str());
    std::fflush(stdout);
    const double t0 = Now();
    RunLogged(cmd.str(), (run_dir / "train.log").string());
    const double train_wall = Now() - t0;
    const auto times = CumulativeStepTime((run_dir / "train" / "metrics.jsonl").string());
    EvalOptions eo;
    eo.median_scaling = run.mode == "unsupervised";
    std::vector<Row> rows;
    const auto ckpts = Checkpoints(run_dir / "train");
    for (size_t k = 0; k < ckpts.size(); ++k) {
      Row r;
      r.run = run.name;
      r.step = ckpts[k].first;
      const auto it = times.find(r.step);
      r.minutes = it == times.end() ? 0.0 : it->second / 60.0;
      r.m = EvaluateCheckpoint(ckpts[k].second, data.test, eo);
      if (o.eval_context > 0) {
        EvalOptions ec = eo;
        ec.context = o.eval_context;
        r.ctx = EvaluateCheckpoint(ckpts[k].second, data.test, ec);
      }
      rows.push_back(r);
      json line = {{"run", run.name},   {"config", run.config}, {"preset", run.preset}, {"mode", run.mode},
                   {"step", r.step},    {"train_minutes", r.minutes}, {"metrics", r.m.ToJson()}};
      if (r.ctx) {
        line["eval_context"] = o.eval_context;
        line["context_metrics"] = r.ctx->ToJson();
      }
      files::AppendLine((out / "learn.jsonl").string(), line.dump());
      if (!o.keep_checkpoints && k + 1 < ckpts.size()) fs::remove_all(ckpts[k].second);
    }
    char title[512];
    std::snprintf(title, sizeof(title), "### %s (config %s, preset %s, %s; %ld steps, %.1f min wall incl. checkpoints)",
                  run.name.c_str(), run.config.c_str(), run.preset.c_str(), run.mode.c_str(),
                  static_cast<long>(run.steps), train_wall / 60.0);
    PrintTable(title, rows, o.eval_context);
    json s = {{"run", run.name}, {"train_wall_minutes", train_wall / 60.0}};
    if (!o.windows.empty() && !ckpts.empty()) {
      const auto ab = WindowAblation(ckpts.back().second, data.test, o.windows, 5, eo.median_scaling);
      std::printf("\nwindow ablation (last checkpoint, every 5th frame, AbsRel):");
      for (const auto& [w, a] : ab) {
        std::printf("  w=%d %.4f", w, a);
        s["window_abs_rel"][std::to_string(w)] = a;
      }
      std::printf("\n");
    }
    summary.push_back(s);
    all_rows.insert(all_rows.end(), rows.begin(), rows.end());
    WritePlots(out / "plots", all_rows, o.runs, o.eval_context);
  }
  files::WriteFileAtomic((out / "summary.json").string(), summary.dump(2) + "\n");
  std::printf("\nbench learn: %s/learn.jsonl, plots in %s/plots\n", o.out_dir.c_str(), o.out_dir.c_str());
  return 0;
}

}  // namespace rdvo::bench
