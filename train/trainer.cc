#include "train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <glog/logging.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <cerrno>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>

#include "common/atomic_file.h"
#include "common/fault_hooks.h"
#include "common/progress_line.h"
#include "geometry/direct_align.h"
#include "geometry/se3.h"
#include "model/checkpoint.h"
#include "model/sequence.h"
#include "tensorboard/event_writer.h"
#ifdef RDVO_HAVE_EVAL
#include <opencv2/core.hpp>

#include "eval/depth_metrics.h"
#include "eval/depth_preview.h"
#endif

namespace rdvo::train {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void OnStopSignal(int sig) {
  if (sig == SIGINT && g_stop_signal != 0) {  // Ctrl-C twice: the default action, now
    std::signal(SIGINT, SIG_DFL);
    std::raise(SIGINT);
    return;
  }
  g_stop_signal = sig;
}

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Fixed order of the logged loss terms (the allreduce carries them as scalars).
const std::vector<std::string>& TermNames() {
  // The last 12: the released code's loss entries (--loss-reduction official, OfficialLossEntries).
  static const std::vector<std::string> names = {
      "total",      "reprojection", "mask_reg",   "photometric", "fb_consistency", "smoothness", "depth_l1",
      "grad_similarity", "pose_distill", "depth_fw", "depth_bw",  "grad_fw",     "grad_bw",        "pose_fw",
      "pose_bw",    "mask_fw",      "mask_bw",    "consist_fw",  "consist_bw",   "smooth_fw",  "smooth_bw"};
  return names;
}

// " name=value" for every entry (%.4g): the loss terms of a progress line, the validation metrics.
std::string FormatTerms(const std::map<std::string, double>& terms) {
  std::string out;
  for (const auto& [k, v] : terms) {
    char buf[96];
    std::snprintf(buf, sizeof(buf), " %s=%.4g", k.c_str(), v);
    out += buf;
  }
  return out;
}

std::string Hex(const torch::Tensor& bytes) {
  const auto t = bytes.contiguous();
  const auto* p = t.data_ptr<uint8_t>();
  static const char* digits = "0123456789abcdef";
  std::string s;
  s.reserve(t.numel() * 2);
  for (int64_t i = 0; i < t.numel(); ++i) {
    s.push_back(digits[p[i] >> 4]);
    s.push_back(digits[p[i] & 15]);
  }
  return s;
}

torch::Tensor Unhex(const std::string& s, const std::string& where) {
  if (s.size() % 2) throw std::runtime_error(where + ": odd-length hex string");
  auto t = torch::empty({static_cast<int64_t>(s.size() / 2)}, torch::kUInt8);
  auto* p = t.data_ptr<uint8_t>();
  auto nib = [&](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    throw std::runtime_error(where + ": bad hex digit");
  };
  for (size_t i = 0; i < s.size() / 2; ++i) p[i] = static_cast<uint8_t>(nib(s[2 * i]) * 16 + nib(s[2 * i + 1]));
  return t;
}

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  try {
    return json::parse(in);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": invalid JSON: " + e.what());
  }
}

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const int64_t s = static_cast<int64_t>(seconds + 0.5);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", static_cast<long>(s / 3600), static_cast<long>((s / 60) % 60),
                static_cast<long>(s % 60));
  return buf;
}

}  // namespace

TrainBatch MakeBatch(const std::vector<TrainWindow>& windows) {
  TORCH_CHECK(!windows.empty(), "MakeBatch: no windows");
  std::vector<torch::Tensor> images, Ks, depths;
  bool all_depth = true;
  for (const auto& w : windows) {
    TORCH_CHECK(w.images.dim() == 4 && w.images.size(1) == 3, "window images must be [T, 3, H, W], got ",
                w.images.sizes());
    TORCH_CHECK(w.images.sizes() == windows[0].images.sizes(), "windows of one batch differ in shape: ",
                w.images.sizes(), " vs ", windows[0].images.sizes());
    images.push_back(w.images.to(torch::kFloat));
    Ks.push_back(w.K.to(torch::kFloat));
    all_depth = all_depth && w.depth.defined();
    if (w.depth.defined()) depths.push_back(w.depth.to(torch::kFloat));
  }
  TrainBatch b;
  b.images = torch::stack(images, 0);
  b.K = torch::stack(Ks, 0);
  if (all_depth) b.depth = torch::stack(depths, 0);
  return b;
}

TrainWindow AugmentWindow(const TrainWindow& window, const pipeline::AugmentOptions& options, uint64_t seed,
                          int epoch, int64_t index) {
  if (!options.any()) return window;
  const pipeline::AugmentParams params =
      pipeline::SampleAugmentParams(options, pipeline::AugmentSeed(seed, epoch, index));
  if (params.identity()) return window;
  pipeline::WindowSample s;
  s.images = window.images.to(torch::kFloat);
  s.K = window.K.to(torch::kFloat);
  if (window.depth.defined()) s.depth = window.depth.to(torch::kFloat);
  s.has_depth = window.depth.defined();
  pipeline::ApplyAugment(&s, params);  // T_world_cam undefined: training needs no GT poses
  return {s.images, s.K, s.depth};
}

