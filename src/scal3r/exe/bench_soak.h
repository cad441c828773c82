// scal3r bench soak (see bench_soak.cc).
#pragma once

#include <string>

namespace scal3r {

struct BenchSoakOptions {
  int64_t frames = 100000;
  int64_t window = 10000;  // frames per reported window
  std::string world = "indoor";
  int seed = 4001;
  std::string modes = "bounded,keep-all";
  std::string weights;       // default: the embedded model (and its loop model)
  std::string loop_weights;  // default: the embedded loop model with the embedded model
  std::string precision = "bf16";
  int threads = 0;  // 0: all cores
  std::string out;  // the runs' folders (default: a temporary folder, removed)
  std::string json;
};

int BenchSoak(const BenchSoakOptions& options);

}  // namespace scal3r
