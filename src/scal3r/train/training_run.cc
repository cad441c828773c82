#include "scal3r/train/training_run.h"

#include <fstream>
#include <regex>
#include <set>

#include <unistd.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/precision.h"
#include "scal3r/nn/state_dict.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/interrupt.h"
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
  j["stage"] = TrainStageName(o.stage);
  j["init"] = o.init.string();
  j["model"] = o.model;
  j["freeze_encoder"] = o.freeze_encoder;
  j["metric"] = o.metric;
  std::vector<std::string> val;
  for (const auto& r : o.val_roots) val.push_back(r.string());
  j["val"] = {{"roots", val}, {"batches", o.val_batches}, {"every", o.eval_every}};
  j["out"] = o.out.string();
  j["max_steps"] = o.max_steps;
  j["max_seconds"] = o.max_seconds;
  j["save_every"] = o.save_every;
  j["eval_only"] = o.eval_only;
  j["device"] = o.device;
  j["bf16_autocast"] = o.bf16_autocast;
  j["precision"] = o.bf16_autocast ? "bf16" : "fp32";
  return j;
}

torch::Tensor IsMetric(const TrainBatch& batch, bool metric) {
  return torch::full({static_cast<int64_t>(batch.images[0].size(0))}, metric, torch::TensorOptions().dtype(torch::kBool));
}

EvalResult Evaluate(Trainer& trainer, const std::vector<TrainBatch>& batches, bool metric) {
  torch::NoGradGuard no_grad;
  EvalResult r;
  for (const TrainBatch& batch : batches) {
    if (trainer.stage() == TrainStage::kRelativePose) {
      const auto pred = TrainingForward(trainer.model(), batch.images);
      r.loss += ComputeRelativePoseLoss(batch.targets, pred).total.item<double>();
    } else {
      const auto pred = BackboneTrainingForward(trainer.model(), batch.images);
      const auto targets = MakeBackboneTargets(batch.images, batch.targets);
      r.loss += Cut3rTrainingLoss(targets, pred, IsMetric(batch, metric).to(batch.images[0].device())).total.item<double>();
      const DepthMetrics d = EvaluateDepth(targets, pred);
      r.abs_rel += d.abs_rel;
      r.delta1 += d.delta1;
      r.flat_abs_rel += d.flat_abs_rel;
      r.flat_delta1 += d.flat_delta1;
    }
  }
  const double n = static_cast<double>(std::max<size_t>(1, batches.size()));
  r.loss /= n;
  r.abs_rel /= n;
  r.delta1 /= n;
  r.flat_abs_rel /= n;
  r.flat_delta1 /= n;
  return r;
}

nlohmann::json EvalJson(const EvalResult& r, TrainStage stage) {
  nlohmann::json j = {{"loss", r.loss}};
  if (stage == TrainStage::kBackbone) {
    j["abs_rel"] = r.abs_rel;
    j["delta1"] = r.delta1;
    j["flat_abs_rel"] = r.flat_abs_rel;
    j["flat_delta1"] = r.flat_delta1;
  }
  return j;
}

// The full state dict with the model string and the network input size (the first training
// resolution, "WxH", which `scal3r run` resizes frames to).
void WriteMergedModel(const std::filesystem::path& path, nn::Cut3rModel& model, const std::string& model_string,
                      const std::pair<int, int>& input_size) {
  std::vector<SafetensorsEntry> entries;
  std::set<const void*> seen;
  for (const auto& item : model->named_parameters()) {
    if (!seen.insert(item.value().unsafeGetTensorImpl()).second) continue;  // aliases once
    entries.push_back({item.key(), nn::ViewOfTensor(item.value())});
  }
  WriteSafetensors(path, entries, {{"model", model_string}, {"producer", "scal3r train"},
                                   {"scal3r_input", std::to_string(input_size.first) + "x" + std::to_string(input_size.second)}});
}

}  // namespace

bool TrainingRunOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(max_steps, 0);
  SCAL3R_CHECK_OPTION_GE(val_batches, 1);
  SCAL3R_CHECK_OPTION_GE(max_seconds, 0.0);
  SCAL3R_CHECK_OPTION_GE(eval_every, 0);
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

namespace {

// Rank 0's file on every rank: the path itself on rank 0 (and without a group), elsewhere a copy
// received through the group into `dir` (streamed: checkpoints of several GB).
std::filesystem::path FileFromRankZero(dist::ProcessGroup* group, const std::filesystem::path& path,
                                       const std::filesystem::path& dir) {
  if (group == nullptr) return path;
  if (group->rank() == 0) SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path)) << path.string() << ": not found";
  std::filesystem::path copy = dir / path.filename();
  if (group->rank() != 0) std::filesystem::create_directories(dir);
  group->BroadcastFile(path, copy);
  return group->rank() == 0 ? path : copy;
}