LossTerms TrainingLoss(model::DepthNet& depth, model::PoseNet& pose, const TrainBatch& batch,
                       const LossOptions& options, geometry::RotationParam rotation) {
  TORCH_CHECK(batch.images.dim() == 5, "batch images must be [B, T, 3, H, W], got ", batch.images.sizes());
  TORCH_CHECK(batch.images.size(1) >= 2, "training windows need at least 2 frames, got ", batch.images.size(1));
  const auto out = model::RunForwardBackward(depth, pose, batch.images);
  const bool normalize = !options.supervised && options.depth_scale_normalize;
  const auto xi_fw = normalize ? NormalizeWindowInverseDepth(out.forward.inv_depth) : out.forward.inv_depth;
  const auto xi_bw = normalize ? NormalizeWindowInverseDepth(out.backward.inv_depth) : out.backward.inv_depth;
  auto P_fw = geometry::PoseVecToMatrix(out.forward.pose_vec, rotation);
  auto P_bw = geometry::PoseVecToMatrix(out.backward.pose_vec, rotation);
  // The self-warp (self_weight > 0) reads the pose net's own frame-0 prediction from row 0 (no other
  // term reads row 0).
  const bool self_warp = options.reprojection.self_weight > 0.0;
  auto with_first = [&](const torch::Tensor& P, const torch::Tensor& first_raw) {
    if (!self_warp) return P;
    return torch::cat({geometry::PoseVecToMatrix(first_raw.unsqueeze(1), rotation), P.narrow(1, 1, P.size(1) - 1)}, 1);
  };
  P_fw = with_first(P_fw, out.forward.first_raw_pose_vec);
  P_bw = with_first(P_bw, out.backward.first_raw_pose_vec);
  const model::ModelConfig& cfg = pose->config();
  if (!cfg.pose_refine()) {
    return ComputeLosses(batch.images, xi_fw, P_fw, xi_bw, P_bw, batch.K, batch.depth, options);
  }
  const auto refine = cfg.PoseRefineOptions();
  const auto P_fw_ref =
      geometry::RefineConsecutivePoses(batch.images, 1.0 / xi_fw.detach(), P_fw, batch.K, refine);
  // The reversed sequence's poses are the inverses of the forward ones: row k of S_bw maps original frame
  // T-1-k into T-k, i.e. P_bw[k] = P_fw[T-k]^-1 (k >= 1). One refinement serves both directions.
  const int64_t T = batch.images.size(1);
  const auto P_bw_ref = torch::cat(
      {P_fw_ref.narrow(1, 0, 1), geometry::SE3Inverse(P_fw_ref.narrow(1, 1, T - 1).flip({1}))}, 1);
  auto first_of = [&](const torch::Tensor& P_ref, const torch::Tensor& P_net) {
    return self_warp ? torch::cat({P_net.narrow(1, 0, 1), P_ref.narrow(1, 1, T - 1)}, 1) : P_ref;
  };
  LossTerms terms = ComputeLosses(batch.images, xi_fw, first_of(P_fw_ref, P_fw), xi_bw, first_of(P_bw_ref, P_bw),
                                  batch.K, batch.depth, options);
  // Pose net towards the refined poses: frames >= 1 (frame 0 is identity by definition).
  const auto target = torch::cat({geometry::MatrixToPoseVec(P_fw_ref, rotation),
                                  geometry::MatrixToPoseVec(P_bw_ref, rotation)}, 0).narrow(1, 1, T - 1);
  const auto pred = torch::cat({out.forward.pose_vec, out.backward.pose_vec}, 0).narrow(1, 1, T - 1);
  const auto diff = (pred - target.to(pred.dtype())).abs();
  const auto distill = diff.narrow(2, 0, 3).sum(2).mean() + 10.0 * diff.narrow(2, 3, 3).sum(2).mean();
  if (options.weights.pose_distill > 0) terms.total = terms.total + options.weights.pose_distill * distill;
  terms.terms["pose_distill"] = distill.detach();
  terms.terms["total"] = terms.total.detach();
  return terms;
}

std::map<std::string, double> Evaluate(model::DepthNet& depth, model::PoseNet& pose, const WindowSource& source,
                                       const LossOptions& options, geometry::RotationParam rotation,
                                       int64_t max_windows) {
  torch::NoGradGuard no_grad;
  const bool was_training = depth->is_training();
  depth->eval();
  pose->eval();
  const int64_t n = max_windows > 0 ? std::min(max_windows, source.size()) : source.size();
  double photometric = 0, depth_l1 = 0;
  int64_t with_depth = 0;
#ifdef RDVO_HAVE_EVAL
  std::vector<eval::DepthImageResult> images;
#endif
  ReprojectionOptions rep = options.reprojection;
  rep.multi_view = false;
  for (int64_t i = 0; i < n; ++i) {
    const auto b = MakeBatch({source.Get(i)});
    const auto seq = model::RunSequence(depth, pose, b.images);
    auto P = geometry::PoseVecToMatrix(seq.pose_vec, rotation);
    if (pose->config().pose_refine())
      P = geometry::RefineConsecutivePoses(b.images, 1.0 / seq.inv_depth, P, b.K, pose->config().PoseRefineOptions());
    photometric += MultiViewReprojection(b.images, seq.inv_depth, P, b.K, rep).consecutive_photometric.item<double>();
    if (b.depth.defined()) {
      depth_l1 += InverseDepthL1(seq.inv_depth, b.depth).item<double>();
      ++with_depth;
#ifdef RDVO_HAVE_EVAL
      const int64_t T = b.images.size(1), H = b.images.size(3), W = b.images.size(4);
      for (int64_t t = 0; t < T; ++t) {
        auto pred = (1.0 / seq.inv_depth[0][t][0]).contiguous().to(torch::kFloat);
        auto gt = b.depth[0][t][0].contiguous().to(torch::kFloat);
        cv::Mat pm(static_cast<int>(H), static_cast<int>(W), CV_32F, pred.data_ptr<float>());
        cv::Mat gm(static_cast<int>(H), static_cast<int>(W), CV_32F, gt.data_ptr<float>());
        eval::DepthEvalOptions eo;
        eo.crop = eval::DepthCrop::kNone;
        eo.median_scaling = true;
        if (cv::countNonZero(gm > eo.min_depth) == 0) continue;
        images.push_back(eval::EvaluateDepthImage(pm.clone(), gm.clone(), eo, "val"));
      }
#endif
    }
  }
  if (was_training) {
    depth->train();
    pose->train();
  }
  std::map<std::string, double> m;
  m["photometric"] = n > 0 ? photometric / n : 0.0;
  if (with_depth > 0) m["depth_l1"] = depth_l1 / with_depth;
#ifdef RDVO_HAVE_EVAL
  if (!images.empty()) {
    const auto s = eval::Summarize(images, true);
    const auto names = eval::DepthMetrics::Names();
    const auto values = s.mean.Values();
    for (size_t k = 0; k < names.size(); ++k) m[names[k]] = values[k];
  }
#endif
  return m;
}

