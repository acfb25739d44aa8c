// rdvo train: Train DepthNet + PoseNet (run under mpirun for data parallelism).
//
// Shared flag names (--out, --config, --mode, --seed) are also used by other subcommands; they are
// DECLAREd here and must be DEFINEd exactly once in the binary (see apps/common_flags.cc).
#include <gflags/gflags.h>
#include <glog/logging.h>

#include <cstdio>
#include <exception>
#include <memory>

#include "apps/command.h"
#include "model/config.h"
#include "model/precision.h"
#include "model/runtime.h"
#include "train/comm.h"
#include "train/shard_source.h"
#include "train/trainer.h"

DECLARE_string(out);
DECLARE_string(config);
DECLARE_string(mode);
DECLARE_uint64(seed);

DEFINE_string(data, "", "train: training shards (manifest.json or its folder)");
DEFINE_string(val_data, "", "train: held-out shards for depth metrics every --val-every steps");
DEFINE_string(resume, "", "train: continue exactly from a checkpoint dir (or an --out dir with `latest`)");
DEFINE_string(preset, "paper",
              "train: loss/optimiser preset (paper | official | rdvo); rdvo also changes the model config "
              "(pose refinement, translation scale 1, initial depth 10 m)");
DEFINE_string(depth_loss, "", "train: supervised depth error inverse-l1 | log-l1 (\"\" = preset: paper/official "
              "inverse-l1, rdvo log-l1)");
DEFINE_string(supervised_photometric, "",
              "train: in supervised mode also train the photometric terms: true | false (\"\" = preset: "
              "paper/official true, rdvo false)");
DEFINE_string(smoothness_normalize, "",
              "train: smoothness of mean-normalised inverse depth (monodepth2): true | false (\"\" = preset: "
              "paper/official false, rdvo true)");
DEFINE_string(depth_scale_normalize, "",
              "train: unsupervised losses and pose refinement on inverse depth rescaled to a mean of 0.1 per "
              "window: true | false (\"\" = preset: paper/official false, rdvo true)");
DEFINE_double(w_pose_distill, -1, "train: pose net towards the refined poses (-1 = preset: rdvo 1)");
DEFINE_string(lr_schedule, "", "train: constant | cosine (\"\" = preset: paper/official constant, rdvo cosine)");
DEFINE_int64(warmup_steps, -1, "train: linear learning-rate warm-up steps of the cosine schedule (-1 = preset: 50)");
DEFINE_double(lr_min_factor, -1, "train: cosine schedule's final lr / lr (-1 = 0.05)");
DEFINE_int32(pose_refine_iters, -1,
             "train: model config: direct-alignment iterations per pyramid level after the pose net (0 = off; "
             "-1 = preset: rdvo 8, else 0)");
DEFINE_double(depth_init, -1, "train: model config: initial depth in metres (0 = default init; -1 = preset: rdvo 10)");
DEFINE_double(pose_translation_scale, -1, "train: model config: translation output scale (-1 = preset: rdvo 1, else 0.01)");
DEFINE_string(norm, "", "train: override the model config's normalisation (batch | group | none)");
// Model-config overrides of issue 14 (ModelConfig fields; recorded in every checkpoint's config.json).
DEFINE_string(depth_head, "", "train: model config: depth head rdvo (deconv -> 3x3 output) | official (deconv -> "
              "3x3 conv + norm -> 1x1 output, the released code) (\"\" = config preset: official for official)");
DEFINE_string(bn_scale, "", "train: model config: BatchNorm with a learnable gamma: true | false (\"\" = config "
              "preset: official false, the released slim batch_norm)");
DEFINE_double(bn_momentum, -1, "train: model config: BatchNorm running-stat momentum, torch convention = 1 - TF "
              "decay (-1 = config preset: 0.01)");
DEFINE_double(bn_eps, -1, "train: model config: BatchNorm / GroupNorm epsilon, ModelConfig.norm_eps (-1 = config "
              "preset: 1e-3)");
DEFINE_string(bn_separate_passes, "", "train: model config: forward and reversed windows as separate BatchNorm "
              "batches: true | false (\"\" = config preset: official true)");
DEFINE_string(init, "", "train: model config: initialisation default (LibTorch) | official (truncated-normal "
              "ConvLSTMs, Glorot convs) (\"\" = config preset: official for official)");
DEFINE_string(tf_same_padding, "", "train: model config: TF \"SAME\" padding of stride-2 convs/deconvs: true | "
              "false (\"\" = config preset: official true)");

