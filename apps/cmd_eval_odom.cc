// rdvo eval-odom: Score a trajectory with the KITTI odometry devkit metrics, ATE and RPE.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "eval/infer.h"
#include "eval/metric_scale.h"
#include "eval/odom_metrics.h"
#include "eval/plot.h"
#include "geometry/pose_io.h"

DECLARE_string(gt);    // shared: ground-truth pose file(s), comma-separated (KITTI 12 / KITTI 13 / TUM)
DECLARE_string(pred);  // shared: predicted pose file(s), comma-separated, one per --gt file
DEFINE_string(seq, "", "Comma-separated sequence labels (default: the --gt file names without extension)");
DEFINE_string(align, "none", "Alignment of the prediction: none | scale | 6dof | 7dof (Umeyama)");
DEFINE_string(gt_format, "auto", "Format of --gt: auto | kitti | kitti13 | tum");
DEFINE_string(pred_format, "auto", "Format of --pred: auto | kitti | kitti13 | tum");
DEFINE_string(plot, "", "Folder for plots: <seq>_traj.{png,svg} (top view x-z) and <seq>_err.{png,svg}");
DECLARE_bool(json);  // --json: print JSON instead of the table (defined once in the binary)
DECLARE_double(camera_height);  // shared (apps/shared_flags.cc)
DECLARE_string(calib);          // shared: with --camera-height, K of the --pred-depth maps (rdvo infer's calib.txt)
DEFINE_string(pred_depth, "", "With --camera-height: the depth maps of the --pred trajectory, one per pose (rdvo infer's "
              "depth/ folder, comma-separated per sequence)");
DECLARE_int32(scale_window);  // shared (apps/shared_flags.cc)
DECLARE_double(ground_min_inlier_ratio);  // shared (apps/shared_flags.cc)

namespace {

namespace fs = std::filesystem;
using namespace rdvo;

void Plot(const eval::OdomResult& r, const std::string& dir) {
  const std::string label = r.label.empty() ? "seq" : r.label;
  eval::PlotSeries gt{"ground truth", {}, 0, 0, 0};
  eval::PlotSeries pred{"prediction (" + eval::ToString(r.align) + ")", {}, 220, 30, 30};
  for (size_t i = 0; i < r.gt_xyz.size(); ++i) {
    gt.points.emplace_back(r.gt_xyz[i].x(), r.gt_xyz[i].z());
    pred.points.emplace_back(r.pred_xyz[i].x(), r.pred_xyz[i].z());
  }
  eval::PlotOptions o;
  o.title = label + ": top view";
  o.x_label = "x [m]";
  o.y_label = "z [m]";
  o.equal_aspect = true;
  eval::WriteLinePlot((fs::path(dir) / (label + "_traj")).string(), {gt, pred}, o);
  eval::PlotSeries t{"t_err [%]", {}, 30, 30, 220, true}, rot{"r_err [deg/100m]", {}, 30, 160, 30, true};
  for (const auto& le : r.per_length)
    if (le.num_segments) {
      t.points.emplace_back(le.length, le.t_err_percent);
      rot.points.emplace_back(le.length, le.r_err_deg_per_100m);
    }
  if (t.points.empty()) return;  // shorter than 100 m: no segments
  eval::PlotOptions e;
  e.title = label + ": error vs segment length";
  e.x_label = "segment length [m]";
  e.y_label = "t_err [%], r_err [deg/100m]";
  eval::WriteLinePlot((fs::path(dir) / (label + "_err")).string(), {t, rot}, e);
}

int Run(int argc, char** argv) {
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    const std::vector<std::string> gts = cli::SplitList(FLAGS_gt), preds = cli::SplitList(FLAGS_pred);
    if (gts.empty() || preds.empty()) throw std::invalid_argument("--gt and --pred are required");
    if (gts.size() != preds.size())
      throw std::invalid_argument("mismatched lengths: " + std::to_string(gts.size()) + " --gt files but " +
                                  std::to_string(preds.size()) + " --pred files");
    std::vector<std::string> labels = cli::SplitList(FLAGS_seq);
    if (labels.empty())
      for (const auto& g : gts) labels.push_back(fs::path(g).stem().string());
    if (labels.size() != gts.size())
      throw std::invalid_argument("--seq has " + std::to_string(labels.size()) + " labels for " +
                                  std::to_string(gts.size()) + " sequences");
    eval::OdomEvalOptions options;
    options.align = eval::ParseAlignment(FLAGS_align);
    const auto gt_format = geometry::ParsePoseFormat(FLAGS_gt_format);
    const auto pred_format = geometry::ParsePoseFormat(FLAGS_pred_format);
    if (!FLAGS_plot.empty()) fs::create_directories(FLAGS_plot);
    const std::vector<std::string> depths = cli::SplitList(FLAGS_pred_depth);
    if (FLAGS_camera_height > 0) {
      // Metric scale without ground truth: each step scaled by its frame's ground plane, then scored
      // without a fitted scale (--align none or 6dof).
      if (depths.size() != preds.size())
        throw std::invalid_argument("--camera-height needs --pred-depth with one depth folder per --pred file");
      if (FLAGS_calib.empty()) throw std::invalid_argument("--camera-height needs --calib (K of the --pred-depth maps)");
      if (options.align == eval::Alignment::kScale || options.align == eval::Alignment::k7Dof)
        throw std::invalid_argument("--camera-height sets the scale: use --align none or 6dof");
    } else if (!depths.empty()) {
      throw std::invalid_argument("--pred-depth is only used with --camera-height");
    }
    std::vector<eval::OdomResult> results;
    for (size_t i = 0; i < gts.size(); ++i) {
      const auto gt = geometry::ReadPoseFile(gts[i], gt_format);
      auto pred = geometry::ReadPoseFile(preds[i], pred_format);
      if (FLAGS_camera_height > 0) {
        geometry::GroundPlaneOptions go;
        go.min_inlier_ratio = FLAGS_ground_min_inlier_ratio;
        const auto scaled = eval::ScaleTrajectoryByGroundPlane(pred.T_world_cam, depths[i], eval::ReadCalibration(FLAGS_calib),
                                                               FLAGS_camera_height, FLAGS_scale_window, go);
        pred.T_world_cam = scaled.T_world_cam;
        std::fprintf(stderr, "%s: ground-plane scale from %ld of %zu depth maps (camera height %g m)\n",
                     preds[i].c_str(), static_cast<long>(scaled.fits_ok), scaled.scales.size(), FLAGS_camera_height);
      }
      results.push_back(eval::EvaluateOdometry(gt, pred, options, labels[i]));
      if (!FLAGS_plot.empty()) Plot(results.back(), FLAGS_plot);
    }
    if (FLAGS_json) {
      nlohmann::json j;
      j["sequences"] = nlohmann::json::array();
      for (const auto& r : results) j["sequences"].push_back(eval::ToJson(r));
      std::printf("%s\n", j.dump(2).c_str());
    } else {
      std::printf("%s", eval::FormatOdomReport(results).c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo eval-odom: %s\n", e.what());
    return 1;
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("eval-odom", "Score a trajectory with the KITTI odometry devkit metrics, ATE and RPE",
                      "rdvo eval-odom --gt FILE[,FILE..] --pred FILE[,FILE..] [--seq 09,10] "
                      "[--align none|scale|6dof|7dof] [--plot DIR] [--json] "
                      "[--camera-height M --pred-depth DIR --calib FILE]",
                      Run);
