// rdvo plot: Training curves (loss terms, learning rate, validation metrics) of a run's metrics.jsonl
// as SVG and PNG figures (plot/metrics_plot.h).
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <string>

#include "apps/command.h"
#include "plot/metrics_plot.h"

DECLARE_string(out);  // shared: here the figures' folder (default RUN_DIR/plots)
DEFINE_int32(columns, 3, "plot: panels per row");

namespace {

int Run(int argc, char** argv) {
  try {
    if (argc < 2) throw std::invalid_argument("a run folder (holding metrics.jsonl) or a metrics.jsonl is required");
    if (argc > 2) throw std::invalid_argument(std::string("unexpected argument '") + argv[2] + "'");
    rdvo::plot::MetricsPlotOptions o;
    o.out_dir = FLAGS_out;
    o.columns = FLAGS_columns;
    for (const auto& path : rdvo::plot::PlotMetrics(argv[1], o)) std::printf("wrote %s\n", path.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo plot: error: %s\n", e.what());
    return 1;
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("plot", "Training curves of a run's metrics.jsonl as SVG + PNG (losses, lr, validation)",
                      "rdvo plot RUN_DIR|metrics.jsonl [--out DIR (default RUN_DIR/plots)] [--columns 3]", Run);
