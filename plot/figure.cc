#include "plot/figure.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "common/atomic_file.h"
#include "eval/plot.h"

namespace rdvo::plot {
namespace {

struct Colour {
  unsigned char r = 0, g = 0, b = 0;
};
const Colour kBlack{0, 0, 0}, kGrid{220, 220, 220}, kGrey{110, 110, 110};

// One thing drawn, in figure pixels; rendered to SVG and to PNG alike.
struct Shape {
  enum Kind { kLine, kPolyline, kBox, kText } kind = kLine;
  std::vector<cv::Point2d> points;  // line: 2; polyline: n; box: top-left and bottom-right
  Colour colour;
  double width = 1;
  std::string text;      // kText (its point is the baseline's anchor)
  double font_px = 11;   // kText
  int anchor = -1;       // kText: -1 start, 0 middle, 1 end
  std::string svg_attrs;  // extra SVG attributes (class, data-*)
};

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}

std::string Label(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%g", std::abs(v) < 1e-300 ? 0.0 : v);
  return buf;
}

std::string Hex(const Colour& c) {
  char buf[8];
  std::snprintf(buf, sizeof(buf), "#%02x%02x%02x", c.r, c.g, c.b);
  return buf;
}

// Text and attribute values for XML.
std::string Xml(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out.push_back(c);
    }
  }
  return out;
}

std::string Svg(const std::vector<Shape>& shapes, int width, int height) {
  std::string s = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + std::to_string(width) + "\" height=\"" +
                  std::to_string(height) + "\" viewBox=\"0 0 " + std::to_string(width) + " " +
                  std::to_string(height) + "\" font-family=\"sans-serif\">\n";
  s += "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  for (const Shape& sh : shapes) {
    const std::string stroke = " stroke=\"" + Hex(sh.colour) + "\" stroke-width=\"" + Num(sh.width) + "\"";
    switch (sh.kind) {
      case Shape::kLine:
        s += "<line x1=\"" + Num(sh.points[0].x) + "\" y1=\"" + Num(sh.points[0].y) + "\" x2=\"" +
             Num(sh.points[1].x) + "\" y2=\"" + Num(sh.points[1].y) + "\"" + stroke + "/>\n";
        break;
      case Shape::kPolyline: {
        s += "<polyline" + sh.svg_attrs + " fill=\"none\"" + stroke + " stroke-linejoin=\"round\" points=\"";
        for (size_t i = 0; i < sh.points.size(); ++i)
          s += (i ? " " : "") + Num(sh.points[i].x) + "," + Num(sh.points[i].y);
        s += "\"/>\n";
        break;
      }
      case Shape::kBox:
        s += "<rect" + sh.svg_attrs + " x=\"" + Num(sh.points[0].x) + "\" y=\"" + Num(sh.points[0].y) +
             "\" width=\"" + Num(sh.points[1].x - sh.points[0].x) + "\" height=\"" +
             Num(sh.points[1].y - sh.points[0].y) + "\" fill=\"none\"" + stroke + "/>\n";
        break;
      case Shape::kText: {
        const char* anchor = sh.anchor < 0 ? "start" : sh.anchor == 0 ? "middle" : "end";
        s += "<text x=\"" + Num(sh.points[0].x) + "\" y=\"" + Num(sh.points[0].y) + "\" font-size=\"" +
             Num(sh.font_px) + "\" text-anchor=\"" + anchor + "\" fill=\"" + Hex(sh.colour) + "\">" + Xml(sh.text) +
             "</text>\n";
        break;
      }
    }
  }
  return s + "</svg>\n";
}

