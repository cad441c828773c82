// `scal3r benchmark`: the paper's evaluation protocol (scal3r-cut3r.md section 6; CUT3R's
// eval/mv_recon for 7-Scenes) on one dataset, resumable and sharded.
//
// Per sequence and variant it runs `scal3r run` with the dataset's preset (pipeline/reconstruction.h,
// ApplyReconstructionPreset; on KITTI the reference's loop-closure threshold and gap per sequence)
// on the frames of io/benchmark_datasets.h, and scores the trajectory as the reference's
// evo_utils.py does: estimate timestamps = the TUM frame stems or 0, 1, ..., replaced by the ground
// truth's when the counts are equal, evo's association (0.01 s); ATE = RMSE of the translation
// APE after Umeyama Sim(3); RPE translation / rotation (degrees) = RMSE over every pair one frame
// apart after the same alignment. 7-Scenes also scores the fused cloud (eval/reconstruction_metrics.h)
// as CUT3R does: every frame's points at the pixels with valid ground-truth depth, the scale/shift
// alignment over the whole frames, then only the centre of each frame (CUT3R's 224 x 224 of its
// 512 x 384 input, i.e. the central 7/16 x 7/12 of the frame), ICP (0.1 m), accuracy /
// completeness / normal consistency.
//
// The output folder:
//   benchmark.json                      the settings (a resumed or merged run must match them)
//   sequences/<seq>/<variant>/          the run folder (trajectory.tum, run.json, ...) and
//                                       metrics.json, written last: a sequence is done when it exists
//   results.md, results.csv, results.json  the table over the sequences done: rows = sequences, per
//                                       variant ATE / RPE-t / RPE-r (+ 7-Scenes' cloud metrics), last
//                                       row the arithmetic mean (as run.sh averages). results.json
//                                       holds no timing and no path: two shards merged give the same
//                                       bytes as one unsharded run.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "scal3r/dist/dist_options.h"
#include "scal3r/eval/reconstruction_metrics.h"
#include "scal3r/io/benchmark_datasets.h"
#include "scal3r/pipeline/reconstruction.h"

namespace scal3r {

enum class BenchmarkVariant {
  kScal3r,        // relative poses + online PGO (+ loop closure on KITTI with loop weights), final poses
  kChain,         // the pure chain of relative poses (--skip-pgo)
  kGlobalAnchor,  // the backbone's own absolute poses (--no-relative-pose)
};

// "scal3r", "chain", "global-anchor". Throws scal3r::Error naming the value.
BenchmarkVariant BenchmarkVariantFromString(const std::string& name);
std::string ToString(BenchmarkVariant variant);

// The reference's KITTI loop-closure settings (scal3r-cut3r.md section 4): similarity threshold and
// temporal gap for a sequence, or false for 01, 03, 04, 10 (run without loop closure).
bool KittiLoopSettings(const std::string& sequence, double* threshold, int* gap);

struct SevenScenesScore {
  ReconstructionMetrics metrics;
  double alignment_scale = 1.0;  // of the scale/shift-invariant alignment
  IcpResult icp;
};

// 7-Scenes' cloud score as CUT3R's eval/mv_recon computes it, from a run's per-frame point maps
// (ReconstructionOptions::on_frame_points) and its trajectory.
class SevenScenesCloudScorer {
 public:
  // `sequence` (with its depth maps) must outlive the scorer.
  explicit SevenScenesCloudScorer(const BenchmarkSequence& sequence);
  // Frame map.frame of the sequence: at every network pixel whose nearest original pixel has valid
  // depth, the ground-truth camera point (back-projected with the sequence's intrinsics) and the
  // predicted one, and whether the pixel lies in the scored centre. Throws scal3r::Error for an
  // unreadable depth map or one of another size than the frame.
  void Add(const FramePointMap& map);
  // With one estimated pose per frame (world_from_cam): both clouds in the first camera's frame,
  // the scale/shift alignment over all pixels, then the centre's clouds, ICP (0.1 m) and the
  // metrics. Throws scal3r::Error when no pixel has valid depth or the pose count differs.
  SevenScenesScore Score(const Trajectory& estimate) const;

