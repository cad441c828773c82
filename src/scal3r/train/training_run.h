// `scal3r train`: the whole fine-tuning run over TartanAir folders — model from the initial
// checkpoint (a Scal3R-CUT3R one, or a plain CUT3R one that gets freshly initialised
// relative-pose tensors), the seeded loader, the trainer, progress, atomic checkpoints with resume,
// and a merged model file that `scal3r run` loads directly.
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

#include "scal3r/train/tartanair_dataset.h"
#include "scal3r/train/trainer.h"

namespace scal3r {
namespace train {

struct TrainingRunOptions {
  DatasetOptions data;
  LoaderOptions loader;
  OptimizerOptions optimizer;
  std::filesystem::path init;  // initial checkpoint (.pth or .safetensors)
  std::filesystem::path out;
  bool resume = false;         // continue from out/checkpoint.safetensors
  int64_t max_steps = 0;       // stop after this many steps in total (0: all epochs)
  int64_t save_every = 0;      // steps between checkpoints (0: once per epoch)
  std::string device = "cpu";
  bool bf16_autocast = false;  // CUDA only: the decoder in bfloat16 autocast (the reference's bf16-mixed)
  bool Check() const;
};

struct TrainingRunSummary {
  int64_t steps = 0;           // total steps done (including resumed ones)
  int64_t steps_this_run = 0;
  double initial_eval_loss = 0.0, final_eval_loss = 0.0;
  double samples_per_s = 0.0;
  double seconds = 0.0;
};

// Adds "+relative_pose" to the output_mode of a CUT3R model string (unchanged when present).
std::string WithRelativePose(const std::string& model_string);

struct StepReport {
  int64_t epoch = 0, iteration = 0, step = 0;
  StepStats stats;
  double samples_per_s = 0.0;
};

// Throws scal3r::Error for bad data (no sequence, missing depth, unreadable file, pose count
// mismatch: the message names the file), a missing initial checkpoint, or --resume without a
// checkpoint. What was saved before an error stays valid.
TrainingRunSummary RunTraining(const TrainingRunOptions& options,
                               const std::function<void(const StepReport&)>& progress = nullptr);

}  // namespace train
}  // namespace scal3r
