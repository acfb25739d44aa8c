// rdvo plot on a metrics.jsonl with known values: one polyline per term with the right number of
// points at the right extreme coordinates (linear and log axes), PNG pixels on the curves, a resumed
// run's repeated steps replaced, and errors as one line with exit status 1 through the binary.
#include "plot/metrics_plot.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "plot/figure.h"
#include "tests/test_util.h"

namespace rdvo::plot {
namespace {

namespace fs = std::filesystem;

struct Box {
  double x = 0, y = 0, w = 0, h = 0;
};
struct Poly {
  std::string panel;
  std::vector<cv::Point2d> points;
};
struct ParsedSvg {
  int width = 0, height = 0;
  std::map<std::string, Box> boxes;            // by panel
  std::map<std::string, Poly> lines;           // by series name
  std::vector<std::string> titles;             // every <text>
  size_t polylines = 0;
};

std::string ReadText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

ParsedSvg ParseSvg(const fs::path& p) {
  const std::string svg = ReadText(p);
  ParsedSvg out;
  std::smatch m;
  if (std::regex_search(svg, m, std::regex(R"re(<svg [^>]*width="(\d+)" height="(\d+)")re"))) {
    out.width = std::stoi(m[1]);
    out.height = std::stoi(m[2]);
  }
  const std::regex rect(
      R"re(<rect class="plot-box" data-panel="([^"]*)" x="([-\d.]+)" y="([-\d.]+)" width="([-\d.]+)" height="([-\d.]+)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), rect); it != std::sregex_iterator(); ++it)
    out.boxes[(*it)[1]] = {std::stod((*it)[2]), std::stod((*it)[3]), std::stod((*it)[4]), std::stod((*it)[5])};
  const std::regex poly(R"re(<polyline class="series" data-panel="([^"]*)" data-series="([^"]*)"[^>]*points="([^"]*)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), poly); it != std::sregex_iterator(); ++it) {
    ++out.polylines;
    Poly l;
    l.panel = (*it)[1];
    std::istringstream pts((*it)[3].str());
    for (std::string xy; pts >> xy;) {
      const auto comma = xy.find(',');
      l.points.emplace_back(std::stod(xy.substr(0, comma)), std::stod(xy.substr(comma + 1)));
    }
    out.lines[(*it)[2]] = l;
  }
  const std::regex text(R"(<text [^>]*>([^<]*)</text>)");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), text); it != std::sregex_iterator(); ++it)
    out.titles.push_back((*it)[1]);
  return out;
}

// Steps 1..5: total falls by decades (log axis), photometric rises linearly, smoothness has a skipped
// step (null), lr is constant; validation at steps 2 and 4; event lines in between.
const char* kMetrics = R"({"step":1,"epoch":0,"lr":0.001,"step_time":0.5,"allreduce_time":0.01,"loss":{"total":1000,"photometric":1,"smoothness":2}}
{"step":2,"epoch":0,"lr":0.001,"step_time":0.5,"allreduce_time":0.01,"loss":{"total":100,"photometric":2,"smoothness":null}}
{"step":2,"val":{"abs_rel":0.5,"a1":0.6}}
{"event":"checkpoint","reason":"ckpt_every","step":2,"checkpoint":"run/ckpt-00000002","checkpoint_seconds":0.1}
{"step":3,"epoch":0,"lr":0.001,"step_time":0.5,"allreduce_time":0.01,"loss":{"total":10,"photometric":3,"smoothness":3}}
{"step":4,"epoch":0,"lr":0.001,"step_time":0.5,"allreduce_time":0.01,"loss":{"total":1,"photometric":4,"smoothness":1}}
{"step":4,"val":{"abs_rel":0.25,"a1":0.8}}
{"step":5,"epoch":1,"lr":0.001,"step_time":0.5,"allreduce_time":0.01,"loss":{"total":0.1,"photometric":5,"smoothness":2}}
{"event":"finished","step":5,"checkpoint":"run/ckpt-00000005","checkpoint_seconds":0.1}
)";

class PlotTest : public ::testing::Test {
 protected:
  fs::path WriteRun(const std::string& name, const std::string& metrics) {
    const fs::path run = tmp_ / name;
    fs::create_directories(run);
    std::ofstream(run / "metrics.jsonl") << metrics;
    return run;
  }
  testing::TempDir tmp_{"rdvo-plot"};
};

TEST_F(PlotTest, OnePolylinePerTermWithItsPointsAtTheExtremes) {
  const fs::path run = WriteRun("run", kMetrics);
  const auto written = PlotMetrics(run.string(), {});
  EXPECT_EQ(written, (std::vector<std::string>{(run / "plots" / "train.svg").string(), (run / "plots" / "train.png").string(),
                                               (run / "plots" / "val.svg").string(), (run / "plots" / "val.png").string()}));
  const ParsedSvg svg = ParseSvg(run / "plots" / "train.svg");
  ASSERT_EQ(svg.polylines, 4u);  // total, photometric, smoothness, lr
  const std::map<std::string, size_t> counts = {{"total", 5}, {"photometric", 5}, {"smoothness", 4}, {"lr", 5}};
  for (const auto& [name, n] : counts) {
    ASSERT_TRUE(svg.lines.count(name)) << name;
    const Poly& l = svg.lines.at(name);
    EXPECT_EQ(l.panel, name);
    ASSERT_EQ(l.points.size(), n) << name;
    ASSERT_TRUE(svg.boxes.count(name)) << name;
    const Box& b = svg.boxes.at(name);
    // x: the first step kInset right of the box's left edge, the last kInset left of its right edge.
    EXPECT_NEAR(l.points.front().x, b.x + kInset, 0.011) << name;
    EXPECT_NEAR(l.points.back().x, b.x + b.w - kInset, 0.011) << name;
  }
  auto top = [&](const std::string& p) { return svg.boxes.at(p).y + kInset; };
  auto bottom = [&](const std::string& p) { return svg.boxes.at(p).y + svg.boxes.at(p).h - kInset; };
  // total falls from 1000 to 0.1 on a log axis: evenly spaced from the top to the bottom.
  const auto& total = svg.lines.at("total").points;
  EXPECT_NEAR(total[0].y, top("total"), 0.011);
  EXPECT_NEAR(total[4].y, bottom("total"), 0.011);
  EXPECT_NEAR(total[1].y, top("total") + 0.25 * (bottom("total") - top("total")), 0.011);  // linear: near the bottom
  // photometric 1..5 (max / min 5: linear) rises from the bottom to the top.
  const auto& photo = svg.lines.at("photometric").points;
  EXPECT_NEAR(photo[0].y, bottom("photometric"), 0.011);
  EXPECT_NEAR(photo[4].y, top("photometric"), 0.011);
  EXPECT_NEAR(photo[1].y, bottom("photometric") - 0.25 * (bottom("photometric") - top("photometric")), 0.011);
  // smoothness without the skipped step 2: 2, 3, 1, 2 -> the max at step 3, the min at step 4.
  const auto& smooth = svg.lines.at("smoothness").points;
  EXPECT_NEAR(smooth[1].y, top("smoothness"), 0.011);
  EXPECT_NEAR(smooth[2].y, bottom("smoothness"), 0.011);
  const auto& box = svg.boxes.at("smoothness");
  EXPECT_NEAR(smooth[1].x, box.x + kInset + 0.5 * (box.w - 2 * kInset), 0.011);  // step 3 of 1..5: the middle
  // lr is constant: a flat line through the middle.
  for (const auto& p : svg.lines.at("lr").points) EXPECT_NEAR(p.y, svg.boxes.at("lr").y + 0.5 * svg.boxes.at("lr").h, 0.011);
  const auto has_title = [&](const std::string& t) {
    return std::find(svg.titles.begin(), svg.titles.end(), t) != svg.titles.end();
  };
  EXPECT_TRUE(has_title("total (log y)"));
  EXPECT_TRUE(has_title("photometric"));

  // The PNG: same size, the curves' colour at every vertex, white away from them.
  const cv::Mat png = cv::imread((run / "plots" / "train.png").string());
  ASSERT_FALSE(png.empty());
  EXPECT_EQ(png.cols, svg.width);
  EXPECT_EQ(png.rows, svg.height);
  for (const auto& [name, l] : svg.lines)
    for (const auto& p : l.points) {
      const cv::Vec3b px = png.at<cv::Vec3b>(static_cast<int>(std::lround(p.y)), static_cast<int>(std::lround(p.x)));
      EXPECT_LT(std::min({px[0], px[1], px[2]}), 200) << name << " at " << p << ": " << px;
    }
  const Box& b = svg.boxes.at("photometric");  // top-left corner inside the box: above the rising curve
  EXPECT_EQ(png.at<cv::Vec3b>(static_cast<int>(b.y + 3), static_cast<int>(b.x + 3)), cv::Vec3b(255, 255, 255));

  const ParsedSvg val = ParseSvg(run / "plots" / "val.svg");
  ASSERT_EQ(val.polylines, 2u);
  EXPECT_EQ(val.lines.at("abs_rel").points.size(), 2u);
  EXPECT_EQ(val.lines.at("a1").points.size(), 2u);
  EXPECT_NEAR(val.lines.at("a1").points[1].y, val.boxes.at("a1").y + kInset, 0.011);  // 0.8, the larger
}

TEST_F(PlotTest, AResumedRunReplacesTheStepsItRedid) {
  const fs::path run = WriteRun("resumed", R"({"step":1,"lr":1,"step_time":1,"loss":{"total":1}}
{"step":2,"lr":1,"step_time":1,"loss":{"total":2}}
{"step":2,"val":{"a1":0.1}}
{"step":3,"lr":1,"step_time":1,"loss":{"total":3}}
{"step":2,"lr":1,"step_time":1,"loss":{"total":20}}
{"step":2,"val":{"a1":0.2}}
{"step":3,"lr":1,"step_time":1,"loss":{"total":30}}
{"step":4,"lr":1,"step_time":1,"loss":{"total":40}}
)");
  const MetricsCurves m = ReadMetricsCurves((run / "metrics.jsonl").string());
  EXPECT_EQ(m.step_lines, 6);
  EXPECT_EQ(m.loss.at("total").step, (std::vector<double>{1, 2, 3, 4}));
  EXPECT_EQ(m.loss.at("total").value, (std::vector<double>{1, 20, 30, 40}));
  EXPECT_EQ(m.val.at("a1").value, (std::vector<double>{0.2}));
  EXPECT_EQ(m.lr.step.size(), 4u);
}

TEST_F(PlotTest, ErrorsAreOneLineAndExitStatusOne) {
  RDVO_REQUIRE_PREREQUISITE(fs::exists(testing::RdvoBin()), "the rdvo binary at " + testing::RdvoBin());
  const std::string bin = testing::RdvoBin();
  auto plot = [&](const std::string& args) { return testing::RunCommand(bin + " plot " + args); };
  struct Case {
    std::string args, message;
  };
  const fs::path events_only = WriteRun("events-only", R"({"event":"finished","step":0,"checkpoint":"x","checkpoint_seconds":0})"
                                                       "\n");
  const fs::path bad_json = WriteRun("bad-json", std::string(kMetrics).substr(0, 120) + "\n{\"step\": 2,\n");
  fs::create_directories(tmp_ / "empty-run");
  const std::vector<Case> cases = {
      {"'" + (tmp_ / "nowhere").string() + "'", (tmp_ / "nowhere").string() + ": no such run folder or metrics.jsonl"},
      {"'" + (tmp_ / "empty-run").string() + "'",
       (tmp_ / "empty-run" / "metrics.jsonl").string() + ": cannot open (No such file or directory)"},
      {"'" + events_only.string() + "'", (events_only / "metrics.jsonl").string() + ": no step lines"},
      {"'" + bad_json.string() + "'", (bad_json / "metrics.jsonl").string() + ":1: not JSON"},
      {"", "a run folder (holding metrics.jsonl) or a metrics.jsonl is required"},
      {"'" + events_only.string() + "' --columns 0", "--columns must be in [1, 12]"},
  };
  for (const Case& c : cases) {
    const auto r = plot(c.args);
    EXPECT_EQ(r.exit_code, 1) << c.args << "\n" << r.output;
    EXPECT_EQ(r.output.rfind("rdvo plot: error: ", 0), 0u) << r.output;
    EXPECT_NE(r.output.find(c.message), std::string::npos) << c.args << "\n" << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  }
  // Success: the default folder, and --out.
  const fs::path run = WriteRun("ok", kMetrics);
  const auto ok = plot("'" + run.string() + "'");
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("wrote " + (run / "plots" / "train.png").string()), std::string::npos) << ok.output;
  const auto elsewhere = plot("'" + (run / "metrics.jsonl").string() + "' --out '" + (tmp_ / "figs").string() + "'");
  EXPECT_EQ(elsewhere.exit_code, 0) << elsewhere.output;
  EXPECT_TRUE(fs::exists(tmp_ / "figs" / "val.svg"));
}

}  // namespace
}  // namespace rdvo::plot
