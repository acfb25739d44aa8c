#include "plot/metrics_plot.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>

#include "plot/figure.h"

namespace rdvo::plot {
namespace fs = std::filesystem;
using json = nlohmann::json;
namespace {

// A number, or NaN for null / anything else (a skipped step's non-finite loss is logged as null).
double Number(const json& v) { return v.is_number() ? v.get<double>() : std::nan(""); }

void Append(Curve* c, double step, double value) {
  c->step.push_back(step);
  c->value.push_back(value);
}

// Drops the points at `step` and after (a resume redoes them).
void Truncate(Curve* c, double step) {
  const auto keep = std::lower_bound(c->step.begin(), c->step.end(), step) - c->step.begin();
  c->step.resize(keep);
  c->value.resize(keep);
}

// Colours of the panels in turn (Tableau 10).
const unsigned char kPalette[][3] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44},  {214, 39, 40},
                                     {148, 103, 189}, {140, 86, 75}, {227, 119, 194}, {127, 127, 127},
                                     {188, 189, 34}, {23, 190, 207}};

Panel OnePanel(const std::string& title, const Curve& c, size_t index) {
  Series s;
  s.name = title;
  s.x = c.step;
  s.y = c.value;
  const auto& rgb = kPalette[index % (sizeof(kPalette) / sizeof(kPalette[0]))];
  s.r = rgb[0];
  s.g = rgb[1];
  s.b = rgb[2];
  return Panel{title, {s}};
}

}  // namespace

MetricsCurves ReadMetricsCurves(const std::string& metrics_path) {
  std::ifstream in(metrics_path);
  if (!in) throw std::runtime_error(metrics_path + ": cannot open (" + std::strerror(errno) + ")");
  MetricsCurves m;
  double last_step = -std::numeric_limits<double>::infinity();
  int64_t line_no = 0;
  for (std::string text; std::getline(in, text);) {
    ++line_no;
    if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = metrics_path + ":" + std::to_string(line_no);
    json line;
    try {
      line = json::parse(text);
    } catch (const json::exception& e) {
      throw std::runtime_error(where + ": not JSON: " + e.what());
    }
    if (!line.is_object()) throw std::runtime_error(where + ": not a JSON object");
    if (line.contains("event")) continue;
    if (!line.contains("step") || !line["step"].is_number())
      throw std::runtime_error(where + ": no numeric \"step\"");
    const double step = line["step"].get<double>();
    if (line.contains("step_time")) {
      ++m.step_lines;
      if (step <= last_step) {  // a resume from an earlier checkpoint: what follows replaces the rest
        for (auto* group : {&m.loss, &m.val})
          for (auto& [name, c] : *group) Truncate(&c, step);
        Truncate(&m.lr, step);
      }
      last_step = step;
      if (line.contains("loss") && line["loss"].is_object())
        for (const auto& [k, v] : line["loss"].items()) Append(&m.loss[k], step, Number(v));
      if (line.contains("lr")) Append(&m.lr, step, Number(line["lr"]));
    }
    if (line.contains("val") && line["val"].is_object())
      for (const auto& [k, v] : line["val"].items()) Append(&m.val[k], step, Number(v));
  }
  if (in.bad()) throw std::runtime_error(metrics_path + ": read error (" + std::strerror(errno) + ")");
  if (m.step_lines == 0)
    throw std::runtime_error(metrics_path + ": no step lines (a training run writes one per step, with \"step\", "
                             "\"loss\" and \"step_time\")");
  return m;
}

void MetricsPlotOptions::Check() const {
  if (columns < 1 || columns > 12)
    throw std::invalid_argument("--columns must be in [1, 12], got " + std::to_string(columns));
}

std::vector<std::string> PlotMetrics(const std::string& run, const MetricsPlotOptions& options) {
  options.Check();
  if (!fs::exists(run)) throw std::runtime_error(run + ": no such run folder or metrics.jsonl");
  const fs::path metrics = fs::is_directory(run) ? fs::path(run) / "metrics.jsonl" : fs::path(run);
  const MetricsCurves m = ReadMetricsCurves(metrics.string());
  const fs::path out = options.out_dir.empty() ? metrics.parent_path() / "plots" : fs::path(options.out_dir);
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out))
    throw std::runtime_error("cannot create the output folder " + out.string() + ": " +
                             (ec ? ec.message() : std::string("exists and is not a folder")));
  FigureOptions fo;
  fo.columns = options.columns;
  std::vector<std::string> written;
  auto write = [&](const std::string& name, const std::vector<Panel>& panels, const std::string& title) {
    fo.title = title;
    const std::string stem = (out / name).string();
    WriteFigure(stem, panels, fo);
    written.push_back(stem + ".svg");
    written.push_back(stem + ".png");
  };
  const std::string run_name = metrics.parent_path().filename().string();
  double last_step = 0;
  for (const auto& [k, c] : m.loss)
    if (!c.step.empty()) last_step = std::max(last_step, c.step.back());
  std::vector<Panel> train;
  if (m.loss.count("total")) train.push_back(OnePanel("total", m.loss.at("total"), 0));
  for (const auto& [k, c] : m.loss)
    if (k != "total") train.push_back(OnePanel(k, c, train.size()));
  if (!m.lr.step.empty()) train.push_back(OnePanel("lr", m.lr, train.size()));
  write("train", train, run_name + ": training losses and learning rate, steps up to " +
                              std::to_string(static_cast<int64_t>(last_step)));
  if (!m.val.empty()) {
    std::vector<Panel> val;
    for (const auto& [k, c] : m.val) val.push_back(OnePanel(k, c, val.size()));
    write("val", val, run_name + ": validation metrics");
  }
  return written;
}

}  // namespace rdvo::plot
