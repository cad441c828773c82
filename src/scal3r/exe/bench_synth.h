// scal3r bench synth (see bench_synth.cc).
#pragma once

#include <string>

namespace scal3r {

struct BenchSynthOptions {
  std::string worlds = "indoor,outdoor";
  std::string sizes = "128x96,512x384";
  int frames = 0;  // per case; 0: 300 below 200k pixels, else 60
  std::string json;
};

int BenchSynth(const BenchSynthOptions& options);

}  // namespace scal3r
