// `scal3r train`: the whole training run over TartanAir folders (`scal3r synth --layout tartanair`
// writes them) — the model (relative-pose stage: from the initial checkpoint, a Scal3R-CUT3R one or
// a plain CUT3R one that gets freshly initialised relative-pose tensors; backbone stage: from a
// checkpoint, or from scratch from a model string or preset), the seeded loader, the trainer,
// progress, validation on held-out folders, atomic checkpoints with resume, and a merged model
// file that `scal3r run` loads directly.
//
// Files in `out`: checkpoint.safetensors (the trainable tensors, AdamW moments, step, model string
// and resolved options; replaced atomically every save), model.safetensors (the full state dict
// with the trained tensors and the model string: pass it to `scal3r run --weights`), log.jsonl
// (one line per step: epoch, step, loss terms, lr, grad norm, samples/s), train.json (options and
// the loss on a fixed evaluation batch before and after the run).
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include "scal3r/dist/process_group.h"
#include "scal3r/train/tartanair_dataset.h"
#include "scal3r/train/trainer.h"

namespace scal3r {
namespace train {

struct TrainingRunOptions {
  TrainStage stage = TrainStage::kRelativePose;
  DatasetOptions data;
  LoaderOptions loader;
  OptimizerOptions optimizer;
  std::filesystem::path init;  // initial checkpoint (.pth or .safetensors)
  // Backbone stage without `init`: a preset (BackbonePresetNames) or a CUT3R model string, built
  // and initialised from scratch (InitializeFromScratch) with the loader's seed.
  std::string model;
  bool freeze_encoder = false;  // backbone stage: the encoder stays as loaded
  bool metric = false;          // backbone stage: samples are metric (the prediction keeps the GT scale)
  // Validation: fixed batches (seeded, not augmented, the first training resolution) from these
  // folders; without any, batch 0 of epoch 0 of the training data.
  std::vector<std::filesystem::path> val_roots;
  int val_batches = 4;
  int64_t eval_every = 0;      // steps between validations (0: only before and after)
  // Only the validation of `init` (needs val_roots): writes out/eval.json and trains nothing.
  bool eval_only = false;
  std::filesystem::path out;
  bool resume = false;         // continue from out/checkpoint.safetensors
  int64_t max_steps = 0;       // stop after this many steps in total (0: all epochs)
  double max_seconds = 0.0;    // stop (and save) after this much wall time in this run (0: no limit)
  int64_t save_every = 0;      // steps between checkpoints (0: once per epoch)
  std::string device = "cpu";
  bool bf16_autocast = false;  // bfloat16 autocast (nn/precision.h; CUDA: the reference's bf16-mixed)
  // Data-parallel training over dist.world_size processes (one per rank, each with these options):
  // rank 0's initial trainable tensors are broadcast, each rank builds its slice of the global batch
  // of loader.batch_size * world_size samples, gradients are averaged by a bucketed all-reduce before
  // clipping, and only rank 0 validates and writes `out` (--resume: rank 0's checkpoint reaches the
  // others through the group, so `out` need not be shared; --data and --init must exist on every
  // rank). With CUDA each rank uses device cuda:local_rank.
  dist::DistOptions dist;
  int64_t bucket_bytes = 25 << 20;  // of the gradient all-reduce (torch DDP's default bucket)
  bool Check() const;
};

struct EvalResult {
  double loss = 0.0;
  double abs_rel = 0.0, delta1 = 0.0;            // backbone stage only
  double flat_abs_rel = 0.0, flat_delta1 = 0.0;  // the flat-depth baseline (DepthMetrics)
};

struct TrainingRunSummary {
  int64_t steps = 0;           // total steps done (including resumed ones)
  int64_t steps_this_run = 0;
  double initial_eval_loss = 0.0, final_eval_loss = 0.0;
  EvalResult initial_eval, final_eval;
  double samples_per_s = 0.0;  // of the whole group
  double seconds = 0.0;
  double reduce_s_per_step = 0.0;  // the gradient all-reduce (0 in one process)
  int world_size = 1;
  // SIGINT / SIGTERM stopped the run after a step (util/interrupt.h): saved, --resume continues.
  bool interrupted = false;
};

// Adds "+relative_pose" to the output_mode of a CUT3R model string (unchanged when present).
std::string WithRelativePose(const std::string& model_string);

struct StepReport {
  int64_t epoch = 0, iteration = 0, step = 0;
  StepStats stats;  // loss terms: the mean over the ranks
  double samples_per_s = 0.0;  // of the whole group
};

// Throws scal3r::Error for bad data (no sequence, missing depth, unreadable file, pose count
// mismatch: the message names the file), a missing initial checkpoint, or --resume without a
// checkpoint. What was saved before an error stays valid.
TrainingRunSummary RunTraining(const TrainingRunOptions& options,
                               const std::function<void(const StepReport&)>& progress = nullptr);

}  // namespace train
}  // namespace scal3r
