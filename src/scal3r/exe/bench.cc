// scal3r bench <name>: benchmarks that print comparable tables, each against a baseline measured
// in the same run.
//
// checkpoint: writes a multi-GB safetensors file (streamed from one reused 64 MiB buffer), then
// loads it memory-mapped and reads one tensor, and compares time and memory with the baseline of
// reading the whole file into RAM.
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/exe/bench_forward.h"
#include "scal3r/exe/bench_loop.h"
#include "scal3r/exe/bench_pgo.h"
#include "scal3r/exe/bench_soak.h"
#include "scal3r/exe/bench_synth.h"
#include "scal3r/exe/command.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace {

double MiB(int64_t bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

int BenchCheckpoint(double size_gib, const std::string& dir, bool keep, const std::string& json) {
  SCAL3R_THROW_CHECK(size_gib > 0.0 && size_gib <= 64.0)
      << "--size-gb must be in (0, 64] (got " << size_gib << ")";
  const std::filesystem::path folder = dir.empty() ? std::filesystem::temp_directory_path() : std::filesystem::path(dir);
  const std::filesystem::path path = folder / "scal3r_bench_checkpoint.safetensors";
  constexpr int64_t kRows = 4096, kCols = 4096;  // 64 MiB of float32 per tensor
  const int64_t tensor_bytes = kRows * kCols * 4;
  const int64_t num_tensors =
      std::max<int64_t>(1, static_cast<int64_t>(size_gib * 1024.0 * 1024.0 * 1024.0 / tensor_bytes + 0.5));

  const int64_t rss_start = CurrentRssBytes();
  double expected_sum = 0.0;
  double write_s = 0.0;
  {
    std::vector<float> buffer(static_cast<size_t>(kRows * kCols));
    for (size_t i = 0; i < buffer.size(); ++i) {
      buffer[i] = static_cast<float>(static_cast<int64_t>(i % 257) - 128) / 64.0f;
      expected_sum += static_cast<double>(buffer[i]);
    }
    TensorView view;
    view.shape = {kRows, kCols};
    view.strides = {kCols, 1};
    view.storage_data = reinterpret_cast<const uint8_t*>(buffer.data());
    view.storage_numel = kRows * kCols;
    std::vector<SafetensorsEntry> entries;
    for (int64_t k = 0; k < num_tensors; ++k) {
      entries.push_back({"blocks." + std::to_string(k) + ".weight", view});
    }
    const Timer timer;
    WriteSafetensors(path, entries, {{"model", "Bench(size_gib=" + std::to_string(size_gib) + ")"}});
    write_s = timer.ElapsedSeconds();
  }
  const int64_t file_bytes = static_cast<int64_t>(std::filesystem::file_size(path));

  // Memory-mapped load, then one tensor read in full.
  const int64_t rss_before_load = CurrentRssBytes();
  Timer timer;
  double mmap_load_s, touch_s, sum;
  int64_t rss_after_load, rss_after_touch, peak_mmap;
  size_t loaded_tensors;
  {
    const Checkpoint checkpoint = LoadCheckpoint(path);
    mmap_load_s = timer.ElapsedSeconds();
    rss_after_load = CurrentRssBytes();
    loaded_tensors = checkpoint.tensors.size();
    timer.Restart();
    sum = checkpoint.tensors.back().view.SumFloat64();
    touch_s = timer.ElapsedSeconds();
    rss_after_touch = CurrentRssBytes();
    peak_mmap = PeakRssBytes();
  }
  SCAL3R_CHECK(loaded_tensors == static_cast<size_t>(num_tensors)) << "tensor count";
  SCAL3R_CHECK(sum == expected_sum) << "sum " << sum << " != " << expected_sum;

  // Baseline: read the whole file into memory.
  timer.Restart();
  int64_t rss_after_read;
  double read_s;
  {
    std::vector<char> bytes(static_cast<size_t>(file_bytes));
    std::ifstream in(path, std::ios::binary);
    in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    SCAL3R_THROW_CHECK(in.good()) << "cannot read back " << path.string();
    read_s = timer.ElapsedSeconds();
    rss_after_read = CurrentRssBytes();
  }
  if (!keep) std::filesystem::remove(path);

  std::printf("scal3r bench checkpoint: %lld tensors of 64 MiB, file %.1f MiB (%s)\n",
              static_cast<long long>(num_tensors), MiB(file_bytes), path.c_str());
  std::printf("  write (streamed)            %8.3f s\n", write_s);
  std::printf("  mmap load (header + views)  %8.4f s   RSS +%8.1f MiB\n", mmap_load_s,
              MiB(rss_after_load - rss_before_load));
  std::printf("  read one 64 MiB tensor      %8.4f s   RSS +%8.1f MiB\n", touch_s,
              MiB(rss_after_touch - rss_after_load));
  std::printf("  baseline: read whole file   %8.3f s   RSS +%8.1f MiB\n", read_s,
              MiB(rss_after_read - rss_before_load));
  std::printf("  peak RSS up to the baseline %8.1f MiB = %.3f x file size (start %.1f MiB)\n",
              MiB(peak_mmap), static_cast<double>(peak_mmap) / static_cast<double>(file_bytes),
              MiB(rss_start));
  std::printf("  ratios: load time mmap/read = %.5f, RSS growth mmap(load+tensor)/read = %.4f\n",
              mmap_load_s / read_s,
              static_cast<double>(rss_after_touch - rss_before_load) /
                  static_cast<double>(std::max<int64_t>(1, rss_after_read - rss_before_load)));
  if (!json.empty()) {
    nlohmann::ordered_json j;
    j["file_bytes"] = file_bytes;
    j["tensors"] = num_tensors;
    j["write_s"] = write_s;
    j["mmap_load_s"] = mmap_load_s;
    j["mmap_rss_growth_bytes"] = rss_after_touch - rss_before_load;
    j["read_whole_file_s"] = read_s;
    j["read_rss_growth_bytes"] = rss_after_read - rss_before_load;
    j["peak_rss_bytes_before_baseline"] = peak_mmap;
    WriteFileAtomically(json, j.dump(2) + "\n");
  }
  return kExitSuccess;
}

}  // namespace

