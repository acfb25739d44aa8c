// Flags used by more than one subcommand. gflags names are global, so each is defined exactly once,
// here, together with the subcommands that use it (`rdvo CMD --help` lists a shared flag only for its
// users). Subcommands read them with DECLARE_*. Where users want different defaults, the default here
// is the "unset" value (0 or "") and each subcommand documents and applies its own.
#include <gflags/gflags.h>

#include "apps/command.h"

#define RDVO_SHARED(name, users) \
  static const bool RDVO_CONCAT(rdvo_shared_flag_, name) = ::rdvo::cli::RegisterSharedFlag(#name, users)

DEFINE_string(out, "",
              "Output path (preprocess: shards + manifest.json; synth: KITTI odometry layout; train: run dir; "
              "infer: predictions; export: the .pt file, or the folder for --format onnx|torchscript; inspect: "
              "--dump-window folder; demo: default demo_out)");
RDVO_SHARED(out, "preprocess,synth,train,infer,export,inspect,demo,bench,plot");
DEFINE_string(python_bin, "/usr/bin/python3",
              "Python interpreter with torch (bench model/train/gemm: the Python references; export --format onnx: "
              "torch's ONNX exporter, with python3-onnx)");
RDVO_SHARED(python_bin, "bench,export");
DEFINE_string(checkpoint, "", "Model checkpoint directory (model.pt + config.json)");
DEFINE_double(camera_height, 0,
              "Metres from the camera to the road (KITTI: 1.65): metric scale from the ground plane of the predicted "
              "depth, no ground truth needed (infer: metric depth + trajectory, per-frame scales in out/scale.txt; "
              "eval-depth --split and eval-odom (with --pred-depth): instead of median scaling, with the scale error against it). 0 = off");
DEFINE_double(ground_min_inlier_ratio, 0.3, "With --camera-height (infer, eval-odom): a frame's ground-plane fit counts "
              "when the plane holds this share of the lower image region's points (lower it for roads full of cars)");
DEFINE_int32(scale_window, 10, "With --camera-height (infer, eval-odom): frames of the causal median of the per-frame scales");
RDVO_SHARED(camera_height, "infer,eval-depth,eval-odom");
RDVO_SHARED(ground_min_inlier_ratio, "infer,eval-odom");
RDVO_SHARED(scale_window, "infer,eval-odom");
RDVO_SHARED(checkpoint, "infer,export,eval-depth");
DEFINE_string(config, "",
              "Model config: paper | official | small | tiny (bench: comma-separated list, default tiny,small; "
              "train/demo: default tiny)");
RDVO_SHARED(config, "train,bench,demo");
DEFINE_string(mode, "", "Training mode: supervised | unsupervised (train, bench: default unsupervised; demo: default supervised)");
RDVO_SHARED(mode, "train,demo,bench");
DEFINE_uint64(seed, 0, "Random seed (synth: scene seed, sequence k uses seed + k; train: init + shuffling)");
RDVO_SHARED(seed, "synth,train");
DEFINE_bool(json, false, "Print JSON instead of text tables");
RDVO_SHARED(json, "inspect,eval-depth,eval-odom,bench");
DEFINE_string(precision, "fp32",
              "Precision of the nets: fp32 | bf16 (CPU autocast: convolutions in bfloat16 on AMX / AVX512-BF16; "
              "weights, optimiser state, norms, LSTM gates, losses and geometry in float32; model/precision.h)");
RDVO_SHARED(precision, "train,infer,bench,eval-depth");
DEFINE_double(max_depth, 0,
              "Maximum depth in metres (eval-depth: valid gt < max-depth, default 80; synth: farther hits are "
              "sky, default 200)");
RDVO_SHARED(max_depth, "eval-depth,synth");
DEFINE_string(kitti_raw, "", "KITTI raw root (<date>/<date>_drive_XXXX_sync/...)");
RDVO_SHARED(kitti_raw, "preprocess,demo,eval-depth");
DEFINE_string(kitti_odom, "", "KITTI odometry root (sequences/NN/image_2, poses/NN.txt)");
RDVO_SHARED(kitti_odom, "preprocess,demo");
DEFINE_int32(height, 0, "Image height in pixels (0 = the command's default: 128, or the model preset's)");
RDVO_SHARED(height, "preprocess,synth,bench");
DEFINE_int32(width, 0, "Image width in pixels (0 = the command's default: 416, or the model preset's)");
RDVO_SHARED(width, "preprocess,synth,bench");
DEFINE_int32(frames, 0, "Frames (synth: per sequence, default 100; bench: per sequence, default 4)");
RDVO_SHARED(frames, "synth,bench");
DEFINE_string(gt, "", "Ground truth (eval-depth: folder of depth files; eval-odom: pose file(s), comma-separated)");
RDVO_SHARED(gt, "eval-depth,eval-odom");
DEFINE_string(pred, "",
              "Predictions (eval-depth: folder of depth files matched to --gt by name; eval-odom: pose file(s), "
              "one per --gt file)");
RDVO_SHARED(pred, "eval-depth,eval-odom");
DEFINE_string(calib, "",
              "Calibration file (preprocess --images: KITTI calib.txt with or without P0: keys, a P_rect line or "
              "\"fx fy cx cy\"; infer: optional intrinsics of the input, 3x3 K or 3x4 P)");
RDVO_SHARED(calib, "preprocess,infer,eval-odom");
DEFINE_string(windows, "",
              "Window sizes of the window-size ablation (eval-depth --split: e.g. 1,3,5,10,20,all, default 1,10: "
              "single-view and multi-view; window w = the test frame preceded by w-1 frames, all = the drive up to "
              "it; bench learn: on each run's last checkpoint, e.g. 1,3,5,10)");
RDVO_SHARED(windows, "eval-depth,bench");
DEFINE_int32(ranks, 2, "MPI ranks of the training (demo; bench learn: of every run, threads per rank from --threads)");
RDVO_SHARED(ranks, "demo,bench");
DEFINE_int32(test_frames, 0, "Frames of each held-out synthetic sequence (0 = 300)");
RDVO_SHARED(test_frames, "demo,bench");
DEFINE_int32(synth_height, 0, "Rendering height of the synthetic scenes (0 = demo 64, bench learn 128)");
RDVO_SHARED(synth_height, "demo,bench");
DEFINE_int32(synth_width, 0, "Rendering width of the synthetic scenes (0 = demo 208, bench learn 416)");
RDVO_SHARED(synth_width, "demo,bench");