namespace {
// A true | false string flag (empty = the preset's value; checked by the caller).
bool ParseBoolFlag(const std::string& value, const char* flag) {
  if (value != "true" && value != "false") throw std::invalid_argument(std::string(flag) + " must be true or false");
  return value == "true";
}
// Applies the flags above to cfg (before the nets are built; --resume then checks them against the checkpoint).
void ApplyModelFidelityFlags(rdvo::model::ModelConfig* cfg) {
  if (!FLAGS_depth_head.empty()) cfg->depth_head = FLAGS_depth_head;
  if (!FLAGS_bn_scale.empty()) cfg->bn_scale = ParseBoolFlag(FLAGS_bn_scale, "--bn-scale");
  if (FLAGS_bn_momentum >= 0) cfg->bn_momentum = FLAGS_bn_momentum;
  if (FLAGS_bn_eps >= 0) cfg->norm_eps = FLAGS_bn_eps;
  if (!FLAGS_bn_separate_passes.empty())
    cfg->bn_separate_passes = ParseBoolFlag(FLAGS_bn_separate_passes, "--bn-separate-passes");
  if (!FLAGS_init.empty()) cfg->init = FLAGS_init;
  if (!FLAGS_tf_same_padding.empty()) cfg->tf_same_padding = ParseBoolFlag(FLAGS_tf_same_padding, "--tf-same-padding");
}
}  // namespace

DEFINE_int32(epochs, 0, "train: total epochs (0 = preset: 30)");
DEFINE_int32(consecutive_epochs, -1, "train: curriculum: consecutive-view epochs before multi-view (-1 = preset: 20)");
DEFINE_int64(max_steps, 0, "train: stop after this many global steps (0 = run all epochs)");
DEFINE_int32(batch, 0, "train: windows per rank per micro-batch (0 = preset: paper 1, official 3)");
DEFINE_int32(accumulate, 0, "train: micro-batches per step per rank (gradient accumulation); global batch = ranks x "
             "batch x accumulate. 0 = auto: 1, or on --resume what keeps the checkpoint's global batch");
DEFINE_string(global_batch_change, "refuse",
              "train: on --resume, when the global batch would differ from the checkpoint's: refuse | linear "
              "(lr x G'/G) | sqrt (lr x sqrt(G'/G)) | keep (same lr)");
DEFINE_bool(log_windows, false, "train: log the dataset indices of every global step in metrics.jsonl (\"windows\")");
DEFINE_double(lr, 0, "train: Adam learning rate (0 = preset: paper 2e-4, official 1e-4)");
DEFINE_double(beta1, -1, "train: Adam beta1 (-1 = 0.9)");
DEFINE_double(beta2, -1, "train: Adam beta2 (-1 = 0.999)");
DEFINE_int64(ckpt_every, 0, "train: also checkpoint every N steps (0 = off)");
DEFINE_double(ckpt_minutes, 10, "train: checkpoint every M minutes of wall time (0 = off); besides these, a "
              "checkpoint is written at the end and on SIGTERM/SIGUSR1/SIGINT");
DEFINE_int32(keep_checkpoints, 3, "train: keep the newest N checkpoints in --out (0 = keep all)");
DEFINE_int64(log_every, 1, "train: progress line every N steps (rank 0)");
DEFINE_bool(tensorboard, true, "train: TensorBoard event files next to metrics.jsonl (rank 0): every scalar of "
            "metrics.jsonl and the --tb-image-every depth previews (--notensorboard: off)");
DEFINE_int64(tb_image_every, 100, "train: TensorBoard depth preview (first frame of rank 0's first window) every N "
             "steps (0 = none)");
DEFINE_int64(val_every, 0, "train: with --val-data, depth metrics every N steps (0 = never)");
DEFINE_bool(shuffle, true, "train: shuffle the windows every epoch (seeded)");
DEFINE_string(photometric, "",
              "train: photometric error l1 | ssim (per pixel) | ssim-image (the released code: one DSSIM per image) "
              "(\"\" = preset: paper l1, official ssim-image, rdvo ssim)");
DEFINE_string(ssim_window, "", "train: SSIM window of --photometric ssim: box3 | gaussian11 (\"\" = box3)");
DEFINE_string(loss_reduction, "",
              "train: how terms are summed over frames, pairs, passes and the batch: rdvo | paper | official "
              "(\"\" = the preset's; docs/fidelity.md)");
DEFINE_string(soft_mask, "",
              "train: soft bilinear visibility mask (gives the mask regulariser a gradient): true | false "
              "(\"\" = preset: official true)");
DEFINE_string(occlusion_mask, "",
              "train: mask pixels whose fw and bw flows disagree (max(3 px, 5 %)): true | false "
              "(\"\" = preset: official true)");