// A folder removed when the run ends.
struct TempDir {
  std::filesystem::path path;
  ~TempDir() {
    std::error_code ec;
    if (!path.empty()) std::filesystem::remove_all(path, ec);
  }
};

TrainingRunSummary RunTrainingIn(const TrainingRunOptions& o, dist::ProcessGroup* group,
                                 const std::function<void(const StepReport&)>& progress) {
  const bool backbone = o.stage == TrainStage::kBackbone;
  const bool lead = group == nullptr || group->rank() == 0;  // validates and writes `out`
  const int world = group == nullptr ? 1 : group->world_size();
  const bool from_scratch = backbone && !o.resume && o.init.empty() && !o.model.empty();
  SCAL3R_THROW_CHECK(o.model.empty() || backbone) << "--model builds a backbone from scratch: it needs --stage backbone";
  SCAL3R_THROW_CHECK(o.model.empty() || o.init.empty()) << "give either --init or --model, not both";
  SCAL3R_THROW_CHECK(!o.freeze_encoder || backbone) << "--freeze-encoder is for --stage backbone";
  SCAL3R_THROW_CHECK(!o.eval_only || (!o.val_roots.empty() && !o.resume)) << "--eval-only needs --val-data and no --resume";
  SCAL3R_THROW_CHECK(!o.eval_only || world == 1) << "--eval-only runs in one process (WORLD_SIZE 1)";
  SCAL3R_THROW_CHECK(o.resume || from_scratch || std::filesystem::is_regular_file(o.init))
      << (o.init.empty() ? std::string("--init (or, for --stage backbone, --model)") : o.init.string() + ": initial checkpoint")
      << " not found";
  const std::string scratch_string = from_scratch ? BackboneModelString(o.model) : std::string();
  torch::Device device(o.device);
  if (group != nullptr && device.is_cuda()) device = torch::Device(torch::kCUDA, static_cast<int8_t>(o.dist.local_rank));
  const auto ckpt_path = o.out / "checkpoint.safetensors";
  SCAL3R_THROW_CHECK(!lead || !o.resume || std::filesystem::is_regular_file(ckpt_path))
      << ckpt_path.string() << ": nothing to resume from";
  // Resumed: rank 0's checkpoint (and model file, when it is the initial one) on every rank.
  TempDir received;
  if (group != nullptr && !lead) {
    received.path = std::filesystem::temp_directory_path() /
                    ("scal3r-train-rank" + std::to_string(group->rank()) + "-" + std::to_string(::getpid()));
  }
  std::filesystem::path resume_ckpt = ckpt_path, init = o.init;
  if (o.resume) {
    resume_ckpt = FileFromRankZero(group, ckpt_path, received.path);
    if (init.empty()) init = FileFromRankZero(group, o.out / "model.safetensors", received.path);
    // The stage and world size of the checkpoint (checkpoints before the backbone stage existed
    // are relpose ones; before multi-process training, world size 1).
    std::string stored_stage = "relpose";
    int stored_world = 1;
    for (const auto& [k, v] : LoadCheckpoint(resume_ckpt).metadata) {
      if (k != "scal3r_train") continue;
      const auto meta = nlohmann::json::parse(v, nullptr, /*allow_exceptions=*/false);
      if (meta.is_object() && meta.contains("options")) {
        stored_stage = meta["options"].value("stage", stored_stage);
        if (meta["options"].contains("dist")) stored_world = meta["options"]["dist"].value("world_size", 1);
      }
    }
    SCAL3R_THROW_CHECK(stored_stage == TrainStageName(o.stage))
        << ckpt_path.string() << ": a --stage " << stored_stage << " checkpoint, resumed as --stage " << TrainStageName(o.stage);
    SCAL3R_THROW_CHECK(stored_world == world)
        << ckpt_path.string() << ": written by a group of " << stored_world << " process(es), resumed by " << world
        << " (the global batch and the epoch's slices would differ): resume with WORLD_SIZE=" << stored_world;
  }
  // Data first: bad folders fail before any model work (and before the output folder exists).
  const TartanAirDataset dataset(o.data);
  std::unique_ptr<TartanAirDataset> val_dataset;
  if (!o.val_roots.empty() && lead) {
    DatasetOptions v = o.data;
    v.roots = o.val_roots;
    v.resolutions = {o.data.resolutions.front()};
    v.aug_crop = 0;
    v.color_jitter = false;
    val_dataset = std::make_unique<TartanAirDataset>(v);
  }
  if (lead) std::filesystem::create_directories(o.out);

  // The model: from scratch, or the checkpoint (relative-pose stage: with relative-pose tensors
  // added to a plain CUT3R).
  std::string model_string;
  nn::Cut3rModel model{nullptr};
  torch::manual_seed(o.loader.seed);  // fresh tensors (from scratch, or relative-pose ones)
  if (from_scratch) {
    model_string = scratch_string;
    model = nn::Cut3rModel(nn::Cut3rConfig::FromModelString(model_string));
    InitializeFromScratch(model);
    model->to(device);
    if (lead) spdlog::info("backbone from scratch: {} parameters", nn::CountParameters(*model));
  } else {
    const Checkpoint init_ckpt = LoadCheckpoint(init);
    const auto stored = init_ckpt.ModelString();
    SCAL3R_THROW_CHECK(stored.has_value()) << init.string() << ": no model string (args/model or metadata 'model')";
    model_string = backbone ? *stored : WithRelativePose(*stored);
    nn::Cut3rLoadOptions load;
    load.model_string = model_string;
    load.device = device;
    load.allow_missing_relative_pose = true;
    nn::LoadedCut3r loaded = nn::LoadCut3r(init_ckpt, load);
    if (loaded.initialised_relative_pose && !backbone && lead) {
      spdlog::info("{}: plain CUT3R checkpoint; relative-pose tensors initialised", init.string());
    }
    model = loaded.model;
  }
  std::unique_ptr<Trainer> trainer_ptr;
  if (backbone) {
    BackboneStageOptions b;
    b.freeze_encoder = o.freeze_encoder;
    trainer_ptr = std::make_unique<Trainer>(model, o.optimizer, b);
  } else {
    trainer_ptr = std::make_unique<Trainer>(model, o.optimizer);
  }
  Trainer& trainer = *trainer_ptr;
  nlohmann::json state;
  int64_t start_epoch = 0, start_batch = 0;
  if (o.resume) {
    state = trainer.LoadCheckpoint(resume_ckpt);
    start_epoch = state.value("next_epoch", int64_t{0});
    start_batch = state.value("next_batch", int64_t{0});
    if (lead) {
      spdlog::info("resuming {} at step {} (epoch {}, batch {})", ckpt_path.string(), trainer.step(), start_epoch, start_batch);
    }
  }
  if (group != nullptr) {
    // Every rank starts from rank 0's trainable tensors and averages its gradients with the others.
    std::vector<torch::Tensor> tensors;
    for (const auto& [name, p] : trainer.trainable()) tensors.push_back(p);
    group->Broadcast(tensors, 0, o.bucket_bytes);
    trainer.set_gradient_hook([group, &o, device](const NamedTensors& trainable) {
      // Which tensors the backward reached on any rank: those are averaged (a rank that did not
      // reach one contributes zeros); the others keep no gradient, as in one process.
      torch::Tensor reached = torch::zeros({static_cast<int64_t>(trainable.size())},
                                           torch::TensorOptions().dtype(torch::kFloat32).device(device));
      for (size_t i = 0; i < trainable.size(); ++i) {
        if (trainable[i].second.grad().defined()) reached[static_cast<int64_t>(i)] = 1.0f;
      }
      group->AllReduceSum(reached);
      const torch::Tensor any = reached.cpu();
      std::vector<torch::Tensor> grads;
      for (size_t i = 0; i < trainable.size(); ++i) {
        torch::Tensor p = trainable[i].second;
        if (any[static_cast<int64_t>(i)].item<float>() == 0.0f) continue;
        if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
        grads.push_back(p.grad());
      }
      return group->AllReduceMean(grads, o.bucket_bytes);
    });
    if (lead) {
      spdlog::info("data-parallel training: {} processes ({}), global batch {} = {} x {}", world, group->backend(),
                   o.loader.batch_size * world, world, o.loader.batch_size);
    }
  }
  // bfloat16 autocast for the rest of the run (nn/precision.h: on the CPU oneDNN's products, layer norms
  // in float32; the relative-pose head stays float32).
  const nn::AutocastScope autocast(o.bf16_autocast ? nn::Precision::kBf16 : nn::Precision::kFp32, device);

  LoaderOptions loader_options = o.loader;
  loader_options.rank = group == nullptr ? 0 : group->rank();
  loader_options.world_size = world;
  BatchLoader loader(dataset, loader_options, device);
  const int64_t per_epoch = loader.batches_per_epoch();
  const int64_t epochs = static_cast<int64_t>(std::ceil(o.optimizer.epochs));
  const int64_t global_batch = int64_t{o.loader.batch_size} * world;
  TrainingRunSummary summary;
  summary.world_size = world;
  // Fixed validation batches before, during and after (rank 0 only).
  std::vector<TrainBatch> val_batches;
  if (val_dataset) {
    LoaderOptions vl = o.loader;
    vl.seed = 0x5ca13ull;
    vl.workers = 0;
    vl.samples_per_epoch = static_cast<int64_t>(o.val_batches) * o.loader.batch_size;
    BatchLoader val_loader(*val_dataset, vl, device);
    val_loader.StartEpoch(0, 0);
    for (int b = 0; b < o.val_batches; ++b) val_batches.push_back(val_loader.Next());
  } else if (lead) {
    loader.StartEpoch(0, 0);
    val_batches.push_back(loader.Next());
  }
  if (lead) {
    summary.initial_eval = Evaluate(trainer, val_batches, o.metric);
    summary.initial_eval_loss = summary.initial_eval.loss;
  }
  const nlohmann::json options_json = [&] {
    nlohmann::json j = OptionsJson(o);
    j["dist"] = {{"world_size", world}, {"backend", group == nullptr ? std::string() : group->backend()},
                 {"global_batch", global_batch}};
    return j;
  }();
  if (o.eval_only) {
    summary.final_eval = summary.initial_eval;
    summary.final_eval_loss = summary.initial_eval_loss;
    nlohmann::json report = {{"options", options_json}, {"model_string", model_string},
                             {"samples", static_cast<int64_t>(val_batches.size()) * o.loader.batch_size},
                             {"views_per_sample", o.data.sampler.num_views},
                             {"eval", EvalJson(summary.initial_eval, o.stage)}};
    WriteFileAtomically(o.out / "eval.json", report.dump(2) + "\n");
    return summary;
  }
  const auto save = [&](int64_t next_epoch, int64_t next_batch) {
    if (!lead) return;
    nlohmann::json extra = {{"next_epoch", next_epoch}, {"next_batch", next_batch}, {"options", options_json}};
    trainer.SaveCheckpoint(ckpt_path, model_string, extra);
    WriteMergedModel(o.out / "model.safetensors", trainer.model(), model_string, o.data.resolutions.front());
  };
  std::ofstream log;
  if (lead) {
    log.open(o.out / "log.jsonl", o.resume ? std::ios::app : std::ios::trunc);
    SCAL3R_THROW_CHECK(log.good()) << (o.out / "log.jsonl").string() << ": cannot write";
  }
  const auto log_eval = [&](const EvalResult& r) {
    log << nlohmann::json({{"step", trainer.step()}, {"eval", EvalJson(r, o.stage)}}).dump() << "\n" << std::flush;
  };
  if (!o.resume && lead) log_eval(summary.initial_eval);
  const Timer total;
  int64_t samples = 0;
  double reduce_s = 0.0;
  bool done = false;
  for (int64_t epoch = start_epoch; epoch < epochs && !done; ++epoch) {
    const int64_t first = epoch == start_epoch ? start_batch : 0;
    loader.StartEpoch(epoch, first);
    for (int64_t it = first; it < per_epoch; ++it) {
      const Timer step_timer;
      const TrainBatch batch = loader.Next();
      const double epoch_f = static_cast<double>(epoch) + static_cast<double>(it) / static_cast<double>(per_epoch);
      StepReport report;
      if (backbone) {
        report.stats = trainer.StepBackbone(batch.images, MakeBackboneTargets(batch.images, batch.targets),
                                            IsMetric(batch, o.metric).to(device), epoch_f);
      } else {
        report.stats = trainer.Step(batch.images, batch.targets, epoch_f);
      }
      // The time budget is rank 0's clock, and a SIGINT / SIGTERM (util/interrupt.h) on any rank
      // stops the run after this step; every rank stops at the same step, with a checkpoint.
      const bool interrupted = InterruptRequested();
      if (interrupted && !summary.interrupted) spdlog::warn("interrupted: saving after step {}", trainer.step());
      summary.interrupted = summary.interrupted || interrupted;
      bool out_of_time = interrupted || (lead && o.max_seconds > 0.0 && total.ElapsedSeconds() >= o.max_seconds);
      if (group != nullptr) {
        // The loss terms as the mean over the ranks (for the log), and rank 0's decision to stop.
        StepStats& st = report.stats;
        torch::Tensor t = torch::tensor({st.loss, st.trans, st.rot, st.points, st.pose, st.rgb, out_of_time ? 1.0 : 0.0},
                                        torch::TensorOptions().dtype(torch::kFloat64)).to(device);
        group->AllReduceSum(t);
        t = t.cpu() / static_cast<double>(world);
        const auto a = t.accessor<double, 1>();
        st.loss = a[0], st.trans = a[1], st.rot = a[2], st.points = a[3], st.pose = a[4], st.rgb = a[5];
        out_of_time = a[6] > 0.0;
        reduce_s += st.reduce_s;
      }
      report.epoch = epoch;
      report.iteration = it;
      report.step = trainer.step();
      samples += global_batch;
      report.samples_per_s = static_cast<double>(global_batch) / step_timer.ElapsedSeconds();
      ++summary.steps_this_run;
      if (lead) {
        nlohmann::json line = {{"epoch", epoch}, {"iteration", it}, {"epoch_f", epoch_f}};
        if (backbone) {
          line["points"] = report.stats.points;
          line["pose"] = report.stats.pose;
          line["rgb"] = report.stats.rgb;
        } else {
          line["trans"] = report.stats.trans;
          line["rot"] = report.stats.rot;
        }
        line["step"] = report.step;
        line["loss"] = report.stats.loss;
        line["lr"] = report.stats.lr;
        line["grad_norm"] = report.stats.grad_norm;
        line["resolution"] = {batch.width, batch.height};
        line["samples_per_s"] = report.samples_per_s;
        if (group != nullptr) line["allreduce_s"] = report.stats.reduce_s;
        log << line.dump() << "\n" << std::flush;
        if (progress) progress(report);
      }
      const bool last_of_epoch = it + 1 == per_epoch;
      done = (o.max_steps > 0 && trainer.step() >= o.max_steps) || out_of_time;
      const int64_t next_epoch = last_of_epoch ? epoch + 1 : epoch, next_batch = last_of_epoch ? 0 : it + 1;
      if (done || (o.save_every > 0 && trainer.step() % o.save_every == 0) || (o.save_every == 0 && last_of_epoch)) {
        save(next_epoch, next_batch);
      }
      if (o.eval_every > 0 && trainer.step() % o.eval_every == 0 && !done && lead) {
        log_eval(Evaluate(trainer, val_batches, o.metric));
      }
      if (done) break;
    }
  }
  summary.seconds = total.ElapsedSeconds();
  summary.steps = trainer.step();
  summary.samples_per_s = summary.seconds > 0 ? static_cast<double>(samples) / summary.seconds : 0.0;
  summary.reduce_s_per_step = summary.steps_this_run > 0 ? reduce_s / static_cast<double>(summary.steps_this_run) : 0.0;
  if (!lead) return summary;
  summary.final_eval = Evaluate(trainer, val_batches, o.metric);
  summary.final_eval_loss = summary.final_eval.loss;
  log_eval(summary.final_eval);
  nlohmann::json report = {{"options", options_json}, {"model_string", model_string},
                           {"parameters", nn::CountParameters(*trainer.model())},
                           {"trainable_parameters", [&] {
                              int64_t n = 0;
                              for (const auto& [name, p] : trainer.trainable()) n += p.numel();
                              return n;
                            }()},
                           {"summary", {{"steps", summary.steps}, {"steps_this_run", summary.steps_this_run},
                                        {"initial_eval_loss", summary.initial_eval_loss},
                                        {"final_eval_loss", summary.final_eval_loss},
                                        {"initial_eval", EvalJson(summary.initial_eval, o.stage)},
                                        {"final_eval", EvalJson(summary.final_eval, o.stage)},
                                        {"samples_per_s", summary.samples_per_s}, {"seconds", summary.seconds},
                                        {"world_size", world}, {"allreduce_s_per_step", summary.reduce_s_per_step},
                                        {"interrupted", summary.interrupted},
                                        {"peak_rss_mib", static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0)}}}};
  WriteFileAtomically(o.out / "train.json", report.dump(2) + "\n");
  return summary;
}

}  // namespace

TrainingRunSummary RunTraining(const TrainingRunOptions& o, const std::function<void(const StepReport&)>& progress) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid TrainingRunOptions";
  return dist::RunInGroup(o.dist, torch::Device(o.device),
                          [&](dist::ProcessGroup* group) { return RunTrainingIn(o, group, progress); });
}

}  // namespace train
}  // namespace scal3r