cv::Mat Png(const std::vector<Shape>& shapes, int width, int height) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  constexpr int kShift = 4;  // sub-pixel coordinates: OpenCV's fixed point with 4 fractional bits
  auto fixed = [](const cv::Point2d& p) {
    return cv::Point(static_cast<int>(std::lround(p.x * (1 << kShift))),
                     static_cast<int>(std::lround(p.y * (1 << kShift))));
  };
  for (const Shape& sh : shapes) {
    const cv::Scalar c(sh.colour.b, sh.colour.g, sh.colour.r);
    const int thickness = std::max(1, static_cast<int>(std::lround(sh.width)));
    switch (sh.kind) {
      case Shape::kLine:
        cv::line(img, fixed(sh.points[0]), fixed(sh.points[1]), c, thickness, cv::LINE_AA, kShift);
        break;
      case Shape::kPolyline: {
        std::vector<cv::Point> pts;
        for (const auto& p : sh.points) pts.push_back(fixed(p));
        if (pts.size() == 1) pts.push_back(pts[0]);  // one point: a dot
        cv::polylines(img, pts, false, c, thickness, cv::LINE_AA, kShift);
        break;
      }
      case Shape::kBox:
        cv::rectangle(img, fixed(sh.points[0]), fixed(sh.points[1]), c, thickness, cv::LINE_AA, kShift);
        break;
      case Shape::kText: {
        // Hershey simplex: scale 1 is about 22 px from the baseline to the top of the capitals.
        const double scale = sh.font_px / 22.0 * 1.05;
        int baseline = 0;
        const cv::Size size = cv::getTextSize(sh.text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
        const double x = sh.points[0].x - (sh.anchor < 0 ? 0 : sh.anchor == 0 ? size.width / 2.0 : size.width);
        const cv::Point origin(static_cast<int>(std::lround(x)), static_cast<int>(std::lround(sh.points[0].y)));
        cv::putText(img, sh.text, origin, cv::FONT_HERSHEY_SIMPLEX, scale, c, 1, cv::LINE_AA);
        break;
      }
    }
  }
  return img;
}

Shape Text(double x, double y, const std::string& text, double font_px, int anchor, Colour colour = kBlack) {
  Shape s;
  s.kind = Shape::kText;
  s.points = {{x, y}};
  s.text = text;
  s.font_px = font_px;
  s.anchor = anchor;
  s.colour = colour;
  return s;
}

Shape Line(double x0, double y0, double x1, double y1, Colour colour) {
  Shape s;
  s.kind = Shape::kLine;
  s.points = {{x0, y0}, {x1, y1}};
  s.colour = colour;
  return s;
}

// Log axes: the decades inside [lo, hi] (lo > 0), with 2 and 5 times them when fewer than 3 decades.
std::vector<double> LogTicks(double lo, double hi) {
  std::vector<double> ticks;
  const int k0 = static_cast<int>(std::floor(std::log10(lo))), k1 = static_cast<int>(std::ceil(std::log10(hi)));
  const bool minor = k1 - k0 < 3;
  for (int k = k0; k <= k1; ++k)
    for (double m : minor ? std::vector<double>{1, 2, 5} : std::vector<double>{1}) {
      const double t = m * std::pow(10.0, k);
      if (t >= lo * (1 - 1e-9) && t <= hi * (1 + 1e-9)) ticks.push_back(t);
    }
  return ticks;
}

bool Usable(double x, double y, bool log_y) { return std::isfinite(x) && std::isfinite(y) && (!log_y || y > 0); }