DEFINE_double(ssim_alpha, -1, "train: SSIM share alpha of the ssim photometric error (-1 = 0.85)");
DEFINE_string(reprojection_reduction, "",
              "train: per-pair photometric reduction image (mean over the image, the paper) | valid (mean over the "
              "valid pixels) (\"\" = image; --loss-reduction official has the released code's own)");
DEFINE_string(view_weights, "", "train: multi-view decay paper (1/(2^d-1)) | official (1/(10*2^(d-1))) (\"\" = preset)");
DEFINE_double(self_weight, -1, "train: weight of the self-warp term (-1 = preset: paper 0, official 0.1)");
DEFINE_double(w_reprojection, -1, "train: reprojection weight (-1 = preset: 1)");
DEFINE_double(w_mask, -1, "train: mask regularisation weight (-1 = preset: 0.05)");
DEFINE_double(w_fb, -1, "train: forward-backward flow consistency weight (-1 = preset: 0.05)");
DEFINE_double(w_smooth, -1, "train: edge-aware smoothness weight, unsupervised (-1 = preset: 1)");
DEFINE_double(w_depth, -1, "train: supervised inverse-depth L1 weight (-1 = preset: paper 1, official 10)");
DEFINE_double(collective_timeout, 1800,
              "train: end the job when one MPI collective blocks longer than this many seconds (a hung peer "
              "rank; a dead one is noticed by mpirun at once); 0 = wait forever");
DEFINE_double(w_grad_sim, -1, "train: supervised gradient-similarity weight (-1 = preset: paper 1, official 20)");
// Augmentation (pipeline/augment.h; one draw per window, the same for all its frames, depth and K).
// The switches' defaults are the preset's (official: scale-crop on; paper, rdvo: all off);
// --noaugment-scale-crop turns the preset's off.
DEFINE_bool(augment_colour, false, "train: colour jitter (brightness, contrast, saturation, hue) of every window "
            "(default = preset: off)");
DEFINE_bool(augment_flip, false, "train: horizontal flip of half the windows, K's cx mirrored (default = preset: off)");
DEFINE_bool(augment_scale_crop, false, "train: enlarge by s in [--augment-scale-min, --augment-scale-max) and crop "
            "back to the input size at a random offset, K updated (default = preset: official on, else off)");
DEFINE_double(augment_brightness, -1, "train: colour jitter brightness factor in [1-b, 1+b] (-1 = 0.2)");
DEFINE_double(augment_contrast, -1, "train: colour jitter contrast factor in [1-c, 1+c] (-1 = 0.2)");
DEFINE_double(augment_saturation, -1, "train: colour jitter saturation factor in [1-s, 1+s] (-1 = 0.2)");
DEFINE_double(augment_hue, -1, "train: colour jitter hue rotation in [-h, h] turns (-1 = 0.02)");
DEFINE_double(augment_scale_min, -1, "train: scale-crop smallest scale, >= 1 (-1 = 1)");
DEFINE_double(augment_scale_max, -1, "train: scale-crop scales drawn below this (-1 = 1.25, the released code's)");

