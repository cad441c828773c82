// scal3r report RUN_DIR: the run's self-contained HTML report (report/run_report.h).
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>

#include "scal3r/exe/command.h"
#include "scal3r/report/run_report.h"

namespace scal3r {

int RunReport(int argc, char** argv) {
  CLI::App app("Write RUN_DIR/report.html: trajectory, accuracy, latency and memory plots and a 3-D viewer of the "
               "point cloud, in one file that opens offline.",
               "scal3r report");
  ReportOptions o;
  std::string format = "tum";
  app.add_option("run_dir", o.run_dir, "Output folder of scal3r run")->required();
  app.add_option("--gt", o.ground_truth, "Ground-truth trajectory (Sim(3)-aligned as scal3r eval does)");
  app.add_option("--format", format, "Ground truth format: tum (by timestamp) or kitti (by line)")
      ->check(CLI::IsMember({"tum", "kitti"}))
      ->capture_default_str();
  app.add_option("--out", o.out, "The page (default: RUN_DIR/report.html)");
  app.add_option("--max-points", o.max_viewer_points, "Points embedded in the viewer (the cloud is subsampled evenly)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--t-max-diff", o.max_time_diff_s, "Timestamp association tolerance (s)")->capture_default_str();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    o.ground_truth_format = TrajectoryFormatFromString(format);
    const ReportSummary s = WriteRunReport(o);
    std::printf("scal3r report: %s (%.1f MB; %lld of %lld points in the viewer%s)%s\n", s.path.string().c_str(),
                s.bytes / 1e6, static_cast<long long>(s.viewer_points), static_cast<long long>(s.points),
                s.viewer ? "" : "; static plots only: this build has no three.js",
                s.ate_rmse ? (", ATE " + std::to_string(*s.ate_rmse) + " m").c_str() : "");
    return kExitSuccess;
  });
}

}  // namespace scal3r
