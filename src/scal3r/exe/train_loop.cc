// scal3r train-loop: the loop-closure place descriptor (DINOv2 ViT + SALAD) from scratch on
// synthetic places, with SALAD's multi-similarity loss and miner (train/loop_training.h).
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/loop_training.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

int RunTrainLoop(int argc, char** argv) {
  CLI::App app("Train the loop-closure descriptor (DINOv2 ViT + SALAD) from scratch on TartanAir folders with depth "
               "(scal3r synth --layout tartanair): places are frames that see each other's 3-D points; SALAD's "
               "multi-similarity loss and miner; recall@1/@5 on --val-data revisits against two baselines.",
               "scal3r train-loop");
  train::LoopTrainingRunOptions o;
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  double max_minutes = 0.0;
  int log_every = 10;
  app.add_option("--data", o.data, "TartanAir folders with depth (every sequence below them is used)");
  app.add_option("--val-data", o.val_data, "Held-out folders: recall on their revisits, and the similarity "
                 "threshold stored in the model");
  app.add_option("--model", o.model, "Preset, from scratch (" + JoinStrings(train::LoopPresetNames(), ", ") + ")")
      ->capture_default_str();
  app.add_option("--init", o.init, "Start from a model.safetensors of this command instead");
  app.add_option("--out", o.out, "Output folder (model.safetensors, checkpoint.safetensors, log.jsonl, train.json, "
                 "eval.json)")->required();
  app.add_flag("--resume", o.resume, "Continue from OUT/checkpoint.safetensors");
  app.add_flag("--eval-only", o.eval_only, "Only score --init on --val-data (OUT/eval.json)");
  app.add_option("--steps", o.steps, "Steps (LR schedule length)")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--places", o.places, "Places per batch")->check(CLI::Range(2, 100000))->capture_default_str();
  app.add_option("--images-per-place", o.images_per_place, "Images per place")->check(CLI::Range(2, 64))
      ->capture_default_str();
  app.add_option("--lr", o.lr, "Peak learning rate")->capture_default_str();
  app.add_option("--min-lr", o.min_lr, "Final learning rate of the cosine")->capture_default_str();
  app.add_option("--warmup-steps", o.warmup_steps, "Linear warm-up steps")->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--weight-decay", o.weight_decay, "AdamW weight decay (matrices)")->capture_default_str();
  app.add_option("--frame-stride", o.overlap.frame_stride, "Every n-th frame of a sequence is a place image")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--positive-overlap", o.labels.positive_overlap, "Same place: mutual overlap at least this")
      ->capture_default_str();
  app.add_option("--negative-overlap", o.labels.negative_overlap, "Different places: overlap below this")
      ->capture_default_str();
  app.add_option("--val-gap", o.recall.temporal_gap, "Recall: the database of a query ends this many frames before it")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--eval-every", o.eval_every, "Steps between recall evaluations (0: before and after only)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--save-every", o.save_every, "Steps between checkpoints")->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--max-minutes", max_minutes, "Stop and save after this many minutes (0: no limit); --resume continues")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o.seed, "Seed of the initialisation, sampling and augmentation")->capture_default_str();
  app.add_option("--log-every", log_every, "Print every n-th step")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--threads", threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  o.max_seconds = max_minutes * 60.0;
  nn::SetComputeThreads(threads);
  return RunGuarded([&] {
    SCAL3R_THROW_CHECK(o.eval_only || !o.data.empty()) << "--data is required (unless --eval-only)";
    SCAL3R_THROW_CHECK(!o.eval_only || (!o.init.empty() && !o.val_data.empty()))
        << "--eval-only needs --init and --val-data";
    const auto start = std::chrono::steady_clock::now();
    const train::LoopTrainingSummary s = train::RunLoopTraining(
        o,
        [&](const train::LoopStepReport& r) {
          if (r.step % log_every != 0 && r.step != r.steps) return;
          const double rate = r.images_per_s / (o.places * o.images_per_place);  // steps/s
          const double eta = rate > 0 ? (r.steps - r.step) / rate : 0.0;
          std::fprintf(stderr, "[scal3r train-loop] step %lld/%lld  loss %.5f  lr %.3g  |g| %.3g  mined +%lld/-%lld  "
                       "%.1f images/s  ETA %.0f s\n",
                       static_cast<long long>(r.step), static_cast<long long>(r.steps), r.loss, r.lr, r.grad_norm,
                       static_cast<long long>(r.pairs.mined_positive), static_cast<long long>(r.pairs.mined_negative),
                       r.images_per_s, eta);
        },
        [](const std::string& m) { std::fprintf(stderr, "[scal3r train-loop] %s\n", m.c_str()); });
    const auto line = [](const char* name, const train::PlaceRecallResult& r) {
      std::printf("  %s: recall@1 %.3f  @5 %.3f  (mean tokens %.3f / %.3f, thumbnail %.3f / %.3f; %lld queries), "
                  "threshold %.3f (precision %.3f, recall %.3f)\n",
                  name, r.salad.recall1, r.salad.recall5, r.mean_tokens.recall1, r.mean_tokens.recall5,
                  r.thumbnail.recall1, r.thumbnail.recall5, static_cast<long long>(r.salad.queries), r.threshold,
                  r.threshold_precision, r.threshold_recall);
    };
    if (o.eval_only) {
      std::printf("scal3r train-loop --eval-only:\n");
      line("model", s.final);
      std::printf("  written: %s\n", (o.out / "eval.json").string().c_str());
      return kExitSuccess;
    }
    std::printf("scal3r train-loop: %lld steps (%lld this run), %.1f images/s, %.1f s\n",
                static_cast<long long>(s.steps), static_cast<long long>(s.steps_this_run), s.images_per_s,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    if (!o.val_data.empty()) {
      line("before", s.initial);
      line("after", s.final);
    }
    std::printf("  outputs in %s: model.safetensors (scal3r run --loop-weights), checkpoint.safetensors (resume), "
                "log.jsonl, train.json%s\n", o.out.string().c_str(), o.val_data.empty() ? "" : ", eval.json");
    return kExitSuccess;
  });
}

}  // namespace scal3r
