// Small line plots drawn by hand: PNG through OpenCV drawing, SVG written as text. Used by eval-odom
// --plot (top-view trajectories, error vs segment length).
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace rdvo::eval {

struct PlotSeries {
  std::string name;
  std::vector<Eigen::Vector2d> points;
  unsigned char r = 0, g = 0, b = 0;  // line colour
  bool markers = false;               // draw a dot at each point
};

struct PlotOptions {
  std::string title, x_label, y_label;
  int width = 800, height = 600;
  bool equal_aspect = false;  // same metres per pixel on both axes (trajectory top views)

  void Check() const;  // width, height >= 100
};

// Writes `<path_stem>.png` and `<path_stem>.svg` (atomically). Throws when no series has a point.
void WriteLinePlot(const std::string& path_stem, const std::vector<PlotSeries>& series, const PlotOptions& options);

// Rounded axis ticks ("nice numbers") covering [lo, hi], about `count` of them.
std::vector<double> NiceTicks(double lo, double hi, int count = 6);

}  // namespace rdvo::eval
