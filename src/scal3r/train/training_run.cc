#include "scal3r/train/training_run.h"

#include <fstream>
#include <regex>
#include <set>

#include <ATen/autocast_mode.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/state_dict.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {
namespace train {
namespace {

nlohmann::json OptionsJson(const TrainingRunOptions& o) {
  nlohmann::json j;
  std::vector<std::string> roots;
  for (const auto& r : o.data.roots) roots.push_back(r.string());
  nlohmann::json res = nlohmann::json::array();
  for (const auto& [w, h] : o.data.resolutions) res.push_back({w, h});
  j["data"] = {{"roots", roots}, {"resolutions", res}, {"aug_crop", o.data.aug_crop}, {"color_jitter", o.data.color_jitter},
               {"num_views", o.data.sampler.num_views}, {"max_interval", o.data.sampler.max_interval},
               {"video_prob", o.data.sampler.video_prob}, {"fix_interval_prob", o.data.sampler.fix_interval_prob},
               {"block_shuffle", o.data.sampler.block_shuffle}, {"allow_repeat", o.data.sampler.allow_repeat}};
  j["loader"] = {{"batch_size", o.loader.batch_size}, {"samples_per_epoch", o.loader.samples_per_epoch},
                 {"workers", o.loader.workers}, {"seed", o.loader.seed}};
  j["optimizer"] = {{"lr", o.optimizer.lr}, {"min_lr", o.optimizer.min_lr}, {"warmup_epochs", o.optimizer.warmup_epochs},
                    {"epochs", o.optimizer.epochs}, {"weight_decay", o.optimizer.weight_decay},
                    {"betas", {o.optimizer.beta1, o.optimizer.beta2}}, {"eps", o.optimizer.eps},
                    {"clip_grad_norm", o.optimizer.clip_grad_norm}};
  j["init"] = o.init.string();
  j["out"] = o.out.string();
  j["max_steps"] = o.max_steps;
  j["save_every"] = o.save_every;
  j["device"] = o.device;
  j["bf16_autocast"] = o.bf16_autocast;
  return j;
}

double EvalLoss(Trainer& trainer, const TrainBatch& batch) {
  torch::NoGradGuard no_grad;
  const auto pred = TrainingForward(trainer.model(), batch.images);
  return ComputeRelativePoseLoss(batch.targets, pred).total.item<double>();
}

// The full state dict with the model string: what `scal3r run --weights` loads.
void WriteMergedModel(const std::filesystem::path& path, nn::Cut3rModel& model, const std::string& model_string) {
  std::vector<SafetensorsEntry> entries;
  std::set<const void*> seen;
  for (const auto& item : model->named_parameters()) {
    if (!seen.insert(item.value().unsafeGetTensorImpl()).second) continue;  // aliases once
    entries.push_back({item.key(), nn::ViewOfTensor(item.value())});
  }
  WriteSafetensors(path, entries, {{"model", model_string}, {"producer", "scal3r train"}});
}

}  // namespace

bool TrainingRunOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(max_steps, 0);
  SCAL3R_CHECK_OPTION_GE(save_every, 0);
  return data.Check() && loader.Check() && optimizer.Check();
}

std::string WithRelativePose(const std::string& s) {
  if (s.find("relative_pose") != std::string::npos) return s;
  const std::regex mode(R"(output_mode\s*=\s*(['"])([^'"]*)(['"]))");
  std::smatch m;
  if (std::regex_search(s, m, mode)) {
    return m.prefix().str() + "output_mode=" + m[1].str() + m[2].str() + "+relative_pose" + m[3].str() + m.suffix().str();
  }
  // No output_mode: add one before the config's closing parenthesis.
  const size_t close = s.find(')');
  SCAL3R_THROW_CHECK(close != std::string::npos) << "cannot add relative_pose to model string " << s;
  return s.substr(0, close) + ", output_mode='pts3d+pose+relative_pose'" + s.substr(close);
}

