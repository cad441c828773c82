// Static SVG line plots for the run report (no JavaScript needed to see them).
#pragma once

#include <string>
#include <vector>

namespace scal3r {

struct SvgSeries {
  std::string name;
  std::string color;             // CSS colour
  std::vector<double> x, y;      // same length; non-finite points break the line
  bool markers_only = false;     // dots instead of a line (keyframes, loops)
  double marker_radius = 2.5;
};

struct SvgPlotOptions {
  std::string title, x_label, y_label;
  int width = 560, height = 360;
  bool equal_aspect = false;  // same scale on both axes (trajectories)
};

// One plot with axes, ticks, a legend and every series; "" when no series has a finite point.
std::string SvgLinePlot(const std::vector<SvgSeries>& series, const SvgPlotOptions& options);

// Escapes &, <, >, " for HTML text and attributes.
std::string HtmlEscape(const std::string& text);

}  // namespace scal3r
