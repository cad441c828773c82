// scal3r bench pgo (see bench_pgo.cc).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace scal3r {

struct BenchPgoOptions {
  std::string gt = "../shared/data/trajectories/KITTI_00_gt.txt";  // KITTI poses for the stream
  std::string posegraphs = "../shared/data/posegraphs";  // g2o graphs run with ours and Ceres
  std::string write_g2o;  // save the generated stream
  std::string stream;     // replay this g2o file instead of generating
  int k = 12;             // relative-pose edges per frame
  double outlier_rate = 0.03;
  int reset_every = 10;   // a duplicated view with an identity edge every this many frames
  double loop_distance = 5.0;
  int loop_min_gap = 200;
  int loop_every = 10;    // at most one loop edge per this many frames
  uint32_t seed = 7;
  // > 0: the exact-incremental yardstick, the whole graph so far solved to convergence at every
  // this many frames (offline, after the timed streams' generation, apart from them).
  int smoother_every = 0;
  std::vector<double> fps;  // also run the stream paced at these frame rates (wall clock)
  int max_frames = 0;       // > 0: the generated stream's first frames only
  bool compare_ceres = true;  // also solve the stream's graph (g2o form, Huber) with ours and Ceres
  bool skip_stream = false;  // only the g2o graphs
  // Robustness sweep: the stream again at each of these gross-outlier rates, without and with
  // `false_loops` wrong loop closures injected (unpaced; online and final ATE per row).
  std::vector<double> robustness_rates;
  // > 0: every pass also finalises a copy of its graph with outlier rejection above this whitened
  // residual norm (PoseGraphOptimizerOptions::reject_above) and reports its ATE.
  double reject_above = 0.0;
  int false_loops = 5;
  std::string json;
};

int BenchPgo(const BenchPgoOptions& options);

}  // namespace scal3r
