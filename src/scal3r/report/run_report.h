// `scal3r report`: one self-contained HTML file for a run folder, readable offline (copy it from a
// headless server to a laptop). Static SVG plots (trajectory top and side views, against the
// ground truth when given, Sim(3)-aligned as `scal3r eval` does; ATE along the sequence; per-view
// latency per component with median / p99; memory over time; keyframes and accepted loop
// closures marked), the run's summary and options, and an interactive 3-D viewer (orbit, zoom,
// pan) of the fused point cloud with the keyframes' camera frusta and the trajectory, drawn with
// three.js embedded at build time (Debian's libjs-three; without it the report keeps its plots and
// says so). Nothing is fetched when the page opens.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include "scal3r/io/trajectory_io.h"

namespace scal3r {

struct ReportOptions {
  std::filesystem::path run_dir;
  std::filesystem::path out;          // default: run_dir / "report.html"
  std::filesystem::path ground_truth;  // optional
  TrajectoryFormat ground_truth_format = TrajectoryFormat::kTum;
  double max_time_diff_s = 0.01;      // timestamp association (tum)
  int64_t max_viewer_points = 1000000;  // the cloud is subsampled evenly to at most this many

  bool Check() const;
};

struct ReportSummary {
  std::filesystem::path path;
  int64_t points = 0;         // in points.ply
  int64_t viewer_points = 0;  // embedded in the page
  bool viewer = false;        // three.js embedded (the build found it)
  std::optional<double> ate_rmse;  // with ground truth
  int64_t bytes = 0;
};

// Whether this build embeds three.js (libjs-three was found when it was configured).
bool ReportHasViewer();

// Throws scal3r::Error naming the file for a run folder without run.json or trajectory.tum, an
// unreadable point cloud or ground truth. The page is written atomically.
ReportSummary WriteRunReport(const ReportOptions& options);

}  // namespace scal3r