void DrawPanel(const Panel& panel, const FigureOptions& o, double cx, double cy, std::vector<Shape>* shapes) {
  const bool log_y = UseLogY(panel);
  const double left = cx + 74, right = cx + o.panel_width - 14, top = cy + 26, bottom = cy + o.panel_height - 36;
  shapes->push_back(Text(cx + 0.5 * o.panel_width, cy + 17, panel.title + (log_y ? " (log y)" : ""), 13, 0));
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const Series& s : panel.series)
    for (size_t i = 0; i < s.x.size(); ++i)
      if (Usable(s.x[i], s.y[i], log_y)) {
        x0 = std::min(x0, s.x[i]);
        x1 = std::max(x1, s.x[i]);
        y0 = std::min(y0, s.y[i]);
        y1 = std::max(y1, s.y[i]);
      }
  Shape box;
  box.kind = Shape::kBox;
  box.points = {{left, top}, {right, bottom}};
  box.colour = kGrey;
  box.svg_attrs = " class=\"plot-box\" data-panel=\"" + Xml(panel.title) + "\"";
  if (!std::isfinite(x0)) {
    shapes->push_back(box);
    shapes->push_back(Text(0.5 * (left + right), 0.5 * (top + bottom), "no data", 12, 0, kGrey));
    return;
  }
  // A single x or y value: a range around it, so that the point sits in the middle.
  const bool flat_x = !(x1 > x0), flat_y = !(y1 > y0);
  if (flat_x) x0 -= 1, x1 += 1;
  if (flat_y) {
    const double d = std::max(std::abs(y0) * 0.1, 1e-12);
    y0 -= d, y1 += d;
  }
  auto f = [&](double y) { return log_y ? std::log10(y) : y; };
  auto X = [&](double x) { return left + kInset + (x - x0) / (x1 - x0) * (right - left - 2 * kInset); };
  auto Y = [&](double y) { return bottom - kInset - (f(y) - f(y0)) / (f(y1) - f(y0)) * (bottom - top - 2 * kInset); };
  for (double t : eval::NiceTicks(x0, x1, 5)) {
    shapes->push_back(Line(X(t), top, X(t), bottom, kGrid));
    shapes->push_back(Text(X(t), bottom + 14, Label(t), 10, 0, kGrey));
  }
  for (double t : log_y ? LogTicks(y0, y1) : eval::NiceTicks(y0, y1, 4)) {
    shapes->push_back(Line(left, Y(t), right, Y(t), kGrid));
    shapes->push_back(Text(left - 4, Y(t) + 4, Label(t), 10, 1, kGrey));
  }
  shapes->push_back(box);
  shapes->push_back(Text(0.5 * (left + right), bottom + 29, o.x_label, 11, 0, kGrey));
  for (const Series& s : panel.series) {
    Shape line;
    line.kind = Shape::kPolyline;
    line.colour = {s.r, s.g, s.b};
    line.width = 2;
    line.svg_attrs = " class=\"series\" data-panel=\"" + Xml(panel.title) + "\" data-series=\"" + Xml(s.name) + "\"";
    for (size_t i = 0; i < s.x.size(); ++i)
      if (Usable(s.x[i], s.y[i], log_y)) line.points.emplace_back(X(s.x[i]), Y(s.y[i]));
    if (!line.points.empty()) shapes->push_back(line);
  }
  if (panel.series.size() > 1) {  // legend, top right inside the box
    double ly = top + 14;
    for (const Series& s : panel.series) {
      shapes->push_back(Line(right - 100, ly - 4, right - 84, ly - 4, {s.r, s.g, s.b}));
      shapes->push_back(Text(right - 80, ly, s.name, 10, -1));
      ly += 13;
    }
  }
}

}  // namespace

void FigureOptions::Check() const {
  if (columns < 1) throw std::invalid_argument("figure: columns must be >= 1, got " + std::to_string(columns));
  if (panel_width < 160 || panel_height < 120)
    throw std::invalid_argument("figure: panels must be at least 160 x 120 pixels");
}

bool UseLogY(const Panel& panel) {
  double lo = std::numeric_limits<double>::infinity(), hi = 0;
  for (const Series& s : panel.series)
    for (size_t i = 0; i < s.y.size() && i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      if (s.y[i] <= 0) return false;
      lo = std::min(lo, s.y[i]);
      hi = std::max(hi, s.y[i]);
    }
  return hi > 0 && hi / lo >= kLogYRatio;
}

void WriteFigure(const std::string& path_stem, const std::vector<Panel>& panels, const FigureOptions& options) {
  options.Check();
  for (const Panel& p : panels)
    for (const Series& s : p.series)
      if (s.x.size() != s.y.size())
        throw std::invalid_argument(path_stem + ": series '" + s.name + "' has " + std::to_string(s.x.size()) +
                                    " x but " + std::to_string(s.y.size()) + " y values");
  const bool any = std::any_of(panels.begin(), panels.end(), [](const Panel& p) {
    return std::any_of(p.series.begin(), p.series.end(), [](const Series& s) {
      for (size_t i = 0; i < s.x.size(); ++i)
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) return true;
      return false;
    });
  });
  if (!any) throw std::invalid_argument(path_stem + ": nothing to plot (no finite point in any panel)");
  const int rows = static_cast<int>((panels.size() + options.columns - 1) / options.columns);
  const int columns = std::min<int>(options.columns, static_cast<int>(panels.size()));
  const double title_h = options.title.empty() ? 4 : 34;
  const int width = columns * options.panel_width;
  const int height = static_cast<int>(title_h) + rows * options.panel_height;
  std::vector<Shape> shapes;
  if (!options.title.empty()) shapes.push_back(Text(10, 23, options.title, 16, -1));
  for (size_t i = 0; i < panels.size(); ++i)
    DrawPanel(panels[i], options, static_cast<double>(i % options.columns) * options.panel_width,
              title_h + static_cast<double>(i / options.columns) * options.panel_height, &shapes);
  files::WriteFileAtomic(path_stem + ".svg", Svg(shapes, width, height));
  const cv::Mat png = Png(shapes, width, height);
  files::WriteViaTempFile(path_stem + ".png", "PNG", [&](const std::string& tmp) { return cv::imwrite(tmp, png); });
}

}  // namespace rdvo::plot