void InstallStopSignalHandlers() {
  std::signal(SIGTERM, OnStopSignal);
  std::signal(SIGUSR1, OnStopSignal);
  std::signal(SIGINT, OnStopSignal);
}
bool StopRequested() { return g_stop_signal != 0; }
void ClearStopRequest() { g_stop_signal = 0; }

Trainer::Trainer(TrainOptions options, model::ModelConfig model_config, std::shared_ptr<const WindowSource> train,
                 std::shared_ptr<const WindowSource> val, const Communicator& comm, std::string out_dir,
                 const std::string& resume)
    : options_(std::move(options)),
      model_config_(std::move(model_config)),
      train_(std::move(train)),
      val_(std::move(val)),
      comm_(comm),
      out_dir_(std::move(out_dir)) {
  options_.loss.supervised = options_.mode == TrainMode::kSupervised;
  options_.Check();
  model_config_.Check();
  if (!train_ || train_->size() == 0) throw std::invalid_argument("Trainer: the training set is empty");
  if (out_dir_.empty()) throw std::invalid_argument("Trainer: an output directory is required");
  {
    const auto w = train_->Get(0);
    TORCH_CHECK(w.images.dim() == 4 && w.images.size(2) == model_config_.height &&
                    w.images.size(3) == model_config_.width,
                "training windows are ", w.images.sizes(), " but the model config '", model_config_.name,
                "' expects ", model_config_.height, "x", model_config_.width, " frames");
    window_frames_ = w.images.size(0);
    if (options_.loss.supervised && !w.depth.defined())
      throw std::invalid_argument("--mode supervised needs ground-truth depth, but the training data has none");
  }
  torch::manual_seed(options_.seed);  // identical initialisation on every rank (and broadcast anyway)
  std::string resume_dir;
  if (!resume.empty()) {
    resume_dir = ResolveCheckpoint(resume);
    model::CheckConfigMatches(model_config_, model::LoadModelConfig(resume_dir), "--resume " + resume_dir);
    auto loaded = model::LoadModel(resume_dir);
    depth_ = loaded.depth;
    pose_ = loaded.pose;
  } else {
    depth_ = model::DepthNet(model_config_);
    pose_ = model::PoseNet(model_config_);
  }
  depth_->train();
  pose_->train();
  model::SetPrecision(depth_, pose_, options_.precision);
  comm_.BroadcastModule(*depth_);
  comm_.BroadcastModule(*pose_);

  std::vector<torch::Tensor> params = depth_->parameters();
  for (auto& p : pose_->parameters()) params.push_back(p);
  optimizer_ = std::make_unique<torch::optim::Adam>(
      params, torch::optim::AdamOptions(options_.lr).betas({options_.beta1, options_.beta2}).eps(options_.adam_eps));
  current_lr_ = options_.lr;
  auto state = GradientSynchronizer::CollectState({depth_.ptr().get(), pose_.ptr().get()});
  sync_ = std::make_unique<GradientSynchronizer>(state.first, state.second, static_cast<int>(TermNames().size()),
                                                 comm_);
  sampler_ = std::make_unique<pipeline::DistributedSampler>(train_->size(), comm_.rank(), comm_.world(),
                                                            options_.seed, options_.shuffle);
  global_batch_.world = comm_.world();
  global_batch_.batch = options_.batch;
  global_batch_.accumulate = std::max(1, options_.accumulate);
  if (!resume_dir.empty()) LoadCheckpoint(resume_dir);  // may resolve accumulate (auto) differently
  steps_per_epoch_ = pipeline::StepsLeftInEpoch(train_->size(), 0, global_batch_.size());
  // Steps done + steps left at this run's global batch (the same as epochs x steps per epoch unless a
  // resume changed the global batch mid-run).
  total_steps_ = global_step_;
  if (epoch_ < options_.epochs)
    total_steps_ += pipeline::StepsLeftInEpoch(train_->size(), epoch_position_, global_batch_.size()) +
                    static_cast<int64_t>(options_.epochs - epoch_ - 1) * steps_per_epoch_;
  if (comm_.is_root()) {
    // An unwritable --out must fail here, before any step, naming the path and the cause (the caller
    // aborts every rank). Temp dirs of checkpoints a killed run did not finish are removed (one
    // training job per output directory).
    std::error_code ec;
    fs::create_directories(out_dir_, ec);
    if (ec || !fs::is_directory(out_dir_))
      throw std::runtime_error("cannot create the output directory " + out_dir_ + ": " +
                               (ec ? ec.message() : std::string("exists and is not a directory")));
    const std::string probe = (fs::path(out_dir_) / ".write-test").string();
    {
      std::ofstream f(probe);
      if (!f || !(f << "ok\n").flush())
        throw std::runtime_error("cannot write into the output directory " + out_dir_ + ": " +
                                 std::strerror(errno ? errno : EIO));
    }
    fs::remove(probe, ec);
    RemoveStaleCheckpointTemps(out_dir_);
    if (options_.tensorboard) tb_ = tensorboard::SummaryWriter::Create(out_dir_);
  }
  comm_.Barrier();
}

