// scal3r bench loop: loop-closure costs at full size: the DINOv2-B/14 + SALAD descriptor per frame
// (random weights, 336x336 input) and FAISS query latency with 1k and 10k keyframes indexed.
#include <algorithm>
#include <cstdio>
#include <random>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/exe/bench_loop.h"
#include "scal3r/mapping/place_index.h"
#include "scal3r/nn/loop_descriptor.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {

int BenchLoop(const BenchLoopOptions& options) {
  nn::SetComputeThreads(options.threads);
  torch::manual_seed(0);
  nlohmann::ordered_json json;
  // Descriptor.
  nn::LoopDescriptorModel model{nn::Dinov2Options(), nn::SaladOptions()};
  model->eval();
  const torch::Tensor image = torch::rand({1, 3, 384, 512}) * 2 - 1;
  std::vector<double> ms;
  int64_t dim = 0;
  {
    c10::InferenceMode guard;
    for (int f = 0; f < options.frames + 1; ++f) {
      const Timer timer;
      const torch::Tensor d = model(image, 336).descriptor;
      const double t = 1e3 * timer.ElapsedSeconds();
      dim = d.size(1);
      if (f > 0) ms.push_back(t);  // the first is a warm-up
    }
  }
  std::sort(ms.begin(), ms.end());
  const double descriptor_ms = ms[ms.size() / 2];
  std::printf("scal3r bench loop: %d threads\n", options.threads);
  std::printf("  descriptor (DINOv2-B/14 + SALAD, 336x336, %lld-d): median %.1f ms/frame over %d frames\n",
              static_cast<long long>(dim), descriptor_ms, options.frames);
  json["descriptor_dim"] = dim;
  json["descriptor_ms_median"] = descriptor_ms;
  // Index queries.
  std::mt19937 rng(1);
  std::normal_distribution<float> normal;
  const auto random_unit = [&] {
    Eigen::VectorXf v(dim);
    for (int64_t i = 0; i < dim; ++i) v(i) = normal(rng);
    return Eigen::VectorXf(v.normalized());
  };
  for (const int n : {1000, 10000}) {
    PlaceIndexOptions index_options;
    index_options.dimension = dim;
    auto index = PlaceIndex::Create(index_options);
    for (int i = 0; i < n; ++i) index->Add(i, random_unit());
    std::vector<double> q;
    for (int k = 0; k < 50; ++k) {
      const Eigen::VectorXf v = random_unit();
      const Timer timer;
      const auto matches = index->Query(v, 20);
      q.push_back(1e3 * timer.ElapsedSeconds());
      (void)matches;
    }
    std::sort(q.begin(), q.end());
    std::printf("  query top-20 among %5d keyframes: median %.3f ms, max %.3f ms\n", n, q[q.size() / 2], q.back());
    json["query_ms_median_" + std::to_string(n)] = q[q.size() / 2];
  }
  json["peak_rss_mib"] = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
