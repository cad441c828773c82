// scal3r train: Scal3R's relative-pose tokens on a frozen backbone (--stage relpose), or a CUT3R
// backbone with CUT3R's own objective, from scratch or a checkpoint (--stage backbone), on
// TartanAir folders (train/training_run.h).
#include <unistd.h>

#include <cstdio>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include "scal3r/dist/dist_options.h"
#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/backbone_training.h"
#include "scal3r/train/training_run.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {

int RunTrain(int argc, char** argv) {
  CLI::App app("Train on TartanAir folders (scal3r synth --layout tartanair writes them): Scal3R's relative-pose "
                "tokens on a frozen CUT3R backbone (--stage relpose), or a CUT3R backbone with CUT3R's own objective "
                "(--stage backbone, from --init or from scratch with --model).", "scal3r train");
  train::TrainingRunOptions o;
  std::string stage = "relpose";
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::string> resolutions;
  bool no_augment = false, no_jitter = false;
  int log_every = 1;
  double max_minutes = 0.0;
  double bucket_mb = 25.0;
  app.add_option("--data", o.data.roots, "TartanAir folders (original layout or preprocess_tartanair.py's); "
                 "every sequence below them is used")->required();
  app.add_option("--stage", stage, "relpose: the relative-pose tokens on a frozen backbone; backbone: every CUT3R "
                 "tensor the image-only objective reaches (full BPTT over the views)")
      ->check(CLI::IsMember({"relpose", "backbone"}))->capture_default_str();
  app.add_option("--init", o.init, "Initial checkpoint: Scal3R-CUT3R, or plain CUT3R (relative-pose tensors are "
                 "then initialised)");
  app.add_option("--model", o.model, "--stage backbone from scratch: a preset (" +
                 JoinStrings(train::BackbonePresetNames(), ", ") + ") or a CUT3R model string");
  app.add_flag("--freeze-encoder", o.freeze_encoder, "--stage backbone: keep the image encoder as loaded (the "
               "reference's later stages)");
  app.add_flag("--metric", o.metric, "--stage backbone: the data is metric (the prediction keeps the GT scale); "
               "default: scale-invariant");
  app.add_option("--val-data", o.val_roots, "Held-out TartanAir folders for validation (loss, and depth AbsRel / "
                 "delta1 for the backbone)");
  app.add_option("--val-batches", o.val_batches, "Validation batches")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_flag("--eval-only", o.eval_only, "Only validate --init (or the --model from scratch) on --val-data: "
               "OUT/eval.json, nothing trained");
  app.add_option("--eval-every", o.eval_every, "Steps between validations (0: before and after only)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--out", o.out, "Output folder (checkpoint.safetensors, model.safetensors, log.jsonl, train.json)")
      ->required();
  app.add_flag("--resume", o.resume, "Continue from OUT/checkpoint.safetensors (--init defaults to OUT/model.safetensors)");
  app.add_option("--epochs", o.optimizer.epochs, "Epochs (LR schedule length)")->capture_default_str();
  app.add_option("--batch", o.loader.batch_size, "Samples per step")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--samples-per-epoch", o.loader.samples_per_epoch, "Samples per epoch")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--lr", o.optimizer.lr, "Peak learning rate")->capture_default_str();
  app.add_option("--min-lr", o.optimizer.min_lr, "Final learning rate of the cosine")->capture_default_str();
  app.add_option("--warmup-epochs", o.optimizer.warmup_epochs, "Linear warm-up epochs")->capture_default_str();
  app.add_option("--weight-decay", o.optimizer.weight_decay, "AdamW weight decay (matrices and the token)")
      ->capture_default_str();
  app.add_option("--clip-grad", o.optimizer.clip_grad_norm, "Gradient-norm clip (0: off)")->capture_default_str();
  app.add_option("--resolution", resolutions, "Training resolution WxH, repeatable (default: the reference's ten "
                 "512-wide ones, one per batch)");
  app.add_option("--num-views", o.data.sampler.num_views, "Views per sample")->check(CLI::Range(2, 64))->capture_default_str();
  app.add_option("--aug-crop", o.data.aug_crop, "Crop augmentation: up to n-1 extra pixels before the rescale")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  bool no_repeat = false;
  app.add_flag("--no-repeat", no_repeat, "No samples from the last start frames of a sequence, where the reference "
               "repeats frames (zero GT translation)");
  app.add_flag("--no-augment", no_augment, "No crop augmentation and no colour jitter");
  app.add_flag("--no-color-jitter", no_jitter, "No colour jitter");
  app.add_option("--workers", o.loader.workers, "Data-loading threads (batches prepared ahead)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--seed", o.loader.seed, "Seed of sampling, augmentation and new tensors")->capture_default_str();
  app.add_option("--max-steps", o.max_steps, "Stop after this many steps in total (0: all epochs)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--max-minutes", max_minutes, "Stop and save after this many minutes of training in this run "
                 "(0: no limit); --resume continues")->check(CLI::NonNegativeNumber);
  app.add_option("--save-every", o.save_every, "Steps between checkpoints (0: every epoch and at the end)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--log-every", log_every, "Print every n-th step")->check(CLI::PositiveNumber);
  app.add_option("--device", o.device, "cpu or cuda")->check(CLI::IsMember({"cpu", "cuda"}))->capture_default_str();
  std::string precision = "fp32";
  app.add_option("--precision", precision,
                 "fp32, or bf16: bfloat16 autocast (oneDNN on the CPU; the reference's bf16-mixed on CUDA)")
      ->capture_default_str();
  app.add_flag("--bf16", o.bf16_autocast, "Same as --precision bf16");
  app.add_option("--threads", threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  // Data-parallel training: torchrun's environment, or the same as flags (flags win).
  if (const auto code = AddDistOptions(app, &o.dist)) return *code;
  app.add_option("--bucket-mb", bucket_mb, "Gradient all-reduce bucket size (MiB)")->check(CLI::PositiveNumber)
      ->capture_default_str();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  if (precision == "bf16") {
    o.bf16_autocast = true;
  } else if (precision == "fp32" && o.bf16_autocast && app.count("--precision") > 0) {
    std::fprintf(stderr, "error: --precision fp32 and --bf16 contradict each other\n");
    return kExitBadInput;
  } else if (precision != "fp32") {
    std::fprintf(stderr, "error: --precision %s: training runs in fp32 or bf16 (fp16 would need loss scaling)\n",
                 precision.c_str());
    return kExitBadInput;
  }
  o.bucket_bytes = static_cast<int64_t>(bucket_mb * 1024.0 * 1024.0);
  if (no_augment) {
    o.data.aug_crop = 0;
    no_jitter = true;
  }
  o.data.color_jitter = !no_jitter;
  o.max_seconds = max_minutes * 60.0;
  o.data.sampler.allow_repeat = !no_repeat;
  nn::SetComputeThreads(threads);
  return RunGuarded([&] {
    InstallInterruptHandler();  // Ctrl-C / SIGTERM: finish the step, save, exit 0 (--resume continues)
    o.stage = train::ParseTrainStage(stage);
    if (!resolutions.empty()) {
      o.data.resolutions.clear();
      for (const std::string& r : resolutions) {
        int w = 0, h = 0;
        SCAL3R_THROW_CHECK(ParseWxH(r, &w, &h)) << "--resolution '" << r << "' is not WxH (e.g. 512x384)";
        o.data.resolutions.emplace_back(w, h);
      }
    }
    SCAL3R_THROW_CHECK(o.resume || !o.init.empty() || !o.model.empty())
        << "--init is required (or --resume; or --model for --stage backbone)";
    const bool backbone = o.stage == train::TrainStage::kBackbone;
    const train::TrainingRunSummary s = train::RunTraining(o, [&](const train::StepReport& r) {
      if (r.step % log_every != 0) return;
      if (backbone) {
        std::fprintf(stderr, "[scal3r train] epoch %lld it %lld step %lld  loss %.5f (points %.4f, pose %.4f, rgb %.4f)  "
                     "lr %.3g  |g| %.3g  %.2f samples/s\n",
                     static_cast<long long>(r.epoch), static_cast<long long>(r.iteration), static_cast<long long>(r.step),
                     r.stats.loss, r.stats.points, r.stats.pose, r.stats.rgb, r.stats.lr, r.stats.grad_norm, r.samples_per_s);
      } else {
        std::fprintf(stderr, "[scal3r train] epoch %lld it %lld step %lld  loss %.5f (t %.4f, R %.4f)  lr %.3g  |g| %.3g  "
                     "%.2f samples/s\n",
                     static_cast<long long>(r.epoch), static_cast<long long>(r.iteration), static_cast<long long>(r.step),
                     r.stats.loss, r.stats.trans, r.stats.rot, r.stats.lr, r.stats.grad_norm, r.samples_per_s);
      }
    });
    if (o.dist.enabled() && o.dist.rank != 0) {
      std::printf("scal3r train: rank %d of %d: %lld steps, %.2f samples/s (the group's), all-reduce %.1f ms per step; "
                  "rank 0 writes the outputs\n",
                  o.dist.rank, o.dist.world_size, static_cast<long long>(s.steps), s.samples_per_s,
                  1e3 * s.reduce_s_per_step);
      return kExitSuccess;
    }
    if (o.eval_only) {
      std::printf("scal3r train --eval-only: loss %.5f", s.initial_eval.loss);
      if (backbone) {
        std::printf(", depth AbsRel %.4f (flat %.4f), delta1 %.4f (flat %.4f)", s.initial_eval.abs_rel,
                    s.initial_eval.flat_abs_rel, s.initial_eval.delta1, s.initial_eval.flat_delta1);
      }
      std::printf("\n  written: %s\n", (o.out / "eval.json").string().c_str());
      return kExitSuccess;
    }
    if (backbone) {
      std::printf("scal3r train: validation depth AbsRel %.4f -> %.4f, delta1 %.4f -> %.4f\n", s.initial_eval.abs_rel,
                  s.final_eval.abs_rel, s.initial_eval.delta1, s.final_eval.delta1);
    }
    if (s.world_size > 1) {
      std::printf("scal3r train: a group of %d processes, global batch %d, all-reduce %.1f ms per step\n", s.world_size,
                  o.loader.batch_size * s.world_size, 1e3 * s.reduce_s_per_step);
    }
    if (s.interrupted) std::printf("scal3r train: interrupted; saved at step %lld, --resume continues\n",
                                   static_cast<long long>(s.steps));
    std::printf("scal3r train: %lld steps (%lld this run), eval loss %.5f -> %.5f, %.2f samples/s, %.1f s\n"
                "  outputs in %s: checkpoint.safetensors (resume), model.safetensors (scal3r run --weights), "
                "log.jsonl, train.json\n",
                static_cast<long long>(s.steps), static_cast<long long>(s.steps_this_run), s.initial_eval_loss,
                s.final_eval_loss, s.samples_per_s, s.seconds, o.out.string().c_str());
    return kExitSuccess;
  });
}

}  // namespace scal3r