Trainer::~Trainer() = default;

void Trainer::LoadCheckpoint(const std::string& dir) {
  const std::string opt_path = (fs::path(dir) / "optimizer.pt").string();
  if (!fs::exists(opt_path)) throw std::runtime_error(opt_path + ": missing (not a training checkpoint)");
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(opt_path);
    optimizer_->load(archive);
  } catch (const c10::Error& e) {
    throw std::runtime_error(opt_path + ": cannot load the optimizer state: " + e.what_without_backtrace());
  }
  const std::string state_path = (fs::path(dir) / "trainer_state.json").string();
  const json s = ReadJson(state_path);
  try {
    epoch_ = s.at("epoch").get<int>();
    global_step_ = s.at("global_step").get<int64_t>();
    skipped_steps_ = s.at("skipped_steps").get<int64_t>();
    pipeline::GlobalBatch saved;
    saved.world = s.at("world").get<int>();
    saved.batch = s.at("batch").get<int>();
    saved.accumulate = s.value("accumulate", int64_t{1});  // keys added with issue 17
    // Before issue 17 the state was the step of the epoch at a fixed global batch.
    epoch_position_ = s.contains("epoch_position")
                          ? s.at("epoch_position").get<int64_t>()
                          : s.at("step_in_epoch").get<int64_t>() * saved.world * saved.batch;  // accumulate was 1
    lr_scale_ = s.value("lr_scale", 1.0);
    const int64_t windows = s.at("sampler").at("dataset_size").get<int64_t>();
    if (windows != train_->size())
      LOG(WARNING) << state_path << ": written for " << windows << " training windows, now " << train_->size()
                   << ": the data order will differ from an uninterrupted run";
    // The global batch: kept by accumulation (auto) or refused, unless a learning-rate rule is named.
    const int64_t per_pass = static_cast<int64_t>(comm_.world()) * options_.batch;
    if (options_.accumulate == 0)
      global_batch_.accumulate = saved.size() % per_pass == 0 ? std::max<int64_t>(1, saved.size() / per_pass) : 1;
    const auto describe = [](const pipeline::GlobalBatch& g) {
      return std::to_string(g.size()) + " (world " + std::to_string(g.world) + " x batch " + std::to_string(g.batch) +
             " x accumulate " + std::to_string(g.accumulate) + ")";
    };
    double factor = 1.0;
    if (global_batch_.size() != saved.size()) {
      if (options_.global_batch_change == GlobalBatchChange::kRefuse)
        throw std::runtime_error(
            state_path + ": the checkpoint's global batch is " + describe(saved) + " but this run's would be " +
            describe(global_batch_) + "; keep it with --accumulate or --batch, or change it with "
            "--global-batch-change linear|sqrt|keep (the learning-rate rule)");
      factor = GlobalBatchLrFactor(options_.global_batch_change, saved.size(), global_batch_.size());
      lr_scale_ *= factor;
    }
    if (saved.world != global_batch_.world || saved.batch != global_batch_.batch ||
        saved.accumulate != global_batch_.accumulate) {
      if (comm_.is_root()) {
        LOG(INFO) << "elastic resume: global batch " << describe(saved) << " -> " << describe(global_batch_)
                  << (factor != 1.0 ? ", learning rate x " + std::to_string(factor) + " (" +
                                          ToString(options_.global_batch_change) + ")"
                                    : std::string())
                  << "; continuing epoch " << epoch_ + 1 << " at window " << epoch_position_ << " of "
                  << train_->size();
        pending_events_.push_back({{"event", "elastic_resume"},
                                   {"step", global_step_},
                                   {"from", {{"world", saved.world}, {"batch", saved.batch},
                                             {"accumulate", saved.accumulate}, {"global_batch", saved.size()}}},
                                   {"to", {{"world", global_batch_.world}, {"batch", global_batch_.batch},
                                           {"accumulate", global_batch_.accumulate},
                                           {"global_batch", global_batch_.size()}}},
                                   {"rule", ToString(options_.global_batch_change)},
                                   {"lr_factor", factor},
                                   {"lr_scale", lr_scale_},
                                   {"epoch", epoch_},
                                   {"epoch_position", epoch_position_}});
      }
    }
    if (epoch_position_ >= train_->size()) {
      ++epoch_;
      epoch_position_ = 0;
    }
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(Unhex(s.at("rng").at("torch_cpu").get<std::string>(), state_path));
    if (s.contains("last_metrics")) last_metrics_ = s.at("last_metrics");
  } catch (const json::exception& e) {
    throw std::runtime_error(state_path + ": " + e.what());
  }
}

