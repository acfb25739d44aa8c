// Figures of small line-plot panels (a grid), written as SVG text by hand and as PNG with OpenCV from
// one list of drawing primitives, so both files show the same picture at the same pixel coordinates.
// Used by `rdvo plot` (plot/metrics_plot.h) for training curves.
//
// Axes of a panel: x spans its data exactly, the smallest x kInset pixels right of the plot box's left
// edge and the largest kInset pixels left of its right edge; y likewise (smallest value kInset above
// the bottom edge, largest kInset below the top). The y axis is logarithmic (log10) when UseLogY says
// so. In the SVG each plot box is <rect class="plot-box" data-panel="TITLE" ...> and each series one
// <polyline class="series" data-panel="TITLE" data-series="NAME" points="x,y x,y ..."> (points with
// two decimals).
#pragma once

#include <string>
#include <vector>

namespace rdvo::plot {

inline constexpr double kInset = 6;        // pixels between the plot box and the data's extremes
inline constexpr double kLogYRatio = 10;   // log y when every value > 0 and max / min >= this

struct Series {
  std::string name;
  std::vector<double> x, y;  // same length; non-finite points are left out (and so are y <= 0 on log axes)
  unsigned char r = 31, g = 119, b = 180;  // line colour
};

struct Panel {
  std::string title;
  std::vector<Series> series;
};

struct FigureOptions {
  std::string title;      // above the grid
  std::string x_label = "step";
  int columns = 3;        // panels per row
  int panel_width = 360;  // pixels per panel, its title and tick labels included
  int panel_height = 240;

  void Check() const;  // columns >= 1, panels at least 160 x 120 pixels
};

// Whether `panel`'s y axis is logarithmic: every finite value > 0 and their max / min >= kLogYRatio.
bool UseLogY(const Panel& panel);

// Writes `<path_stem>.svg` and `<path_stem>.png` (atomically; the folder must exist). Panels without a
// finite point are drawn empty with "no data". Throws std::invalid_argument when no panel has a point.
void WriteFigure(const std::string& path_stem, const std::vector<Panel>& panels, const FigureOptions& options);

}  // namespace rdvo::plot
