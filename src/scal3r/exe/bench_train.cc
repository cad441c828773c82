// scal3r bench train: training steps of the relative-pose tokens (random weights, random targets)
// per configuration, against the inference forward of the same batch measured in the same run.
#include <cstdio>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/exe/bench_forward.h"
#include "scal3r/train/trainer.h"
#include "scal3r/train/training_run.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

int BenchTrain(const BenchTrainOptions& options) {
  const torch::Device device(options.device);
  torch::set_num_threads(options.threads);
  std::printf("scal3r bench train: device %s, %d threads, %d views per sample\n", options.device.c_str(),
              options.threads, options.views);
  std::printf("%-11s %9s %5s %9s %11s %11s %9s %11s %9s\n", "config", "frame", "batch", "trainable", "infer_ms",
              "step_ms", "step/inf", "samples/s", "peak_MiB");
  nlohmann::ordered_json json;
  json["device"] = options.device;
  json["threads"] = options.threads;
  for (const std::string& name : SplitString(options.configs, ',')) {
    std::string model_string;
    int64_t H = 0, W = 0;
    bool tiny_dpt = false;
    Cut3rBenchModel(name, &model_string, &H, &W, &tiny_dpt);
    const bool tiny = name == "tiny";
    const int steps = options.steps > 0 ? options.steps : (tiny ? 6 : name == "224-linear" ? 3 : 2);
    const int B = options.batch > 0 ? options.batch : (tiny ? 8 : name == "224-linear" ? 2 : 1);
    torch::manual_seed(0);
    nn::Cut3rConfig config = nn::Cut3rConfig::FromModelString(train::WithRelativePose(model_string));
    if (tiny_dpt) {
      config.dpt_layer_dims = {8, 16, 24, 32};
      config.dpt_feature_dim = 16;
      config.dpt_head_dim = 8;
      config.dpt_last_dim = 8;
    }
    nn::Cut3rModel model(config);
    model->to(device);
    train::Trainer trainer(model, train::OptimizerOptions());
    int64_t trainable = 0;
    for (const auto& [n, p] : trainer.trainable()) trainable += p.numel();
    // Random batch: images in [-1, 1], targets a camera moving forward over points in front of it.
    std::vector<torch::Tensor> images;
    std::vector<train::ViewTarget> targets;
    const auto opts = torch::TensorOptions().device(device);
    for (int v = 0; v < options.views; ++v) {
      images.push_back(torch::rand({B, 3, H, W}, opts) * 2 - 1);
      torch::Tensor pose = torch::eye(4, opts).repeat({B, 1, 1});
      pose.select(1, 2).select(1, 3).fill_(0.3 * v);
      torch::Tensor pts = torch::rand({B, H, W, 3}, opts) * 2 - 1;
      pts.select(-1, 2).add_(3.0 + 0.3 * v);
      targets.push_back({pts, torch::ones({B, H, W}, opts.dtype(torch::kBool)), pose});
    }
    // Baseline: the same forward without autograd.
    double infer_s = 0.0;
    for (int k = 0; k < 2; ++k) {
      Timer t;
      {
        torch::NoGradGuard no_grad;
        const auto pred = train::TrainingForward(trainer.model(), images);
        (void)pred.back().relative_poses.sum().item<float>();
      }
      if (k == 1) infer_s = t.ElapsedSeconds();  // the first is a warm-up
    }
    double step_s = 0.0;
    for (int s = 0; s < steps; ++s) {
      Timer t;
      trainer.Step(images, targets, 1.0);
      if (s > 0 || steps == 1) step_s += t.ElapsedSeconds();
    }
    step_s /= std::max(1, steps - 1);
    const double peak = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
    char frame[32];
    std::snprintf(frame, sizeof(frame), "%lldx%lld", static_cast<long long>(H), static_cast<long long>(W));
    std::printf("%-11s %9s %5d %9lld %11.1f %11.1f %9.2f %11.3f %9.0f\n", name.c_str(), frame, B,
                static_cast<long long>(trainable), 1e3 * infer_s, 1e3 * step_s, step_s / infer_s, B / step_s, peak);
    json["configs"][name] = {{"frame_hw", {H, W}}, {"batch", B}, {"views", options.views}, {"trainable", trainable},
                             {"inference_forward_ms", 1e3 * infer_s}, {"train_step_ms", 1e3 * step_s},
                             {"step_over_inference", step_s / infer_s}, {"samples_per_s", B / step_s},
                             {"peak_rss_mib", peak}};
  }
  std::printf("(step: forward + loss + backward + clipping + AdamW; infer: the same forward without autograd; "
              "peak_MiB is the process peak so far)\n");
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