torch::Tensor Trainer::FlatState() const {
  std::vector<torch::Tensor> parts;
  for (const auto* m : {static_cast<const torch::nn::Module*>(depth_.get()),
                        static_cast<const torch::nn::Module*>(pose_.get())}) {
    for (const auto& p : m->named_parameters(true)) parts.push_back(p.value().detach().reshape({-1}).to(torch::kDouble));
    for (const auto& b : m->named_buffers(true)) parts.push_back(b.value().detach().reshape({-1}).to(torch::kDouble));
  }
  return torch::cat(parts);
}

TrainBatch Trainer::NextBatch(int64_t micro) {
  // The queue serves the micro-batches of one epoch in order; anything else (a new epoch, a resumed
  // position) starts a new one at the current position. Batches depend only on (seed, epoch, epoch
  // position, global batch, rank), so prefetching never changes what a step sees.
  if (!prefetch_ || prefetch_epoch_ != epoch_ || prefetch_next_position_ != epoch_position_ ||
      prefetch_next_micro_ != micro) {
    TORCH_CHECK(micro == 0, "NextBatch: micro-batch ", micro, " requested before micro-batch 0 of its step");
    prefetch_.reset();
    pipeline::DistributedSampler sampler = *sampler_;
    sampler.SetEpoch(epoch_);
    const int64_t first = epoch_position_;
    const pipeline::GlobalBatch g = global_batch_;
    const int rank = comm_.rank(), epoch = epoch_;
    const uint64_t seed = options_.seed;
    const pipeline::AugmentOptions augment = options_.augment;
    std::shared_ptr<const WindowSource> source = train_;
    const int64_t steps = pipeline::StepsLeftInEpoch(train_->size(), first, g.size());
    prefetch_ = std::make_unique<pipeline::PrefetchQueue<TrainBatch>>(
        [sampler, first, g, rank, source, epoch, seed, augment](int64_t k) {
          std::vector<TrainWindow> windows;
          for (int64_t index : sampler.MicroBatchIndices(first + (k / g.accumulate) * g.size(), g, rank, k % g.accumulate))
            windows.push_back(AugmentWindow(source->Get(index), augment, seed, epoch, index));
          return MakeBatch(windows);
        },
        steps * g.accumulate, /*capacity=*/2);
    prefetch_epoch_ = epoch_;
    prefetch_next_position_ = epoch_position_;
    prefetch_next_micro_ = 0;
  }
  auto next = prefetch_->Next();
  TORCH_CHECK(next.has_value(), "the prefetch queue ended before window ", epoch_position_, " of epoch ", epoch_);
  if (++prefetch_next_micro_ == global_batch_.accumulate) {
    prefetch_next_micro_ = 0;
    prefetch_next_position_ += global_batch_.size();
  }
  return std::move(*next);
}

