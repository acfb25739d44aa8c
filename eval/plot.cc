#include "eval/plot.h"

#include "common/atomic_file.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <stdexcept>

namespace rdvo::eval {
namespace fs = std::filesystem;
namespace {

struct Frame {
  double x0, x1, y0, y1;            // data range
  double left, right, top, bottom;  // pixel box
  double X(double x) const { return left + (x - x0) / (x1 - x0) * (right - left); }
  double Y(double y) const { return bottom - (y - y0) / (y1 - y0) * (bottom - top); }
};

std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%g", std::abs(v) < 1e-12 ? 0.0 : v);
  return buf;
}

std::string Escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else o += c;
  }
  return o;
}


}  // namespace

void PlotOptions::Check() const {
  if (width < 100 || height < 100) throw std::invalid_argument("plot size must be at least 100 x 100 pixels");
}

std::vector<double> NiceTicks(double lo, double hi, int count) {
  if (!(hi > lo)) return {lo};
  const double raw = (hi - lo) / std::max(1, count);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step) ticks.push_back(t);
  return ticks;
}

void WriteLinePlot(const std::string& path_stem, const std::vector<PlotSeries>& series, const PlotOptions& options) {
  options.Check();
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series)
    for (const auto& p : s.points) {
      if (!p.allFinite()) throw std::invalid_argument(path_stem + ": plot point is not finite");
      x0 = std::min(x0, p.x());
      x1 = std::max(x1, p.x());
      y0 = std::min(y0, p.y());
      y1 = std::max(y1, p.y());
    }
  if (!std::isfinite(x0)) throw std::invalid_argument(path_stem + ": nothing to plot");
  auto pad = [](double& lo, double& hi) {
    const double span = hi - lo;
    const double m = span > 0 ? 0.05 * span : std::max(1.0, std::abs(lo) * 0.1);
    lo -= m;
    hi += m;
  };
  pad(x0, x1);
  pad(y0, y1);
  Frame f{x0, x1, y0, y1, 80, options.width - 20.0, 40, options.height - 60.0};
  if (options.equal_aspect) {  // widen the tighter axis so that one metre has the same length on both
    const double sx = (x1 - x0) / (f.right - f.left), sy = (y1 - y0) / (f.bottom - f.top);
    if (sx > sy) {
      const double c = 0.5 * (y0 + y1), h = 0.5 * sx * (f.bottom - f.top);
      f.y0 = c - h;
      f.y1 = c + h;
    } else {
      const double c = 0.5 * (x0 + x1), h = 0.5 * sy * (f.right - f.left);
      f.x0 = c - h;
      f.x1 = c + h;
    }
  }
  const std::vector<double> xt = NiceTicks(f.x0, f.x1), yt = NiceTicks(f.y0, f.y1);

  // PNG.
  cv::Mat img(options.height, options.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar grey(200, 200, 200), black(0, 0, 0);
  for (double t : xt) {
    cv::line(img, {int(f.X(t)), int(f.top)}, {int(f.X(t)), int(f.bottom)}, grey, 1);
    cv::putText(img, Fmt(t), {int(f.X(t)) - 15, int(f.bottom) + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1,
                cv::LINE_AA);
  }
  for (double t : yt) {
    cv::line(img, {int(f.left), int(f.Y(t))}, {int(f.right), int(f.Y(t))}, grey, 1);
    cv::putText(img, Fmt(t), {5, int(f.Y(t)) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, black, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {int(f.left), int(f.top)}, {int(f.right), int(f.bottom)}, black, 1);
  cv::putText(img, options.title, {int(f.left), 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, black, 1, cv::LINE_AA);
  cv::putText(img, options.x_label, {int(0.5 * (f.left + f.right)) - 40, options.height - 20},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, options.y_label, {5, int(f.top) - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.45, black, 1, cv::LINE_AA);
  // Legend at the top right, as wide as its longest name (kept inside the frame).
  int legend_w = 0;
  for (const auto& s : series) {
    int baseline = 0;
    legend_w = std::max(legend_w, cv::getTextSize(s.name, cv::FONT_HERSHEY_SIMPLEX, 0.45, 1, &baseline).width);
  }
  const double legend_text_x = std::max(f.left + 35, f.right - 8 - legend_w), legend_line_x = legend_text_x - 30;
  int legend_y = int(f.top) + 18;
  for (const auto& s : series) {
    const cv::Scalar colour(s.b, s.g, s.r);
    std::vector<cv::Point> pts;
    for (const auto& p : s.points) pts.emplace_back(int(std::lround(f.X(p.x()))), int(std::lround(f.Y(p.y()))));
    if (pts.size() > 1) cv::polylines(img, pts, false, colour, 2, cv::LINE_AA);
    if (s.markers || pts.size() == 1)
      for (const auto& p : pts) cv::circle(img, p, 3, colour, cv::FILLED, cv::LINE_AA);
    cv::line(img, {int(legend_line_x), legend_y - 4}, {int(legend_line_x) + 25, legend_y - 4}, colour, 2);
    cv::putText(img, s.name, {int(legend_text_x), legend_y}, cv::FONT_HERSHEY_SIMPLEX, 0.45, black, 1, cv::LINE_AA);
    legend_y += 18;
  }
  const fs::path png = path_stem + ".png", svg = path_stem + ".svg";
  files::WriteViaTempFile(png.string(), "PNG", [&](const std::string& tmp) { return cv::imwrite(tmp, img); });

  // SVG.
  std::string s;
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%d\" height=\"%d\" viewBox=\"0 0 %d %d\">\n"
                "<rect width=\"100%%\" height=\"100%%\" fill=\"white\"/>\n",
                options.width, options.height, options.width, options.height);
  s += buf;
  for (double t : xt) {
    std::snprintf(buf, sizeof(buf),
                  "<line x1=\"%.2f\" y1=\"%.2f\" x2=\"%.2f\" y2=\"%.2f\" stroke=\"#c8c8c8\"/>\n"
                  "<text x=\"%.2f\" y=\"%.2f\" font-size=\"11\" text-anchor=\"middle\">%s</text>\n",
                  f.X(t), f.top, f.X(t), f.bottom, f.X(t), f.bottom + 16, Fmt(t).c_str());
    s += buf;
  }
  for (double t : yt) {
    std::snprintf(buf, sizeof(buf),
                  "<line x1=\"%.2f\" y1=\"%.2f\" x2=\"%.2f\" y2=\"%.2f\" stroke=\"#c8c8c8\"/>\n"
                  "<text x=\"%.2f\" y=\"%.2f\" font-size=\"11\" text-anchor=\"end\">%s</text>\n",
                  f.left, f.Y(t), f.right, f.Y(t), f.left - 4, f.Y(t) + 4, Fmt(t).c_str());
    s += buf;
  }
  std::snprintf(buf, sizeof(buf),
                "<rect x=\"%.2f\" y=\"%.2f\" width=\"%.2f\" height=\"%.2f\" fill=\"none\" stroke=\"black\"/>\n",
                f.left, f.top, f.right - f.left, f.bottom - f.top);
  s += buf;
  s += "<text x=\"" + Fmt(f.left) + "\" y=\"25\" font-size=\"16\">" + Escape(options.title) + "</text>\n";
  s += "<text x=\"" + Fmt(0.5 * (f.left + f.right)) + "\" y=\"" + Fmt(options.height - 15) +
       "\" font-size=\"13\" text-anchor=\"middle\">" + Escape(options.x_label) + "</text>\n";
  s += "<text x=\"5\" y=\"" + Fmt(f.top - 8) + "\" font-size=\"12\">" + Escape(options.y_label) + "</text>\n";
  double ly = f.top + 18;
  for (const auto& ser : series) {
    char colour[16];
    std::snprintf(colour, sizeof(colour), "#%02x%02x%02x", ser.r, ser.g, ser.b);
    s += "<polyline fill=\"none\" stroke=\"" + std::string(colour) + "\" stroke-width=\"2\" points=\"";
    for (const auto& p : ser.points) {
      std::snprintf(buf, sizeof(buf), "%.2f,%.2f ", f.X(p.x()), f.Y(p.y()));
      s += buf;
    }
    s += "\"/>\n";
    if (ser.markers)
      for (const auto& p : ser.points) {
        std::snprintf(buf, sizeof(buf), "<circle cx=\"%.2f\" cy=\"%.2f\" r=\"3\" fill=\"%s\"/>\n", f.X(p.x()),
                      f.Y(p.y()), colour);
        s += buf;
      }
    std::snprintf(buf, sizeof(buf),
                  "<line x1=\"%.2f\" y1=\"%.2f\" x2=\"%.2f\" y2=\"%.2f\" stroke=\"%s\" stroke-width=\"2\"/>\n"
                  "<text x=\"%.2f\" y=\"%.2f\" font-size=\"12\">",
                  legend_line_x, ly - 4, legend_line_x + 25, ly - 4, colour, legend_text_x, ly);
    s += buf;
    s += Escape(ser.name) + "</text>\n";
    ly += 18;
  }
  s += "</svg>\n";
  files::WriteFileAtomic(svg.string(), s);
}

}  // namespace rdvo::eval
