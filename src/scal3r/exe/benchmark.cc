// scal3r benchmark: the paper's evaluation protocol on one dataset (see pipeline/benchmark.h), and
// `scal3r benchmark merge` to join shards.
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include "scal3r/dist/dist_options.h"
#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/pipeline/benchmark.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

int RunBenchmarkMerge(int argc, char** argv) {
  CLI::App app("Join the output folders of shards of one benchmark (scal3r benchmark --shard I/N) into one table, "
               "identical to an unsharded run's.",
               "scal3r benchmark merge");
  std::vector<std::filesystem::path> shards;
  std::filesystem::path out;
  app.add_option("shards", shards, "Output folders of the shards")->required();
  app.add_option("--out", out, "New output folder for the merged benchmark")->required();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    MergeBenchmarks(shards, out);
    std::printf("%s", ReadFileToString(out / "results.md").c_str());
    std::printf("scal3r benchmark merge: %zu shards -> %s (results.md, results.csv, results.json)\n", shards.size(),
                out.string().c_str());
    return kExitSuccess;
  });
}

}  // namespace

int RunBenchmarkCommand(int argc, char** argv) {
  if (argc >= 2 && std::strcmp(argv[1], "merge") == 0) return RunBenchmarkMerge(argc - 1, argv + 1);
  CLI::App app("The paper's evaluation protocol on KITTI, vKITTI 2, Sintel, TUM-dynamics, ScanNet or 7-Scenes: every "
               "sequence run with the dataset's preset and scored as the reference scores it (ATE, RPE; 7-Scenes also "
               "the fused cloud's accuracy, completeness and normal consistency). Resumable (--resume) and sharded "
               "(--shard I/N, then `scal3r benchmark merge`).",
               "scal3r benchmark");
  BenchmarkOptions o;
  std::string dataset, shard = "0/1";
  std::vector<std::string> variants = {"scal3r"};
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  bool no_loop_closure = false;
  app.add_option("--dataset", dataset, "kitti, vkitti, sintel, tum, scannet, 7scenes")
      ->required()
      ->check(CLI::IsMember({"kitti", "vkitti", "sintel", "tum", "scannet", "7scenes"}));
  app.add_option("--root", o.root, "The dataset's folder, in the layout the reference reads (README: Reproducing the "
                 "paper)")->required();
  app.add_option("--weights", o.weights, "Scal3R checkpoint (default: the embedded demonstration model, trained on "
                 "synthetic worlds only)");
  app.add_option("--loop-weights", o.loop_weights, "Loop-descriptor model: loop closure on KITTI with the reference's "
                 "per-sequence thresholds and gaps (default with the embedded model: its loop model)");
  app.add_option("--loop-backbone", o.loop_backbone, "dinov2_vitb14_pretrain.pth, if the loop weights lack the backbone");
  app.add_flag("--no-loop-closure", no_loop_closure, "No loop closure on KITTI");
  app.add_flag("--loop-threshold-from-model", o.loop_threshold_from_model, "KITTI: the loop model's calibrated "
               "threshold instead of the reference's per-sequence ones (which are tuned for DINOv2-SALAD)");
  app.add_option("--sequences", o.sequences, "Only these sequences (comma-separated; default: all)")->delimiter(',');
  app.add_option("--variant", variants, "scal3r (PGO, loops on KITTI), chain (--skip-pgo), global-anchor "
                 "(--no-relative-pose); comma-separated, side by side")
      ->delimiter(',')
      ->check(CLI::IsMember({"scal3r", "chain", "global-anchor"}))
      ->capture_default_str();
  app.add_option("--out", o.out, "Output folder")->capture_default_str();
  app.add_option("--shard", shard, "Run shard I of N (0 <= I < N): the sequences at positions I, I+N, ...")
      ->capture_default_str();
  app.add_flag("--resume", o.resume, "Continue the benchmark in --out: sequences with a metrics.json are skipped");
  app.add_flag("--report", o.report, "Also write each run's report.html against its ground truth (linked from "
               "results.md)");
  app.add_option("--stride", o.stride, "Every n-th frame of each sequence")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--max-frames", o.max_frames, "At most n frames per sequence (0: all; default: 300 on 7-Scenes, else "
                 "all)")->check(CLI::NonNegativeNumber);
  app.add_option("--size", o.size, "Preprocessing long side (default: the model's)")->check(CLI::NonNegativeNumber);
  app.add_option("--device", o.device, "cpu or cuda")->check(CLI::IsMember({"cpu", "cuda"}))->capture_default_str();
  app.add_option("--precision", o.precision, "Backbone compute precision: fp32, bf16, fp16 (CUDA)")
      ->check(CLI::IsMember({"fp32", "bf16", "fp16"}))
      ->capture_default_str();
  app.add_option("--threads", threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  // Several processes sharing the sequences: torchrun's environment, or the same as flags.
  if (const auto code = AddDistOptions(app, &o.dist)) return *code;
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    o.dataset = BenchmarkDatasetFromString(dataset);
    int index = 0, count = 0;
    char tail = 0;
    SCAL3R_THROW_CHECK(std::sscanf(shard.c_str(), "%d/%d%c", &index, &count, &tail) == 2 && count >= 1 && index >= 0 &&
                       index < count)
        << "--shard: expected I/N with 0 <= I < N (got '" << shard << "')";
    o.shard_index = index;
    o.shard_count = count;
    o.variants.clear();
    for (const std::string& v : variants) o.variants.push_back(BenchmarkVariantFromString(v));
    if (app.get_option("--max-frames")->count() == 0) o.max_frames = -1;
    const bool embedded = o.weights.empty();
    if (embedded) {
      o.weights = FindModelFile(kEmbeddedModelFile);
      spdlog::info("weights: the embedded demonstration model {} (trained on synthetic worlds only)", o.weights.string());
      if (o.loop_weights.empty() && o.dataset == BenchmarkDataset::kKitti) {
        o.loop_weights = TryFindModelFile(kEmbeddedLoopModelFile).value_or(std::filesystem::path());
      }
    }
    if (no_loop_closure) o.loop_weights.clear();
    nn::SetComputeThreads(threads);
    InstallInterruptHandler();
    ProgressLine line("scal3r benchmark", 20);  // off a terminal: a line every 20 frames
    std::string current;
    const BenchmarkSummary s = RunBenchmark(o, [&](int64_t done, int64_t total, const std::string& what) {
      if (what != current) {
        current = what;
        spdlog::info("running {}", what);
      }
      line.Update(done, total);
    });
    const bool lead = o.dist.rank == 0;  // rank 0 of a group writes the results
    if (lead) std::printf("%s", ReadFileToString(o.out / "results.md").c_str());
    if (s.interrupted) {
      std::printf("scal3r benchmark: interrupted; the same command with --resume continues\n");
      return 130;
    }
    if (!lead) {
      std::printf("scal3r benchmark: rank %d of %d: %d runs, %lld frames in %.1f s (rank 0 writes the results)\n",
                  o.dist.rank, o.dist.world_size, s.ran, static_cast<long long>(s.frames), s.seconds);
      return kExitSuccess;
    }
    std::printf("scal3r benchmark: %d sequences (%d runs, %d done before), %lld frames in %.1f s\n"
                "  results in %s: results.md, results.csv, results.json; per sequence sequences/<name>/<variant>/\n",
                s.sequences, s.ran, s.skipped, static_cast<long long>(s.frames), s.seconds, o.out.string().c_str());
    return kExitSuccess;
  });
}

}  // namespace scal3r