Trainer::StepLog Trainer::Step() {
  const double t0 = Now();
  const int64_t accumulate = global_batch_.accumulate;
  LossOptions lo = options_.loss;
  lo.reprojection.multi_view = MultiViewNow();
  optimizer_->zero_grad();
  sync_->SaveBuffers();  // a skipped step must not keep BN statistics from its (non-finite) forward
  // Gradient accumulation as `accumulate` ranks would compute it: every micro-batch's forward starts
  // from the step's buffers (BN running statistics), which end as the mean of the micro-batches'
  // updates; the gradients are summed by backward and divided by `accumulate` below.
  std::vector<torch::Tensor> buffers, step_buffers, buffer_sum;  // buffer_sum: undefined for integer buffers
  if (accumulate > 1) {
    for (auto* m : {static_cast<torch::nn::Module*>(depth_.get()), static_cast<torch::nn::Module*>(pose_.get())})
      for (auto& b : m->buffers(true)) buffers.push_back(b);
    for (auto& b : buffers) step_buffers.push_back(b.clone());
    buffer_sum.resize(buffers.size());
  }
  const bool inject_nan = fault::InjectNanAt(global_step_ + 1, comm_.rank());  // test hook (fault_hooks.h)
  bool local_bad = false;
  std::vector<double> scalars(TermNames().size(), 0.0);
  std::set<std::string> present;
  for (int64_t micro = 0; micro < accumulate; ++micro) {
    const TrainBatch batch = NextBatch(micro);
    if (micro == 0 && tb_ && options_.tb_image_every > 0 && (global_step_ + 1) % options_.tb_image_every == 0)
      preview_frame_ = batch.images.select(0, 0).narrow(0, 0, 1).clone();
    if (micro > 0) {
      torch::NoGradGuard no_grad;
      for (size_t k = 0; k < buffers.size(); ++k) buffers[k].copy_(step_buffers[k]);
    }
    TrainBatch poisoned;
    const bool poison_here = inject_nan && micro == 0;
    if (poison_here && fault::NanWhere() == "input") {
      poisoned = batch;
      poisoned.images = batch.images.clone();
      poisoned.images.view({-1})[0] = std::numeric_limits<float>::quiet_NaN();
    }
    LossTerms terms = TrainingLoss(depth_, pose_, poisoned.images.defined() ? poisoned : batch, lo,
                                   model_config_.rotation);
    if (poison_here && !poisoned.images.defined())
      terms.total = terms.total * std::numeric_limits<float>::quiet_NaN();
    const bool bad = !std::isfinite(terms.total.item<double>());
    local_bad = local_bad || bad;
    if (!bad) terms.total.backward();
    for (size_t k = 0; k < TermNames().size(); ++k) {
      const auto it = terms.terms.find(TermNames()[k]);
      if (it == terms.terms.end()) continue;
      present.insert(TermNames()[k]);
      scalars[k] += it->second.item<double>() / static_cast<double>(accumulate);
    }
    if (accumulate > 1) {
      torch::NoGradGuard no_grad;
      for (size_t k = 0; k < buffers.size(); ++k) {
        if (!buffers[k].is_floating_point()) continue;
        if (micro == 0) buffer_sum[k] = buffers[k].clone();
        else buffer_sum[k].add_(buffers[k]);
      }
    }
  }
  if (accumulate > 1) {
    torch::NoGradGuard no_grad;
    for (size_t k = 0; k < buffers.size(); ++k)
      if (buffer_sum[k].defined()) buffers[k].copy_(buffer_sum[k].div_(static_cast<double>(accumulate)));
    for (auto& group : optimizer_->param_groups())
      for (auto& p : group.params())
        if (p.grad().defined()) p.grad().div_(static_cast<double>(accumulate));
  }
  fault::PausePoint("train-step:" + std::to_string(global_step_ + 1), comm_.rank());
  const bool ckpt_due = comm_.is_root() && options_.ckpt_minutes > 0 &&
                        Now() - last_ckpt_time_ >= 60.0 * options_.ckpt_minutes;
  fault::MarkPoint("pre-sync:" + std::to_string(global_step_ + 1), comm_.rank());
  const auto r = sync_->Synchronize(scalars, local_bad, StopRequested(), ckpt_due);
  fault::SignalPoint("after-sync:" + std::to_string(global_step_ + 1), comm_.rank());
  if (!r.skip) {
    current_lr_ = ScheduledLr(options_.lr * lr_scale_, options_.lr_schedule, options_.warmup_steps, options_.lr_min_factor,
                              global_step_, TotalSteps());
    for (auto& group : optimizer_->param_groups())
      static_cast<torch::optim::AdamOptions&>(group.options()).lr(current_lr_);
    optimizer_->step();
  } else {
    ++skipped_steps_;
    if (comm_.is_root())
      LOG(WARNING) << "step " << global_step_ + 1 << ": non-finite loss or gradient on " << r.non_finite_ranks
                   << " rank(s); skipped on every rank (" << skipped_steps_ << " skipped so far)";
  }
  StepLog log;
  log.epoch = epoch_;
  if (options_.log_windows && comm_.is_root()) {
    sampler_->SetEpoch(epoch_);
    log.windows = sampler_->GlobalStepIndices(epoch_position_, global_batch_);
  }
  ++global_step_;
  epoch_position_ += global_batch_.size();
  if (epoch_position_ >= train_->size()) {
    ++epoch_;
    epoch_position_ = 0;
  }
  log.step = global_step_;
  log.skipped = r.skip;
  for (size_t k = 0; k < TermNames().size(); ++k)
    if (present.count(TermNames()[k])) log.terms[TermNames()[k]] = r.scalars[k];
  log.step_seconds = Now() - t0;
  log.allreduce_seconds = r.allreduce_seconds;
  // Every rank stops after this step exactly when one rank had the signal before the allreduce. A
  // signal that arrives after it is carried by the next step's: Run() must never act on the local
  // flag, or the rank that saw it would enter the checkpoint's collectives while the others enter
  // the next step's allreduce (a deadlock, seen as a lost checkpoint under SIGTERM to mpirun).
  stop_agreed_ = r.stop;
  ckpt_agreed_ = r.checkpoint;  // rank 0's clock decides, every rank acts on the same step
  return log;
}

void Trainer::Log(const StepLog& log, double frames_per_s) {
  if (!comm_.is_root()) return;
  json line = {{"step", log.step},
               {"epoch", log.epoch},
               {"lr", current_lr_},
               {"skipped", log.skipped},
               {"skipped_steps", skipped_steps_},
               {"step_time", log.step_seconds},
               {"allreduce_time", log.allreduce_seconds},
               {"frames_per_s", frames_per_s},
               {"world", comm_.world()},
               {"global_batch", global_batch_.size()},
               {"multi_view", log.epoch >= options_.consecutive_epochs},
               {"precision", model::ToString(options_.precision)},
               {"bf16_isa", model::ToString(model::DetectBf16Isa())}};
  if (global_batch_.accumulate > 1) line["accumulate"] = global_batch_.accumulate;
  for (const auto& [k, v] : log.terms) line["loss"][k] = v;
  if (!log.windows.empty()) line["windows"] = log.windows;
  last_metrics_ = line;
  files::AppendLine((fs::path(out_dir_) / "metrics.jsonl").string(), line.dump());
  LogTensorBoard(log.step, line);
  if (options_.quiet || options_.log_every == 0 || log.step % options_.log_every != 0) return;
  const int64_t total_steps = TotalSteps();
  const double elapsed = Now() - run_start_;
  const int64_t done = log.step - run_start_step_;
  const double eta = done > 0 ? elapsed / done * (total_steps - log.step) : NAN;
  std::ostringstream s;
  s << "epoch " << log.epoch + 1 << "/" << options_.epochs << " step " << log.step << "/" << total_steps;
  s << FormatTerms(log.terms);
  char buf[160];
  std::snprintf(buf, sizeof(buf), " | %.2f frames/s | step %.3fs (allreduce %.1f%%) | ETA %s%s", frames_per_s,
                log.step_seconds, 100.0 * log.allreduce_seconds / std::max(1e-12, log.step_seconds),
                FormatDuration(eta).c_str(), log.skipped ? " | SKIPPED (non-finite)" : "");
  s << buf;
  console::PrintProgressLine(s.str());  // never blocks the step (common/progress_line.h)
}

