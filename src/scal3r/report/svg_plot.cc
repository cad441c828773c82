#include "scal3r/report/svg_plot.h"

#include "scal3r/util/string_util.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace scal3r {
namespace {

std::string Num(double v) { return FormatNumber("%.1f", v); }

std::string TickLabel(double v, double step) {
  char buffer[32];
  const int digits = step >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(step)));
  std::snprintf(buffer, sizeof(buffer), "%.*f", std::min(digits, 6), std::abs(v) < step * 1e-6 ? 0.0 : v);
  return buffer;
}

// About 5 "nice" ticks over [lo, hi].
double NiceStep(double span) {
  const double raw = span / 5.0;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double m : {1.0, 2.0, 5.0, 10.0}) {
    if (raw <= m * mag) return m * mag;
  }
  return 10 * mag;
}

}  // namespace

std::string HtmlEscape(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string SvgLinePlot(const std::vector<SvgSeries>& series, const SvgPlotOptions& o) {
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const SvgSeries& s : series) {
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, s.y[i]);
      y1 = std::max(y1, s.y[i]);
    }
  }
  if (!std::isfinite(x0)) return "";
  if (x1 - x0 < 1e-12) { x0 -= 0.5; x1 += 0.5; }
  if (y1 - y0 < 1e-12) { y0 -= 0.5; y1 += 0.5; }
  const double left = 62, right = 14, top = 30, bottom = 44;
  const double pw = o.width - left - right, ph = o.height - top - bottom;
  double sx = pw / (x1 - x0), sy = ph / (y1 - y0);
  if (o.equal_aspect) {
    const double s = std::min(sx, sy);
    const double cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
    sx = sy = s;
    x0 = cx - 0.5 * pw / s;
    x1 = cx + 0.5 * pw / s;
    y0 = cy - 0.5 * ph / s;
    y1 = cy + 0.5 * ph / s;
  }
  auto X = [&](double x) { return left + (x - x0) * sx; };
  auto Y = [&](double y) { return top + ph - (y - y0) * sy; };
  std::string svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"plot\" width=\"" + std::to_string(o.width) +
                    "\" height=\"" + std::to_string(o.height) + "\" viewBox=\"0 0 " + std::to_string(o.width) + " " +
                    std::to_string(o.height) + "\">";
  svg += "<rect x=\"0\" y=\"0\" width=\"100%\" height=\"100%\" fill=\"#fff\"/>";
  svg += "<text x=\"" + Num(left) + "\" y=\"18\" class=\"title\">" + HtmlEscape(o.title) + "</text>";
  // Grid and ticks.
  for (int axis = 0; axis < 2; ++axis) {
    const double lo = axis == 0 ? x0 : y0, hi = axis == 0 ? x1 : y1;
    const double step = NiceStep(hi - lo);
    for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step) {
      if (axis == 0) {
        svg += "<line x1=\"" + Num(X(t)) + "\" y1=\"" + Num(top) + "\" x2=\"" + Num(X(t)) + "\" y2=\"" +
               Num(top + ph) + "\" class=\"grid\"/>";
        svg += "<text x=\"" + Num(X(t)) + "\" y=\"" + Num(top + ph + 14) + "\" class=\"tick\" text-anchor=\"middle\">" +
               TickLabel(t, step) + "</text>";
      } else {
        svg += "<line x1=\"" + Num(left) + "\" y1=\"" + Num(Y(t)) + "\" x2=\"" + Num(left + pw) + "\" y2=\"" +
               Num(Y(t)) + "\" class=\"grid\"/>";
        svg += "<text x=\"" + Num(left - 4) + "\" y=\"" + Num(Y(t) + 4) + "\" class=\"tick\" text-anchor=\"end\">" +
               TickLabel(t, step) + "</text>";
      }
    }
  }
  svg += "<rect x=\"" + Num(left) + "\" y=\"" + Num(top) + "\" width=\"" + Num(pw) + "\" height=\"" + Num(ph) +
         "\" class=\"frame\"/>";
  svg += "<text x=\"" + Num(left + pw / 2) + "\" y=\"" + Num(o.height - 8) + "\" class=\"label\" text-anchor=\"middle\">" +
         HtmlEscape(o.x_label) + "</text>";
  svg += "<text transform=\"translate(14," + Num(top + ph / 2) + ") rotate(-90)\" class=\"label\" text-anchor=\"middle\">" +
         HtmlEscape(o.y_label) + "</text>";
  for (const SvgSeries& s : series) {
    if (s.markers_only) {
      for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
        if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
        svg += "<circle cx=\"" + Num(X(s.x[i])) + "\" cy=\"" + Num(Y(s.y[i])) + "\" r=\"" + Num(s.marker_radius) +
               "\" fill=\"" + s.color + "\"/>";
      }
      continue;
    }
    std::string points;
    auto flush = [&] {
      if (!points.empty()) {
        svg += "<polyline fill=\"none\" stroke=\"" + s.color + "\" stroke-width=\"1.5\" points=\"" + points + "\"/>";
      }
      points.clear();
    };
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        flush();
        continue;
      }
      points += Num(X(s.x[i])) + "," + Num(Y(s.y[i])) + " ";
    }
    flush();
  }
  // Legend.
  double ly = top + 14;
  for (const SvgSeries& s : series) {
    if (s.name.empty()) continue;
    svg += "<rect x=\"" + Num(left + pw - 150) + "\" y=\"" + Num(ly - 9) + "\" width=\"10\" height=\"10\" fill=\"" +
           s.color + "\"/><text x=\"" + Num(left + pw - 135) + "\" y=\"" + Num(ly) + "\" class=\"legend\">" +
           HtmlEscape(s.name) + "</text>";
    ly += 15;
  }
  svg += "</svg>";
  return svg;
}

}  // namespace scal3r
