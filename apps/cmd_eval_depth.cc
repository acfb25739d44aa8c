// rdvo eval-depth: Score predicted depth with the Eigen protocol.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <string>

#include "apps/command.h"
#include "eval/depth_metrics.h"

DECLARE_string(pred);  // shared (apps/shared_flags.cc): folder of predicted depth (*.png uint16 m*256 or *.npy)
DECLARE_string(gt);    // shared: folder of ground-truth depth, files matched to --pred by name (0 = no value)
DEFINE_string(crop, "garg", "Evaluation crop: garg | eigen | none");
DEFINE_double(min_depth, 1e-3, "Valid ground truth: min-depth < gt < max-depth; predictions clamped to it");
DEFINE_bool(median_scaling, false, "Scale each prediction by median(gt)/median(pred) (unsupervised models)");
DEFINE_bool(per_image, false, "With --json: include every image's metrics");
DECLARE_bool(json);           // --json (defined once in the binary)
DECLARE_double(max_depth);    // --max-depth (defined once in the binary; eval-depth's default is 80 m)

namespace {

using namespace rdvo;

int Run(int argc, char** argv) {
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    if (FLAGS_pred.empty() || FLAGS_gt.empty()) throw std::invalid_argument("--pred and --gt are required");
    eval::DepthEvalOptions options;
    options.crop = eval::ParseDepthCrop(FLAGS_crop);
    options.min_depth = FLAGS_min_depth;
    // The flag is shared with other subcommands (different default): use 80 m unless given explicitly.
    options.max_depth = FLAGS_max_depth > 0 ? FLAGS_max_depth : 80.0;
    options.median_scaling = FLAGS_median_scaling;
    options.Check();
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
                      "[--max-depth 80] [--median-scaling] [--json]",
                      Run);