void Trainer::LogEvent(const json& event) const {
  files::AppendLine((fs::path(out_dir_) / "metrics.jsonl").string(), event.dump());
}

void Trainer::LogTensorBoard(int64_t step, const json& line) {
  if (!tb_) return;
  // Derived from the metrics.jsonl line itself, so that both always hold the same numbers.
  std::vector<std::pair<std::string, double>> scalars;
  for (const char* group : {"loss", "val"})
    if (line.contains(group))
      for (const auto& [k, v] : line.at(group).items())
        if (v.is_number()) scalars.emplace_back(std::string(group) + "/" + k, v.get<double>());
  for (const char* key : {"lr", "step_time", "allreduce_time", "frames_per_s", "epoch", "skipped_steps"})
    if (line.contains(key) && line.at(key).is_number())
      scalars.emplace_back(std::string("train/") + key, line.at(key).get<double>());
  if (line.contains("step_time") && line.contains("allreduce_time"))
    scalars.emplace_back("train/allreduce_share", line.at("allreduce_time").get<double>() /
                                                      std::max(1e-12, line.at("step_time").get<double>()));
  tb_->AddScalars(step, scalars);
  if (!tb_error_logged_) {
    const std::string error = tb_->error();
    if (!error.empty()) {
      tb_error_logged_ = true;  // the writer warned on stderr; this keeps it with the run's record
      LogEvent({{"event", "tensorboard_error"}, {"step", step}, {"error", error}});
    }
  }
}

void Trainer::LogDepthPreview() {
  if (!tb_ || !preview_frame_.defined()) return;
#ifdef RDVO_HAVE_EVAL
  torch::NoGradGuard no_grad;
  const bool was_training = depth_->is_training();
  depth_->eval();  // running statistics only: changes no state of the run
  const torch::Tensor inv = depth_->forward(preview_frame_).first[0][0].to(torch::kFloat).contiguous();
  if (was_training) depth_->train();
  const cv::Mat m(static_cast<int>(inv.size(0)), static_cast<int>(inv.size(1)), CV_32F, inv.data_ptr<float>());
  tb_->AddImage(global_step_, "depth/preview", eval::InverseDepthPreview(m));
#endif
  preview_frame_ = torch::Tensor();
}

std::string Trainer::SaveCheckpoint(CheckpointOrder order) {
  const double t0 = Now();
  comm_.AverageBuffers(*depth_);  // identical already (synchronised every step); makes it explicit
  comm_.AverageBuffers(*pose_);
  std::string final_dir = (fs::path(out_dir_) / CheckpointName(global_step_)).string();
  if (comm_.is_root()) {
    final_dir = CommitCheckpoint(out_dir_, global_step_, order, [&](const std::string& dir, files::Durability d) {
      const fs::path tmp(dir);
      model::SaveModel(dir, model_config_, depth_, pose_, d);
      {
        // Not archive.save_to(path): a full disk would terminate the process (see checkpoint.h).
        torch::serialize::OutputArchive archive;
        optimizer_->save(archive);
        model::SaveArchiveChecked(archive, (tmp / "optimizer.pt").string(), d);
      }
      json config = ReadJson((tmp / "config.json").string());
      config["train"] = options_.ToJson();
      if (const auto data = train_->Describe(); !data.empty()) config["data"] = data;  // e.g. window sampling
      model::WriteJsonAtomic((tmp / "config.json").string(), config, d);
      fault::PausePoint("ckpt-write");  // test hook: killed here, nothing under the final name yet
      json state;
      state["epoch"] = epoch_;
      // The epoch's position (windows consumed) is the state; step_in_epoch for readers of older files.
      state["epoch_position"] = epoch_position_;
      state["step_in_epoch"] = epoch_position_ / global_batch_.size();
      state["global_step"] = global_step_;
      state["skipped_steps"] = skipped_steps_;
      state["world"] = comm_.world();
      state["batch"] = options_.batch;
      state["accumulate"] = global_batch_.accumulate;
      state["global_batch"] = global_batch_.size();
      state["lr_scale"] = lr_scale_;
      state["sampler"] = {{"dataset_size", train_->size()},
                          {"epoch", epoch_},
                          {"position", epoch_position_},
                          {"world", comm_.world()},
                          {"steps_per_epoch", steps_per_epoch_},
                          {"seed", options_.seed},
                          {"shuffle", options_.shuffle}};
      {
        auto gen = at::detail::getDefaultCPUGenerator();
        std::lock_guard<std::mutex> lock(gen.mutex());
        state["rng"] = {{"torch_cpu", Hex(gen.get_state())}};
      }
      state["last_metrics"] = last_metrics_;
      state["config"] = {{"model", model_config_.ToJson()}, {"train", options_.ToJson()}};
      // Written last: what marks a complete checkpoint (ResolveCheckpoint).
      model::WriteJsonAtomic((tmp / "trainer_state.json").string(), state, d);
    });
    if (options_.keep_checkpoints > 0) PruneCheckpoints(out_dir_, options_.keep_checkpoints);
  }
  comm_.Barrier();
  last_ckpt_time_ = Now();
  last_ckpt_seconds_ = last_ckpt_time_ - t0;
  return final_dir;
}

