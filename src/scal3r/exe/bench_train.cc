// scal3r bench train: training steps of the relative-pose tokens (random weights, random targets)
// per configuration, against the inference forward of the same batch measured in the same run.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <map>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/dist/process_group.h"
#include "scal3r/exe/bench_forward.h"
#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/trainer.h"
#include "scal3r/train/training_run.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/net_util.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

namespace {

// `bench train --world-size N`: the steps run by a group of 1 and of N processes of this binary
// (each with --threads threads), started with torchrun's environment on 127.0.0.1; rank 0 of each
// writes its figures as JSON, read back here into one table.
int BenchTrainGroups(const BenchTrainOptions& options) {
  const std::filesystem::path tmp = std::filesystem::temp_directory_path() / ("scal3r-bench-train-" + std::to_string(::getpid()));
  std::filesystem::create_directories(tmp);
  std::printf("scal3r bench train --world-size %d: device %s, %d thread(s) per process, %d views per sample, batch per "
              "process; data-parallel over c10d (gloo) on 127.0.0.1\n",
              options.world_size, options.device.c_str(), options.threads, options.views);
  std::map<int, nlohmann::json> by_world;
  for (const int world : {1, options.world_size}) {
    const int port = FreeLoopbackPort();
    std::vector<int> pids;
    for (int rank = 0; rank < world; ++rank) {
      std::vector<std::string> args = {"scal3r", "bench", "train", "--dist-worker", "--configs", options.configs,
                                       "--steps", std::to_string(options.steps), "--batch", std::to_string(options.batch),
                                       "--views", std::to_string(options.views), "--threads", std::to_string(options.threads),
                                       "--device", options.device, "--json",
                                       (tmp / ("world" + std::to_string(world) + ".json")).string()};
      const std::vector<std::string> env = {"RANK=" + std::to_string(rank), "WORLD_SIZE=" + std::to_string(world),
                                            "LOCAL_RANK=" + std::to_string(rank), "MASTER_ADDR=127.0.0.1",
                                            "MASTER_PORT=" + std::to_string(port)};
      pids.push_back(SpawnSelf(args, env, "a rank of bench train"));
    }
    bool ok = true;
    for (const int pid : pids) ok = WaitForChild(pid) == 0 && ok;
    SCAL3R_THROW_CHECK(ok) << "a rank of the " << world << "-process group failed (its messages are above)";
    by_world[world] = nlohmann::json::parse(ReadFileToString(tmp / ("world" + std::to_string(world) + ".json")));
  }
  std::filesystem::remove_all(tmp);
  std::printf("\n%-11s %9s %7s %12s %11s %14s %11s %9s\n", "config", "processes", "batch", "global_batch", "step_ms",
              "allreduce_ms", "samples/s", "speed-up");
  nlohmann::ordered_json json;
  json["device"] = options.device;
  json["threads_per_process"] = options.threads;
  for (const std::string& name : SplitString(options.configs, ',')) {
    const double base = by_world[1]["configs"][name]["samples_per_s"].get<double>();
    for (const int world : {1, options.world_size}) {
      const nlohmann::json& c = by_world[world]["configs"][name];
      const double sps = c["samples_per_s"].get<double>();
      std::printf("%-11s %9d %7d %12d %11.1f %14.2f %11.3f %8.2fx\n", name.c_str(), world, c["batch"].get<int>(),
                  c["global_batch"].get<int>(), c["train_step_ms"].get<double>(), c["allreduce_ms_per_step"].get<double>(),
                  sps, sps / base);
      json["configs"][name][std::to_string(world)] = c;
    }
  }
  std::printf("(samples/s of the whole group; allreduce_ms: averaging the trainable tensors' gradients in 25 MiB buckets, "
              "including the wait for the slower rank; speed-up against the 1-process run in this call)\n");
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace

int BenchTrain(const BenchTrainOptions& options) {
  if (options.world_size > 1 && !options.dist_worker) return BenchTrainGroups(options);
  const torch::Device device(options.device);
  nn::SetComputeThreads(options.threads);
  // One rank of a group (BenchTrainGroups): the process group from torchrun's environment.
  std::unique_ptr<dist::ProcessGroup> group;
  if (options.dist_worker) {
    dist::DistOptions d;
    dist::ReadDistEnvironment(&d);
    d.timeout_s = 600.0;
    if (d.enabled()) group = dist::ProcessGroup::Create(d, device);
  }
  // Rank 0 writes the JSON; the table is printed by a process on its own (a group's parent prints one).
  const bool lead = group == nullptr || group->rank() == 0;
  const int world = group == nullptr ? 1 : group->world_size();
  const bool print = !options.dist_worker;
  if (print) {
    std::printf("scal3r bench train: device %s, %d threads, %d views per sample%s\n", options.device.c_str(),
                options.threads, options.views,
                world > 1 ? (", rank 0 of " + std::to_string(world) + " processes").c_str() : "");
  }
  if (print) std::printf("%-11s %9s %5s %9s %11s %11s %9s %11s %9s\n", "config", "frame", "batch", "trainable", "infer_ms",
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
    if (group != nullptr) {
      std::vector<torch::Tensor> tensors;
      for (const auto& [n, p] : trainer.trainable()) tensors.push_back(p);
      group->Broadcast(tensors);
      trainer.set_gradient_hook([&group](const train::NamedTensors& t) {
        std::vector<torch::Tensor> grads;
        for (const auto& [n, p] : t) {
          if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
          grads.push_back(p.grad());
        }
        return group->AllReduceMean(grads);
      });
    }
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
    double step_s = 0.0, reduce_s = 0.0;
    for (int s = 0; s < steps; ++s) {
      Timer t;
      const train::StepStats st = trainer.Step(images, targets, 1.0);
      if (s > 0 || steps == 1) {
        step_s += t.ElapsedSeconds();
        reduce_s += st.reduce_s;
      }
    }
    step_s /= std::max(1, steps - 1);
    reduce_s /= std::max(1, steps - 1);
    const int global = B * world;
    const double peak = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
    char frame[32];
    std::snprintf(frame, sizeof(frame), "%lldx%lld", static_cast<long long>(H), static_cast<long long>(W));
    if (print) {
      std::printf("%-11s %9s %5d %9lld %11.1f %11.1f %9.2f %11.3f %9.0f\n", name.c_str(), frame, B,
                  static_cast<long long>(trainable), 1e3 * infer_s, 1e3 * step_s, step_s / infer_s, global / step_s, peak);
    }
    json["configs"][name] = {{"frame_hw", {H, W}}, {"batch", B}, {"global_batch", global}, {"views", options.views},
                             {"trainable", trainable}, {"inference_forward_ms", 1e3 * infer_s},
                             {"train_step_ms", 1e3 * step_s}, {"allreduce_ms_per_step", 1e3 * reduce_s},
                             {"step_over_inference", step_s / infer_s}, {"samples_per_s", global / step_s},
                             {"peak_rss_mib", peak}};
  }
  if (group != nullptr) group->Finish();
  if (!lead) return 0;
  if (print) std::printf("(step: forward + loss + backward + clipping + AdamW; infer: the same forward without autograd; "
              "peak_MiB is the process peak so far)\n");
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
