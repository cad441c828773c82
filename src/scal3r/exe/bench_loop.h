// scal3r bench loop (see bench_loop.cc).
#pragma once

#include <string>

namespace scal3r {

struct BenchLoopOptions {
  int frames = 5;
  int threads = 1;
  std::string json;
};

int BenchLoop(const BenchLoopOptions& options);

}  // namespace scal3r
