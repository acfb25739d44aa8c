// rdvo eval-depth: Score predicted depth with the Eigen protocol.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "apps/command.h"
#include "eval/depth_metrics.h"
#include "eval/eigen_split.h"
#include "model/precision.h"

DECLARE_string(pred);  // shared (apps/shared_flags.cc): folder of predicted depth (*.png uint16 m*256 or *.npy)
DECLARE_string(gt);    // shared: folder of ground-truth depth, files matched to --pred by name (0 = no value)
DEFINE_string(crop, "garg", "Evaluation crop: garg | eigen | none");
DEFINE_double(min_depth, 1e-3, "Valid ground truth: min-depth < gt < max-depth; predictions clamped to it");
DEFINE_bool(median_scaling, false, "Scale each prediction by median(gt)/median(pred) (unsupervised models)");
DEFINE_bool(per_image, false, "With --json: include every image's metrics");
DEFINE_string(split, "", "Evaluate --checkpoint on a test split of --kitti-raw instead of --pred/--gt: eigen");
DEFINE_string(split_file, "",
              "With --split eigen: the test list (eigen_test_files.txt style: \"<date>/<drive> <frame> <l|r>\" per "
              "line); default <kitti-raw>/eigen_test_files.txt, then ../shared/data/splits/eigen_test_files.txt");
DECLARE_string(windows);  // apps/shared_flags.cc
DEFINE_bool(skip_missing, false,
            "With --split: skip (and count) list lines whose test image or ground truth does not exist instead of "
            "failing");
DEFINE_int64(max_lines, 0, "With --split: evaluate only the first N lines of the list (0 = all)");
DECLARE_string(checkpoint);   // shared: model checkpoint directory (--split)
DECLARE_string(kitti_raw);    // shared: KITTI raw root (--split)
DECLARE_bool(json);           // --json (defined once in the binary)
DECLARE_double(max_depth);    // --max-depth (defined once in the binary; eval-depth's default is 80 m)
DECLARE_double(camera_height);  // --camera-height (apps/shared_flags.cc)

