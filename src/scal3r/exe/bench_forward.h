// scal3r bench forward (see bench_forward.cc).
#pragma once

#include <string>

namespace scal3r {

struct BenchForwardOptions {
  std::string backbone = "cut3r";  // or "stream3r"
  // Comma-separated; empty: cut3r "tiny,224-linear,512-dpt", stream3r "tiny,518".
  std::string configs;
  int frames = 0;      // 0: per-config default (tiny 20, 224-linear 2, 512-dpt 1; stream3r tiny 20, 518 2)
  int64_t height = 0;  // 0: per-config default
  int64_t width = 0;
  int threads = 1;
  std::string device = "cpu";
  std::string json;
};

int BenchForward(const BenchForwardOptions& options);

}  // namespace scal3r