TrainingRunSummary RunTraining(const TrainingRunOptions& o, const std::function<void(const StepReport&)>& progress) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid TrainingRunOptions";
  SCAL3R_THROW_CHECK(o.resume || std::filesystem::is_regular_file(o.init)) << o.init.string() << ": initial checkpoint not found";
  const torch::Device device(o.device);
  SCAL3R_THROW_CHECK(!o.bf16_autocast || device.is_cuda()) << "--bf16 needs --device cuda";
  std::filesystem::create_directories(o.out);
  const auto ckpt_path = o.out / "checkpoint.safetensors";
  SCAL3R_THROW_CHECK(!o.resume || std::filesystem::is_regular_file(ckpt_path))
      << ckpt_path.string() << ": nothing to resume from";
  // Data first: bad folders fail before any model work.
  const TartanAirDataset dataset(o.data);

  // The model: the initial checkpoint, with relative-pose tensors added to a plain CUT3R.
  std::filesystem::path init = o.init;
  if (o.resume && init.empty()) init = o.out / "model.safetensors";
  const Checkpoint init_ckpt = LoadCheckpoint(init);
  const auto stored = init_ckpt.ModelString();
  SCAL3R_THROW_CHECK(stored.has_value()) << init.string() << ": no model string (args/model or metadata 'model')";
  const std::string model_string = WithRelativePose(*stored);
  nn::Cut3rLoadOptions load;
  load.model_string = model_string;
  load.device = device;
  load.allow_missing_relative_pose = true;
  torch::manual_seed(o.loader.seed);  // fresh relative-pose tensors of a plain CUT3R
  nn::LoadedCut3r loaded = nn::LoadCut3r(init_ckpt, load);
  if (loaded.initialised_relative_pose) {
    spdlog::info("{}: plain CUT3R checkpoint; relative-pose tensors initialised", init.string());
  }
  Trainer trainer(loaded.model, o.optimizer);
  nlohmann::json state;
  int64_t start_epoch = 0, start_batch = 0;
  if (o.resume) {
    state = trainer.LoadCheckpoint(ckpt_path);
    start_epoch = state.value("next_epoch", int64_t{0});
    start_batch = state.value("next_batch", int64_t{0});
    spdlog::info("resuming {} at step {} (epoch {}, batch {})", ckpt_path.string(), trainer.step(), start_epoch, start_batch);
  }
  if (o.bf16_autocast) {
    at::autocast::set_enabled(true);
    at::autocast::set_autocast_gpu_dtype(torch::kBFloat16);
  }

  BatchLoader loader(dataset, o.loader, device);
  const int64_t per_epoch = loader.batches_per_epoch();
  const int64_t epochs = static_cast<int64_t>(std::ceil(o.optimizer.epochs));
  TrainingRunSummary summary;
  // A fixed evaluation batch (epoch 0, batch 0) before and after.
  loader.StartEpoch(0, 0);
  const TrainBatch eval_batch = loader.Next();
  summary.initial_eval_loss = EvalLoss(trainer, eval_batch);
  const nlohmann::json options_json = OptionsJson(o);
  const auto save = [&](int64_t next_epoch, int64_t next_batch) {
    nlohmann::json extra = {{"next_epoch", next_epoch}, {"next_batch", next_batch}, {"options", options_json}};
    trainer.SaveCheckpoint(ckpt_path, model_string, extra);
    WriteMergedModel(o.out / "model.safetensors", trainer.model(), model_string);
  };
  std::ofstream log(o.out / "log.jsonl", o.resume ? std::ios::app : std::ios::trunc);
  SCAL3R_THROW_CHECK(log.good()) << (o.out / "log.jsonl").string() << ": cannot write";
  const Timer total;
  int64_t samples = 0;
  bool done = false;
  for (int64_t epoch = start_epoch; epoch < epochs && !done; ++epoch) {
    const int64_t first = epoch == start_epoch ? start_batch : 0;
    loader.StartEpoch(epoch, first);
    for (int64_t it = first; it < per_epoch; ++it) {
      const Timer step_timer;
      const TrainBatch batch = loader.Next();
      const double epoch_f = static_cast<double>(epoch) + static_cast<double>(it) / static_cast<double>(per_epoch);
      StepReport report;
      report.stats = trainer.Step(batch.images, batch.targets, epoch_f);
      report.epoch = epoch;
      report.iteration = it;
      report.step = trainer.step();
      samples += o.loader.batch_size;
      report.samples_per_s = static_cast<double>(o.loader.batch_size) / step_timer.ElapsedSeconds();
      ++summary.steps_this_run;
      log << nlohmann::json({{"epoch", epoch}, {"iteration", it}, {"step", report.step}, {"epoch_f", epoch_f},
                             {"loss", report.stats.loss}, {"trans", report.stats.trans}, {"rot", report.stats.rot},
                             {"lr", report.stats.lr}, {"grad_norm", report.stats.grad_norm},
                             {"resolution", {batch.width, batch.height}}, {"samples_per_s", report.samples_per_s}})
                 .dump()
          << "\n"
          << std::flush;
      if (progress) progress(report);
      const bool last_of_epoch = it + 1 == per_epoch;
      done = o.max_steps > 0 && trainer.step() >= o.max_steps;
      const int64_t next_epoch = last_of_epoch ? epoch + 1 : epoch, next_batch = last_of_epoch ? 0 : it + 1;
      if (done || (o.save_every > 0 && trainer.step() % o.save_every == 0) || (o.save_every == 0 && last_of_epoch)) {
        save(next_epoch, next_batch);
      }
      if (done) break;
    }
  }
  summary.seconds = total.ElapsedSeconds();
  summary.steps = trainer.step();
  summary.samples_per_s = summary.seconds > 0 ? static_cast<double>(samples) / summary.seconds : 0.0;
  summary.final_eval_loss = EvalLoss(trainer, eval_batch);
  nlohmann::json report = {{"options", options_json}, {"model_string", model_string},
                           {"summary", {{"steps", summary.steps}, {"steps_this_run", summary.steps_this_run},
                                        {"initial_eval_loss", summary.initial_eval_loss},
                                        {"final_eval_loss", summary.final_eval_loss},
                                        {"samples_per_s", summary.samples_per_s}, {"seconds", summary.seconds},
                                        {"peak_rss_mib", static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0)}}}};
  WriteFileAtomically(o.out / "train.json", report.dump(2) + "\n");
  return summary;
}

}  // namespace train
}  // namespace scal3r