namespace {

using namespace rdvo;

std::string FindSplitFile() {
  if (!FLAGS_split_file.empty()) return FLAGS_split_file;
  const std::vector<std::string> candidates = {FLAGS_kitti_raw + "/eigen_test_files.txt",
                                               "../shared/data/splits/eigen_test_files.txt"};
  for (const auto& c : candidates)
    if (std::filesystem::is_regular_file(c)) return c;
  throw std::invalid_argument("--split eigen: no --split-file given and neither " + candidates[0] + " nor " +
                              candidates[1] + " exists");
}

// --split eigen: the checkpoint on the list's frames, ground truth from LiDAR (eval/eigen_split.h).
int RunSplit(eval::DepthEvalOptions depth) {
  if (FLAGS_split != "eigen") throw std::invalid_argument("unknown --split '" + FLAGS_split + "' (expected eigen)");
  if (!FLAGS_pred.empty() || !FLAGS_gt.empty())
    throw std::invalid_argument("--split evaluates --checkpoint: --pred/--gt cannot be combined with it");
  if (FLAGS_checkpoint.empty()) throw std::invalid_argument("--split eigen needs --checkpoint");
  if (FLAGS_kitti_raw.empty()) throw std::invalid_argument("--split eigen needs --kitti-raw");
  cli::ApplyThreads();
  const model::Precision precision = cli::PrecisionFromFlag("rdvo eval-depth");
  eval::EigenEvalOptions o;
  o.kitti_raw = FLAGS_kitti_raw;
  o.split_file = FindSplitFile();
  if (!FLAGS_windows.empty()) o.windows = eval::ParseWindowList(FLAGS_windows);
  o.skip_missing = FLAGS_skip_missing;
  o.max_lines = FLAGS_max_lines;
  // Median scaling: as given; unset -> on for a checkpoint trained unsupervised (scale-ambiguous), else off.
  std::string median_source = "--median-scaling";
  o.camera_height = FLAGS_camera_height;
  if (FLAGS_camera_height > 0 && gflags::GetCommandLineFlagInfoOrDie("median_scaling").is_default) {
    depth.median_scaling = false;  // the ground plane sets the scale instead
    median_source = "--camera-height";
  } else if (gflags::GetCommandLineFlagInfoOrDie("median_scaling").is_default) {
    const std::string mode = eval::CheckpointTrainMode(FLAGS_checkpoint);
    depth.median_scaling = mode == "unsupervised";
    median_source = "checkpoint mode '" + (mode.empty() ? std::string("unrecorded") : mode) + "'";
  }
  o.depth = depth;
  o.Check();
  const eval::EigenEvalResult r = eval::EvaluateEigenSplit(o, eval::CheckpointPredictorFactory(FLAGS_checkpoint, precision));
  if (FLAGS_json) {
    nlohmann::json j = eval::ToJson(r, FLAGS_per_image);
    j["checkpoint"] = FLAGS_checkpoint;
    j["crop"] = eval::ToString(depth.crop);
    j["min_depth"] = depth.min_depth;
    j["max_depth"] = depth.max_depth;
    j["median_scaling"] = depth.median_scaling;
    j["median_scaling_from"] = median_source;
    if (o.camera_height > 0) j["camera_height"] = o.camera_height;
    j["precision"] = model::ToString(precision);
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf("checkpoint %s (median scaling %s, from %s; precision %s)\n%s", FLAGS_checkpoint.c_str(),
                depth.median_scaling ? "on" : "off", median_source.c_str(), model::ToString(precision).c_str(),
                eval::FormatEigenReport(r, depth).c_str());
    if (o.camera_height > 0) {
      for (const auto& w : r.windows) {
        const eval::GroundScaleError err = eval::GroundPlaneScaleError(w);
        std::printf("window %s: scale from the ground plane (camera height %g m): error against median scaling "
                    "with the ground truth: mean %.1f %%, median %.1f %%; %ld fit(s) failed\n",
                    eval::WindowName(w.window).c_str(), o.camera_height, 100 * err.mean, 100 * err.median,
                    static_cast<long>(w.ground_fits_failed));
      }
    }
  }
  return 0;
}

int Run(int argc, char** argv) {
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    eval::DepthEvalOptions options;
    options.crop = eval::ParseDepthCrop(FLAGS_crop);
    options.min_depth = FLAGS_min_depth;
    // The flag is shared with other subcommands (different default): use 80 m unless given explicitly.
    options.max_depth = FLAGS_max_depth > 0 ? FLAGS_max_depth : 80.0;
    options.median_scaling = FLAGS_median_scaling;
    options.Check();
    if (!FLAGS_split.empty()) return RunSplit(options);
    if (FLAGS_camera_height > 0)
      throw std::invalid_argument("--camera-height needs --split eigen (K from the KITTI calibration); for folders, "
                                  "run `rdvo infer --camera-height` and score its metric depth without --median-scaling");
    if (!FLAGS_windows.empty() || FLAGS_skip_missing || !FLAGS_split_file.empty() || FLAGS_max_lines != 0)
      throw std::invalid_argument("--windows, --split-file, --skip-missing and --max-lines need --split eigen");
    if (!FLAGS_checkpoint.empty() || !FLAGS_kitti_raw.empty() ||
        !gflags::GetCommandLineFlagInfoOrDie("precision").is_default)
      throw std::invalid_argument(
          "--checkpoint/--kitti-raw/--precision need --split eigen (folder mode scores --pred vs --gt)");
    if (FLAGS_pred.empty() || FLAGS_gt.empty()) throw std::invalid_argument("--pred and --gt are required");
    const eval::DepthSummary s = eval::EvaluateDepthFolders(FLAGS_pred, FLAGS_gt, options);
    if (FLAGS_json) {
      nlohmann::json j = eval::ToJson(s, FLAGS_per_image);
      j["crop"] = eval::ToString(options.crop);
      j["min_depth"] = options.min_depth;
      j["max_depth"] = options.max_depth;
      std::printf("%s\n", j.dump(2).c_str());
    } else {
      std::printf("crop %s, %g < gt < %g m%s\n%s", eval::ToString(options.crop).c_str(), options.min_depth,
                  options.max_depth, options.median_scaling ? ", median scaling" : "",
                  eval::FormatDepthTable(s).c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo eval-depth: %s\n", e.what());
    return 1;
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("eval-depth", "Score predicted depth with the Eigen protocol",
                      "rdvo eval-depth --pred DIR --gt DIR [--crop garg|eigen|none] [--min-depth 1e-3] "
                      "[--max-depth 80] [--median-scaling] [--json]\n"
                      "       rdvo eval-depth --split eigen --kitti-raw ROOT --checkpoint CKPT [--split-file LIST] "
                      "[--windows 1,3,5,10,20,all] [--skip-missing] [--precision fp32|bf16] [--json]",
                      Run);