namespace {

int Run(int argc, char** argv) {
  rdvo::train::MpiSession session(&argc, &argv);
  rdvo::train::Communicator comm;
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    if (FLAGS_data.empty()) throw std::invalid_argument("--data DIR (shards) is required");
    if (FLAGS_out.empty()) throw std::invalid_argument("--out DIR is required");
    if (!(FLAGS_collective_timeout >= 0))
      throw std::invalid_argument("--collective-timeout must be >= 0 (seconds, 0 = off)");
    if (comm.world() > 1) rdvo::train::SetCollectiveTimeout(FLAGS_collective_timeout);
    const int threads = rdvo::cli::ApplyThreads();
    using rdvo::train::TrainOptions;
    TrainOptions o = TrainOptions::Preset(FLAGS_preset);
    if (!FLAGS_mode.empty()) o.mode = rdvo::train::ParseTrainMode(FLAGS_mode);  // else the preset's mode
    if (FLAGS_epochs > 0) o.epochs = FLAGS_epochs;
    if (FLAGS_consecutive_epochs >= 0) o.consecutive_epochs = FLAGS_consecutive_epochs;
    o.max_steps = FLAGS_max_steps;
    if (FLAGS_batch > 0) o.batch = FLAGS_batch;
    if (FLAGS_accumulate < 0) throw std::invalid_argument("--accumulate must be >= 0 (0 = auto)");
    o.accumulate = FLAGS_accumulate;
    o.global_batch_change = rdvo::train::ParseGlobalBatchChange(FLAGS_global_batch_change);
    o.log_windows = FLAGS_log_windows;
    if (FLAGS_lr > 0) o.lr = FLAGS_lr;
    if (FLAGS_beta1 >= 0) o.beta1 = FLAGS_beta1;
    if (FLAGS_beta2 >= 0) o.beta2 = FLAGS_beta2;
    o.ckpt_every = FLAGS_ckpt_every;
    o.ckpt_minutes = FLAGS_ckpt_minutes;
    o.keep_checkpoints = FLAGS_keep_checkpoints;
    o.log_every = FLAGS_log_every;
    o.val_every = FLAGS_val_every;
    o.tensorboard = FLAGS_tensorboard;
    if (FLAGS_tb_image_every < 0) throw std::invalid_argument("--tb-image-every must be >= 0 (0 = no images)");
    o.tb_image_every = FLAGS_tb_image_every;
    o.seed = FLAGS_seed;
    o.shuffle = FLAGS_shuffle;
    // Every rank checks its own CPU (ranks may sit on different machines); rank 0 reports.
    o.precision = rdvo::cli::PrecisionFromFlag("rdvo train", comm.is_root());
    auto& r = o.loss.reprojection;
    auto& w = o.loss.weights;
    if (!FLAGS_photometric.empty()) r.photometric = rdvo::train::ParsePhotometricKind(FLAGS_photometric);
    if (FLAGS_ssim_alpha >= 0) r.ssim_alpha = FLAGS_ssim_alpha;
    if (!FLAGS_reprojection_reduction.empty())
      r.reduction = rdvo::train::ParseReprojectionReduction(FLAGS_reprojection_reduction);
    if (!FLAGS_view_weights.empty()) r.view_weights = rdvo::geometry::ParseViewWeightScheme(FLAGS_view_weights);
    if (FLAGS_self_weight >= 0) r.self_weight = FLAGS_self_weight;
    if (!FLAGS_ssim_window.empty()) r.ssim_window = rdvo::geometry::ParseSsimWindow(FLAGS_ssim_window);
    if (!FLAGS_loss_reduction.empty()) o.loss.reduction = rdvo::train::ParseLossReduction(FLAGS_loss_reduction);
    if (!FLAGS_soft_mask.empty()) r.soft_mask = ParseBoolFlag(FLAGS_soft_mask, "--soft-mask");
    if (!FLAGS_occlusion_mask.empty()) r.occlusion_mask = ParseBoolFlag(FLAGS_occlusion_mask, "--occlusion-mask");
    if (FLAGS_w_reprojection >= 0) w.reprojection = FLAGS_w_reprojection;
    if (FLAGS_w_mask >= 0) w.mask_reg = FLAGS_w_mask;
    if (FLAGS_w_fb >= 0) w.fb_consistency = FLAGS_w_fb;
    if (FLAGS_w_smooth >= 0) w.smoothness = FLAGS_w_smooth;
    if (FLAGS_w_depth >= 0) w.depth_l1 = FLAGS_w_depth;
    if (FLAGS_w_grad_sim >= 0) w.grad_similarity = FLAGS_w_grad_sim;
    if (FLAGS_w_pose_distill >= 0) w.pose_distill = FLAGS_w_pose_distill;
    if (!FLAGS_supervised_photometric.empty())
      o.loss.supervised_photometric = ParseBoolFlag(FLAGS_supervised_photometric, "--supervised-photometric");
    if (!FLAGS_smoothness_normalize.empty())
      o.loss.smoothness_normalize = ParseBoolFlag(FLAGS_smoothness_normalize, "--smoothness-normalize");
    if (!FLAGS_depth_scale_normalize.empty())
      o.loss.depth_scale_normalize = ParseBoolFlag(FLAGS_depth_scale_normalize, "--depth-scale-normalize");
    if (!FLAGS_depth_loss.empty()) o.loss.depth_loss = rdvo::train::ParseDepthLossKind(FLAGS_depth_loss);
    if (!FLAGS_lr_schedule.empty()) o.lr_schedule = rdvo::train::ParseLrSchedule(FLAGS_lr_schedule);
    if (FLAGS_warmup_steps >= 0) o.warmup_steps = FLAGS_warmup_steps;
    if (FLAGS_lr_min_factor >= 0) o.lr_min_factor = FLAGS_lr_min_factor;
    {
      auto given = [](const char* name) { return !gflags::GetCommandLineFlagInfoOrDie(name).is_default; };
      auto& a = o.augment;
      if (given("augment_colour")) a.color_jitter = FLAGS_augment_colour;
      if (given("augment_flip")) a.flip_probability = FLAGS_augment_flip ? 0.5 : 0.0;
      if (given("augment_scale_crop")) a.scale_crop = FLAGS_augment_scale_crop;
      if (FLAGS_augment_brightness >= 0) a.brightness = FLAGS_augment_brightness;
      if (FLAGS_augment_contrast >= 0) a.contrast = FLAGS_augment_contrast;
      if (FLAGS_augment_saturation >= 0) a.saturation = FLAGS_augment_saturation;
      if (FLAGS_augment_hue >= 0) a.hue = FLAGS_augment_hue;
      if (FLAGS_augment_scale_min >= 0) a.scale_min = FLAGS_augment_scale_min;
      if (FLAGS_augment_scale_max >= 0) a.scale_max = FLAGS_augment_scale_max;
    }
    o.loss.supervised = o.mode == rdvo::train::TrainMode::kSupervised;
    o.Check();

    // Each preset trains its own model config unless --config says otherwise (paper -> paper,
    // official -> official, rdvo -> tiny).
    auto cfg = rdvo::model::ModelConfig::Preset(FLAGS_config.empty() ? TrainOptions::PresetModelConfig(FLAGS_preset)
                                                                     : FLAGS_config);
    TrainOptions::ApplyPresetToModel(FLAGS_preset, &cfg);
    if (!FLAGS_norm.empty()) cfg.norm = rdvo::model::ParseNormType(FLAGS_norm);
    if (FLAGS_pose_refine_iters >= 0) cfg.pose_refine_iterations = FLAGS_pose_refine_iters;
    if (FLAGS_depth_init >= 0) cfg.depth_init = FLAGS_depth_init;
    if (FLAGS_pose_translation_scale > 0) cfg.pose_translation_scale = FLAGS_pose_translation_scale;
    ApplyModelFidelityFlags(&cfg);
    cfg.Check();
    auto train = rdvo::train::OpenShardSource(FLAGS_data, cfg.height, cfg.width);
    std::shared_ptr<const rdvo::train::WindowSource> val;
    if (!FLAGS_val_data.empty()) val = rdvo::train::OpenShardSource(FLAGS_val_data, cfg.height, cfg.width);
    rdvo::train::InstallStopSignalHandlers();
    if (comm.is_root())
      std::printf("rdvo train: %d rank(s) x %d thread(s), config %s (%dx%d), preset %s, mode %s, %ld windows\n",
                  comm.world(), threads, cfg.name.c_str(), cfg.height, cfg.width, o.preset.c_str(),
                  rdvo::train::ToString(o.mode).c_str(), static_cast<long>(train->size()));
    if (comm.is_root() && FLAGS_preset == "official") {
      // Overridable, but say where the run leaves the released code (docs/fidelity.md).
      if (cfg.name != "official")
        std::printf("rdvo train: note: --preset official with --config %s (the released nets are --config official)\n",
                    cfg.name.c_str());
      if (o.mode != rdvo::train::TrainMode::kSupervised)
        std::printf("rdvo train: note: the released code trains supervised only; unsupervised `official` adds rdvo's "
                    "edge-aware smoothness\n");
    }
    if (comm.is_root())
      std::printf("rdvo train: precision %s (CPU bf16: %s; ATen CPU capability %s)\n",
                  rdvo::model::ToString(o.precision).c_str(), rdvo::model::ToString(rdvo::model::DetectBf16Isa()).c_str(),
                  rdvo::model::CpuCapabilityReport().c_str());
    rdvo::train::Trainer trainer(o, cfg, train, val, comm, FLAGS_out, FLAGS_resume);
    const auto s = trainer.Run();
    if (comm.is_root())
      std::printf("rdvo train: %s at step %ld (%ld skipped); checkpoint %s\n",
                  s.stopped_by_signal ? "stopped by signal" : "done", static_cast<long>(s.steps),
                  static_cast<long>(s.skipped_steps), s.last_checkpoint.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo train (rank %d): %s\n", comm.rank(), e.what());
    std::fflush(stderr);
    // The other ranks may not have seen this error (e.g. only rank 0 writes): end all of them, or they
    // would wait forever in their next collective and this rank in MPI_Finalize. Exit status 1.
    comm.Abort(1);
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("train", "Train DepthNet + PoseNet (run under mpirun for data parallelism)",
                      "mpirun -np R rdvo train --data DIR --out DIR [--config tiny] [--preset paper|official] "
                      "[--mode supervised|unsupervised] [--resume CKPT]",
                      Run);