int64_t Trainer::TotalSteps() const {
  return options_.max_steps > 0 ? std::min<int64_t>(options_.max_steps, total_steps_) : total_steps_;
}

Trainer::Summary Trainer::Run() {
  Summary summary;
  const int64_t total_steps = TotalSteps();
  run_start_ = Now();
  last_ckpt_time_ = run_start_;
  if (comm_.is_root() && !options_.quiet) {
    std::ostringstream s;
    s << "rdvo train: checkpoints go to " << out_dir_ << "/ckpt-<step> (`latest` names the newest";
    if (options_.keep_checkpoints > 0) s << "; the newest " << options_.keep_checkpoints << " are kept";
    s << "), written";
    if (options_.ckpt_minutes > 0) s << " every " << options_.ckpt_minutes << " min,";
    if (options_.ckpt_every > 0) s << " every " << options_.ckpt_every << (options_.ckpt_every == 1 ? " step," : " steps,");
    s << " at the end and when stopped. Stop cleanly with Ctrl-C or kill -TERM (mpirun or the ranks): "
         "the ranks finish the step and checkpoint; continue with --resume "
      << out_dir_;
    console::PrintProgressLine(s.str());
  }
  run_start_step_ = global_step_;
  if (comm_.is_root())
    for (const auto& event : pending_events_) LogEvent(event);  // e.g. elastic_resume (LoadCheckpoint)
  pending_events_.clear();
  // TensorBoard drops what older event files hold from this step on (steps a resumed run redoes).
  if (tb_) tb_->AddSessionStart(global_step_ + 1);
  const int64_t frames_per_step = global_batch_.size() * window_frames_;
  bool saved_now = false;
  while (global_step_ < total_steps && epoch_ < options_.epochs) {
    const StepLog log = Step();
    saved_now = false;
    summary.history.push_back(log);
    Log(log, frames_per_step / std::max(1e-9, log.step_seconds));
    LogDepthPreview();
    if (options_.val_every > 0 && val_ && global_step_ % options_.val_every == 0) {
      if (comm_.is_root()) {
        const auto m = Evaluate(depth_, pose_, *val_, options_.loss, model_config_.rotation);
        json line = {{"step", global_step_}, {"val", m}};
        files::AppendLine((fs::path(out_dir_) / "metrics.jsonl").string(), line.dump());
        LogTensorBoard(global_step_, line);
        if (!options_.quiet) {
          std::ostringstream v;
          console::PrintProgressLine("validation at step " + std::to_string(global_step_) + ":" + FormatTerms(m));
        }
        last_metrics_["val"] = m;
      }
      comm_.Barrier();
    }
    if (stop_agreed_) {
      // The grace period before SIGKILL may be short (see checkpoint_dir.h): complete and named by
      // `latest` first, flushed to disk after.
      summary.stopped_by_signal = true;
      fault::PausePoint("stop-ckpt", comm_.rank());  // test hook: a stop checkpoint that never ends
      summary.last_checkpoint = SaveCheckpoint(CheckpointOrder::kVisibleFirst);
      saved_now = true;
      if (comm_.is_root()) {
        const double seconds = last_ckpt_seconds_;
        // The record of where and why the run stopped. Not only stdout: mpirun stops forwarding the
        // ranks' output once it is itself terminating, so a line printed now may never arrive.
        const int sig = g_stop_signal;
        const std::string name = sig == 0        ? "another rank's"
                                 : sig == SIGTERM ? "SIGTERM"
                                 : sig == SIGUSR1 ? "SIGUSR1"
                                 : sig == SIGINT  ? "SIGINT"
                                                  : "signal " + std::to_string(sig);
        LogEvent({{"event", "stopped"},
                  {"signal", name},
                  {"step", global_step_},
                  {"checkpoint", summary.last_checkpoint},
                  {"checkpoint_seconds", seconds}});
        LOG(INFO) << "stop signal: checkpoint written to " << summary.last_checkpoint << " at step " << global_step_
                  << " (" << seconds << " s)";
      }
      break;
    }
    const bool by_steps = options_.ckpt_every > 0 && global_step_ % options_.ckpt_every == 0;
    if (ckpt_agreed_ || by_steps) {
      summary.last_checkpoint = SaveCheckpoint();
      saved_now = true;
      // The cost of periodic checkpoints, for choosing --ckpt-minutes (BENCHMARKS.md).
      if (comm_.is_root())
        LogEvent({{"event", "checkpoint"},
                  {"reason", by_steps ? "ckpt_every" : "ckpt_minutes"},
                  {"step", global_step_},
                  {"checkpoint", summary.last_checkpoint},
                  {"checkpoint_seconds", last_ckpt_seconds_}});
    }
  }
  double final_seconds = 0;  // 0: the last periodic checkpoint was at the last step
  if (!saved_now) {
    summary.last_checkpoint = SaveCheckpoint();
    final_seconds = last_ckpt_seconds_;
  }
  if (comm_.is_root() && !summary.stopped_by_signal)
    LogEvent({{"event", "finished"},
              {"step", global_step_},
              {"checkpoint", summary.last_checkpoint},
              {"checkpoint_seconds", final_seconds}});
  if (tb_) tb_->Flush();  // every event on disk when Run() returns
  summary.steps = global_step_;
  summary.skipped_steps = skipped_steps_;
  return summary;
}

}  // namespace rdvo::train