int RunBench(int argc, char** argv) {
  CLI::App app("Benchmarks; figures are reported against a baseline measured in the same run.",
               "scal3r bench");
  app.require_subcommand(1);
  double size_gib = 2.0;
  std::string dir, json;
  bool keep = false;
  CLI::App* checkpoint =
      app.add_subcommand("checkpoint", "Memory-mapped loading of a multi-GB safetensors file");
  checkpoint->add_option("--size-gb", size_gib, "File size in GiB")->capture_default_str();
  checkpoint->add_option("--dir", dir, "Folder for the file (default: the temp folder)");
  checkpoint->add_flag("--keep", keep, "Keep the file");
  checkpoint->add_option("--json", json, "Write the figures as JSON");

  BenchForwardOptions forward_options;
  const int all_cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  forward_options.threads = std::to_string(all_cores);
  CLI::App* forward = app.add_subcommand(
      "forward", "Per-frame time of the CUT3R/Scal3R model (random weights) per configuration");
  forward->add_option("--backbone", forward_options.backbone, "cut3r or stream3r")
      ->check(CLI::IsMember({"cut3r", "stream3r"}))->capture_default_str();
  forward->add_option("--configs", forward_options.configs,
                      "Comma-separated: cut3r tiny, 224-linear, 512-dpt; stream3r tiny, 518 (default: all)")
      ->capture_default_str();
  forward->add_option("--frames", forward_options.frames,
                      "Timed frames per config (default: tiny 20, 224-linear 2, 512-dpt 2), after the warm-up");
  forward->add_option("--warmup", forward_options.warmup, "Untimed frames first")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  forward->add_option("--height", forward_options.height, "Frame height (multiple of the patch size: 16, STream3R 14)");
  forward->add_option("--width", forward_options.width, "Frame width (multiple of the patch size)");
  forward->add_option("--precision", forward_options.precisions,
                      "Comma-separated: fp32, bf16 (oneDNN on the CPU), fp16 (CUDA); e.g. fp32,bf16 side by side")
      ->capture_default_str();
  forward->add_option("--threads", forward_options.threads,
                      "Comma-separated thread counts, e.g. 1,2 for the scaling (default: all cores)")
      ->capture_default_str();
  forward->add_option("--baseline", forward_options.baseline,
                      "untuned: the same run with SCAL3R_TUNING=off in a child process, side by side")
      ->check(CLI::IsMember({"", "untuned"}));
  forward->add_option("--device", forward_options.device, "cpu or cuda")
      ->check(CLI::IsMember({"cpu", "cuda"}))
      ->capture_default_str();
  forward->add_option("--json", forward_options.json, "Write the figures as JSON");

  BenchPgoOptions pgo_options;
  CLI::App* pgo = app.add_subcommand(
      "pgo", "Online pose graph on a KITTI-scale Scal3R-like stream; our solver vs Ceres on g2o graphs");
  pgo->add_option("--gt", pgo_options.gt, "KITTI trajectory the stream is built from")->capture_default_str();
  pgo->add_option("--posegraphs", pgo_options.posegraphs, "Folder of g2o graphs (ours vs Ceres; '' skips)")
      ->capture_default_str();
  pgo->add_option("--write-g2o", pgo_options.write_g2o, "Save the generated stream as g2o");
  pgo->add_option("--stream", pgo_options.stream, "Replay this g2o file through the online optimizer");
  pgo->add_option("--k", pgo_options.k, "Relative-pose edges per frame")->capture_default_str();
  pgo->add_option("--outlier-rate", pgo_options.outlier_rate, "Fraction of gross outliers")->capture_default_str();
  pgo->add_option("--seed", pgo_options.seed, "Random seed")->capture_default_str();
  pgo->add_option("--smoother-every", pgo_options.smoother_every,
                  "The exact-incremental yardstick: the whole graph so far solved to convergence every N frames "
                  "(offline), compared with each pass's online estimates at those frames (0: off)");
  pgo->add_option("--fps", pgo_options.fps, "Also feed the stream at these camera rates by the wall clock "
                  "(comma-separated, e.g. 5,15,30), as the pipeline does between forward passes")
      ->delimiter(',')->check(CLI::PositiveNumber);
  bool no_ceres = false;
  pgo->add_flag("--no-ceres-stream", no_ceres, "Skip solving the stream's graph with ours and Ceres (Huber)");
  pgo->add_option("--max-frames", pgo_options.max_frames, "Only the first N frames of the generated stream (0: all)")
      ->check(CLI::NonNegativeNumber);
  pgo->add_option("--json", pgo_options.json, "Write the figures as JSON");
  pgo->add_flag("--skip-stream", pgo_options.skip_stream, "Only the g2o graphs (ours vs Ceres)");
  pgo->add_option("--robustness", pgo_options.robustness_rates,
                  "Robustness curve: the stream again at these gross-outlier rates (comma-separated, e.g. "
                  "0,0.03,0.1,0.2), each without and with --false-loops wrong loop closures; online and final ATE")
      ->delimiter(',')->check(CLI::Range(0.0, 0.99));
  pgo->add_option("--reject-above", pgo_options.reject_above, "Also finalise each pass with outlier rejection: "
                  "factors whose whitened residual norm is above this are left out and the graph solved again "
                  "(0: off; e.g. 4.74, the 99.9 % chi-square bound of 6 dof)")->check(CLI::NonNegativeNumber);
  pgo->add_option("--false-loops", pgo_options.false_loops, "Wrong loop closures injected in the robustness curve's "
                  "second row per rate (0: none)")->check(CLI::NonNegativeNumber)->capture_default_str();
  BenchLoopOptions loop_options;
  loop_options.threads = all_cores;
  CLI::App* loop = app.add_subcommand(
      "loop", "Loop-closure descriptor time (full size, random weights) and FAISS query latency");
  loop->add_option("--frames", loop_options.frames, "Frames to time")->capture_default_str();
  loop->add_option("--threads", loop_options.threads, "Intra-op threads (default: all cores)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  loop->add_option("--json", loop_options.json, "Write the figures as JSON");
  BenchTrainOptions train_options;
  train_options.threads = all_cores;
  CLI::App* train_cmd = app.add_subcommand(
      "train", "Training steps of the relative-pose tokens (random weights) per configuration");
  train_cmd->add_option("--configs", train_options.configs, "Comma-separated: tiny, 224-linear, 512-dpt")->capture_default_str();
  train_cmd->add_option("--steps", train_options.steps, "Steps per configuration (0: per-config default)");
  train_cmd->add_option("--batch", train_options.batch, "Samples per step (0: per-config default)");
  train_cmd->add_option("--views", train_options.views, "Views per sample")->capture_default_str();
  train_cmd->add_option("--threads", train_options.threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  train_cmd->add_option("--device", train_options.device, "cpu or cuda")->check(CLI::IsMember({"cpu", "cuda"}));
  train_cmd->add_option("--json", train_options.json, "Write the figures as JSON");
  train_cmd->add_option("--world-size", train_options.world_size, "Also run the steps data-parallel in a group of this "
                        "many processes (and alone, in the same run; --threads each, batch per process)")
      ->check(CLI::PositiveNumber);
  train_cmd->add_flag("--dist-worker", train_options.dist_worker, "(internal) one rank of --world-size's group")
      ->group("");
  BenchSynthOptions synth_options;
  CLI::App* synth = app.add_subcommand("synth", "Offscreen rendering of the synthetic worlds (frames/s per size)");
  synth->add_option("--worlds", synth_options.worlds, "Comma-separated: indoor, outdoor")->capture_default_str();
  synth->add_option("--sizes", synth_options.sizes, "Comma-separated WxH")->capture_default_str();
  synth->add_option("--frames", synth_options.frames, "Frames per case (0: 300 small, 60 large)");
  synth->add_option("--json", synth_options.json, "Write the figures as JSON");
  BenchSoakOptions soak_options;
  CLI::App* soak = app.add_subcommand("soak", "A long run (PGO, keyframes, loops) per memory mode, each in its own "
                                      "process: RSS and backend latency per window of frames");
  soak->add_option("--frames", soak_options.frames, "Frames of the rendered sequence")->check(CLI::PositiveNumber)
      ->capture_default_str();
  soak->add_option("--window", soak_options.window, "Frames per window")->check(CLI::PositiveNumber)->capture_default_str();
  soak->add_option("--world", soak_options.world, "indoor or outdoor")->check(CLI::IsMember({"indoor", "outdoor"}))
      ->capture_default_str();
  soak->add_option("--seed", soak_options.seed, "World seed")->capture_default_str();
  soak->add_option("--modes", soak_options.modes, "Comma-separated: bounded (the default run), keep-all "
                   "(--keep-all-state)")->capture_default_str();
  soak->add_option("--weights", soak_options.weights, "Backbone (default: the embedded model, with its loop model)");
  soak->add_option("--loop-weights", soak_options.loop_weights, "Loop model");
  soak->add_option("--precision", soak_options.precision, "fp32 or bf16")->check(CLI::IsMember({"fp32", "bf16"}))
      ->capture_default_str();
  soak->add_option("--threads", soak_options.threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  soak->add_option("--out", soak_options.out, "Keep the runs' folders here (default: a temporary folder, removed)");
  soak->add_option("--json", soak_options.json, "Write the figures as JSON (a windows array per mode)");
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  if (soak->parsed()) return RunGuarded([&] { return BenchSoak(soak_options); });
  if (synth->parsed()) return RunGuarded([&] { return BenchSynth(synth_options); });
  if (loop->parsed()) return RunGuarded([&] { return BenchLoop(loop_options); });
  if (pgo->parsed()) {
    pgo_options.compare_ceres = !no_ceres;
    return RunGuarded([&] { return BenchPgo(pgo_options); });
  }
  if (forward->parsed()) return RunGuarded([&] { return BenchForward(forward_options); });
  if (train_cmd->parsed()) return RunGuarded([&] { return BenchTrain(train_options); });
  return RunGuarded([&] { return BenchCheckpoint(size_gib, dir, keep, json); });
}

}  // namespace scal3r