 private:
  struct Frame {
    std::vector<Eigen::Vector3f> gt_cam, pred_cam;
    std::vector<uint8_t> centre;
  };
  const BenchmarkSequence& s_;
  std::vector<Frame> frames_;
};

struct BenchmarkOptions {
  BenchmarkDataset dataset = BenchmarkDataset::kKitti;
  std::filesystem::path root;     // the dataset's folder (io/benchmark_datasets.h layouts)
  std::filesystem::path weights;  // the backbone checkpoint (a file that exists)
  // Loop-descriptor model: loop closure on KITTI with the reference's per-sequence settings (the
  // reference runs no loop closure on the other benchmarks, so it is not used there).
  std::filesystem::path loop_weights;
  // KITTI with loop weights: the loop model's calibrated threshold instead of the reference's
  // per-sequence ones (tuned for the official DINOv2-SALAD).
  bool loop_threshold_from_model = false;
  std::filesystem::path loop_backbone;  // dinov2_vitb14_pretrain.pth, when the loop weights lack it
  std::vector<std::string> sequences;  // empty: every sequence of the dataset
  std::vector<BenchmarkVariant> variants = {BenchmarkVariant::kScal3r};
  std::filesystem::path out = "scal3r_benchmark";  // the output folder (created)
  // Shard i of n (0 <= i < n): the sequences at positions i, i + n, i + 2n, ... of the selection.
  int shard_index = 0, shard_count = 1;
  // Skip the sequences whose metrics.json exists; without it an output folder holding a benchmark
  // is refused (nothing finished is overwritten).
  bool resume = false;
  // Frame selection per sequence: every stride-th frame, at most max_frames of them (0: all; -1:
  // the dataset's default, the first 300 on 7-Scenes, all elsewhere).
  int stride = 1;
  int max_frames = -1;
  // Also write each run's report.html against its ground truth (report/run_report.h), linked
  // from results.md.
  bool report = false;
  // Passed to every run: the preprocessing's long side (0: the model's), "cpu" or "cuda", the
  // backbone's "fp32", "bf16" or "fp16".
  int size = 0;
  std::string device = "cpu", precision = "fp32";
  // A group of processes (dist.world_size > 1, one process per rank with these options): every
  // rank takes the next unfinished (sequence, variant) from a counter in rank 0's store, so long
  // and short sequences balance; rank 0 owns `out` (benchmark.json, --resume decisions, results)
  // and writes every item's metrics.json into it, also those run on another node into another
  // folder. results.json equals a single process's. Not with shard_count > 1.
  dist::DistOptions dist;

  bool Check() const;
};

struct BenchmarkSummary {
  int sequences = 0;  // of this shard
  int ran = 0;        // sequence-variant runs done now
  int skipped = 0;    // ... found done (--resume)
  int64_t frames = 0;
  double seconds = 0.0;
  // SIGINT / SIGTERM (util/interrupt.h) stopped a run: it is not scored, --resume runs it again.
  bool interrupted = false;
};

// Reads and checks every selected sequence first (a missing ground truth or a count mismatch fails
// before anything runs), then runs them; results.* are rewritten after each sequence and also when
// a later one fails, so finished sequences' results stay. `progress` gets the frames done / total
// over the whole shard and the sequence being run. Throws scal3r::Error for bad input.
BenchmarkSummary RunBenchmark(const BenchmarkOptions& options,
                              const std::function<void(int64_t done, int64_t total, const std::string& what)>&
                                  progress = nullptr);

// Joins the output folders of shards of one benchmark (same settings but the shard) into `out`:
// the sequences' folders are copied and the results written as one unsharded run writes them.
// Throws scal3r::Error when the shards' settings differ, a sequence is in two shards, or `out`
// already holds a benchmark.
void MergeBenchmarks(const std::vector<std::filesystem::path>& shards, const std::filesystem::path& out);

// results.md / .csv / .json of the benchmark in `dir` from its benchmark.json and every finished
// sequence's metrics.json.
void WriteBenchmarkResults(const std::filesystem::path& dir);

}  // namespace scal3r
