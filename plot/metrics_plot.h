// `rdvo plot RUN_DIR`: the curves of a training run's metrics.jsonl as figures (plot/figure.h):
//   <out>/train.{svg,png}  one panel per loss term ("total" first, then the others by name) and the
//                          learning rate, x = step
//   <out>/val.{svg,png}    one panel per validation metric, when the run logged any (--val-every)
// Step lines are those with "step_time" (the trainer's per-step line), validation lines those with
// "val"; {"event": ...} lines are skipped. A value that is null or not finite (a skipped step) is left
// out of its curve. After a resume from an earlier checkpoint the log repeats steps: a step line whose
// step is not past the previous one drops every point from that step on, so the curves show what the
// run finally computed (as TensorBoard does with the SessionLog START of the resumed run's events).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace rdvo::plot {

struct Curve {
  std::vector<double> step, value;
};

struct MetricsCurves {
  std::map<std::string, Curve> loss;  // by loss term
  Curve lr;
  std::map<std::string, Curve> val;   // by validation metric
  int64_t step_lines = 0;             // step lines read (repeated ones included)
};

// Reads `metrics_path`. Throws std::runtime_error naming the file (and line) and the cause: missing
// or unreadable, a line that is not a JSON object, no step line at all.
MetricsCurves ReadMetricsCurves(const std::string& metrics_path);

struct MetricsPlotOptions {
  std::string out_dir;  // "" = <folder of metrics.jsonl>/plots
  int columns = 3;      // panels per row

  void Check() const;  // columns in [1, 12]
};

// `run`: a run folder holding metrics.jsonl, or a metrics.jsonl file. Creates the output folder and
// writes the figures; returns the paths written (svg, png per figure).
std::vector<std::string> PlotMetrics(const std::string& run, const MetricsPlotOptions& options);

}  // namespace rdvo::plot
