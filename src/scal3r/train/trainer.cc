#include "scal3r/train/trainer.h"

#include <cmath>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/nn/state_dict.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/adamw_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace train {
bool OptimizerOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(lr, 0.0);
  SCAL3R_CHECK_OPTION_GE(min_lr, 0.0);
  SCAL3R_CHECK_OPTION_GE(warmup_epochs, 0.0);
  SCAL3R_CHECK_OPTION_GT(epochs, 0.0);
  SCAL3R_CHECK_OPTION_GE(weight_decay, 0.0);
  return true;
}

NamedTensors SetTrainable(nn::Cut3rModel& model) {
  SCAL3R_THROW_CHECK(model->config.relative_pose)
      << "the model has no relative-pose queries (output_mode without 'relative_pose'): nothing to train";
  NamedTensors trainable;
  for (const auto& item : model->named_parameters(/*recurse=*/true)) {
    const std::string& name = item.key();
    const bool train = name == "relative_pose_token" || StartsWith(name, "prev_pose_proj.") ||
                       StartsWith(name, "downstream_head.relative_pose_head.");
    item.value().set_requires_grad(train);
    if (train) trainable.emplace_back(name, item.value());
  }
  SCAL3R_THROW_CHECK(!trainable.empty()) << "no trainable relative-pose tensors in the model";
  return trainable;
}

double LearningRate(double e, const OptimizerOptions& o) {
  if (e < o.warmup_epochs) return o.lr * e / o.warmup_epochs;
  return o.min_lr + (o.lr - o.min_lr) * 0.5 * (1.0 + std::cos(M_PI * (e - o.warmup_epochs) / (o.epochs - o.warmup_epochs)));
}

std::pair<std::vector<std::string>, std::vector<std::string>> ParameterGroups(const NamedTensors& trainable) {
  std::vector<std::string> decay, no_decay;
  for (const auto& [name, p] : trainable) {
    if (p.dim() <= 1 || EndsWith(name, ".bias")) {
      no_decay.push_back(name);
    } else {
      decay.push_back(name);
    }
  }
  return {decay, no_decay};
}

std::vector<ViewPrediction> TrainingForward(nn::Cut3rModel& model, const std::vector<torch::Tensor>& images) {
  SCAL3R_THROW_CHECK(!images.empty()) << "training forward without views";
  torch::Tensor state, mem;
  {
    torch::NoGradGuard no_grad;
    state = model->InitialState();
    const int64_t B = images[0].size(0);
    mem = model->pose_retriever->mem.detach().expand({B, -1, -1}).contiguous();  // [B, M, 2D]
  }
  std::vector<ViewPrediction> out;
  std::vector<torch::Tensor> tokens;  // final camera token per view, detached
  for (size_t i = 0; i < images.size(); ++i) {
    std::vector<torch::Tensor> refs;
    ViewPrediction p;
    for (size_t k = 0; k < i; ++k) {
      refs.push_back(tokens[i - 1 - k]);
      p.references.push_back(static_cast<int64_t>(i - 1 - k));
    }
    nn::Cut3rFrameOutput f = model->ForwardFrame(images[i], state, mem, i == 0, refs);
    state = f.new_state.detach();
    mem = f.new_mem.detach();
    tokens.push_back(f.camera_token.detach());
    p.pts3d_self = f.head.pts3d_in_self_view;
    p.conf_self = f.head.conf_self;
    p.pts3d_other = f.head.pts3d_in_other_view;
    p.conf_other = f.head.conf;
    p.relative_poses = f.relative_poses;
    out.push_back(std::move(p));
  }
  return out;
}

std::string TrainStageName(TrainStage stage) { return stage == TrainStage::kBackbone ? "backbone" : "relpose"; }

TrainStage ParseTrainStage(const std::string& name) {
  if (name == "relpose") return TrainStage::kRelativePose;
  if (name == "backbone") return TrainStage::kBackbone;
  throw Error("unknown training stage '" + name + "' (relpose or backbone)");
}

Trainer::Trainer(nn::Cut3rModel model, const OptimizerOptions& options, const RelativePoseLossOptions& loss)
    : model_(std::move(model)), options_(options), loss_options_(loss) {
  SCAL3R_THROW_CHECK(options_.Check() && loss_options_.Check()) << "invalid training options";
  trainable_ = SetTrainable(model_);
  model_->query_rows_only_graph = true;  // the memory bound of the training forward
  SetUpOptimizer();
}

Trainer::Trainer(nn::Cut3rModel model, const OptimizerOptions& options, const BackboneStageOptions& backbone)
    : model_(std::move(model)), options_(options), stage_(TrainStage::kBackbone), backbone_options_(backbone) {
  SCAL3R_THROW_CHECK(options_.Check() && backbone_options_.Check()) << "invalid training options";
  trainable_ = SetBackboneTrainable(model_, backbone_options_.freeze_encoder);
  model_->query_rows_only_graph = false;
  SetUpOptimizer();
}

void Trainer::SetUpOptimizer() {
  std::tie(decay_, no_decay_) = ParameterGroups(trainable_);
  std::map<std::string, torch::Tensor> by_name(trainable_.begin(), trainable_.end());
  std::vector<torch::optim::OptimizerParamGroup> groups;
  const auto group = [&](const std::vector<std::string>& names, double wd) {
    std::vector<torch::Tensor> params;
    for (const auto& n : names) params.push_back(by_name.at(n));
    auto opts = std::make_unique<torch::optim::AdamWOptions>(options_.lr);
    opts->betas({options_.beta1, options_.beta2}).eps(options_.eps).weight_decay(wd);
    groups.emplace_back(params, std::move(opts));
  };
  if (!decay_.empty()) group(decay_, options_.weight_decay);
  if (!no_decay_.empty()) group(no_decay_, 0.0);
  optimizer_ = std::make_unique<torch::optim::AdamW>(groups, torch::optim::AdamWOptions(options_.lr));
}

void Trainer::SetLearningRate(double epoch_f, StepStats* stats) {
  stats->lr = LearningRate(epoch_f, options_);
  for (auto& g : optimizer_->param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(stats->lr);
}

void Trainer::ApplyGradients(const torch::Tensor& loss, StepStats* stats) {
  SCAL3R_THROW_CHECK(std::isfinite(loss.item<double>())) << "non-finite training loss at step " << step_;
  optimizer_->zero_grad();
  loss.backward();
  if (gradient_hook_) stats->reduce_s = gradient_hook_(trainable_);
  const GradientClip clip = ClipGradientNorm(trainable_, options_.clip_grad_norm, step_);
  stats->grad_norm = clip.norm;
  stats->clip_coef = clip.coef;
  optimizer_->step();
  optimizer_->zero_grad();
  ++step_;
}

StepStats Trainer::Step(const std::vector<torch::Tensor>& images, const std::vector<ViewTarget>& targets, double epoch_f,
                        RelativePoseLoss* loss_out) {
  SCAL3R_THROW_CHECK(stage_ == TrainStage::kRelativePose) << "Trainer::Step is the relative-pose stage's";
  StepStats stats;
  SetLearningRate(epoch_f, &stats);
  const std::vector<ViewPrediction> pred = TrainingForward(model_, images);
  RelativePoseLoss loss = ComputeRelativePoseLoss(targets, pred, loss_options_);
  ApplyGradients(loss.total, &stats);
  stats.loss = loss.total.item<double>();
  stats.trans = loss.trans.item<double>();
  stats.rot = loss.rot.item<double>();
  if (loss_out != nullptr) *loss_out = std::move(loss);
  return stats;
}

StepStats Trainer::StepBackbone(const std::vector<torch::Tensor>& images, const std::vector<BackboneTarget>& targets,
                                const torch::Tensor& is_metric, double epoch_f, Cut3rLoss* loss_out) {
  SCAL3R_THROW_CHECK(stage_ == TrainStage::kBackbone) << "Trainer::StepBackbone is the backbone stage's";
  StepStats stats;
  SetLearningRate(epoch_f, &stats);
  const std::vector<BackbonePrediction> pred = BackboneTrainingForward(model_, images);
  Cut3rLoss loss = Cut3rTrainingLoss(targets, pred, is_metric, backbone_options_.loss);
  ApplyGradients(loss.total, &stats);
  stats.loss = loss.total.item<double>();
  stats.points = loss.conf_points.item<double>();
  stats.pose = loss.pose.item<double>();
  stats.rgb = loss.rgb.item<double>();
  if (loss_out != nullptr) *loss_out = std::move(loss);
  return stats;
}

void Trainer::SaveCheckpoint(const std::filesystem::path& path, const std::string& model_string,
                             const nlohmann::json& extra) const {
  int64_t adam_steps = 0;
  const std::vector<SafetensorsEntry> entries = AdamWCheckpointEntries(trainable_, *optimizer_, &adam_steps);
  nlohmann::json meta = extra;
  meta["step"] = step_;
  meta["adam_steps"] = adam_steps;
  WriteSafetensors(path, entries, {{"model", model_string}, {"scal3r_train", meta.dump()}});
}

nlohmann::json Trainer::LoadCheckpoint(const std::filesystem::path& path) {
  const Checkpoint ckpt = scal3r::LoadCheckpoint(path);
  nlohmann::json meta;
  for (const auto& [k, v] : ckpt.metadata) {
    if (k == "scal3r_train") meta = nlohmann::json::parse(v);
  }
  SCAL3R_THROW_CHECK(meta.is_object()) << path.string() << ": not a scal3r training checkpoint (no scal3r_train metadata)";
  RestoreAdamWCheckpoint(ckpt, path, trainable_, meta.value("adam_steps", int64_t{0}), optimizer_.get());
  step_ = meta.value("step", int64_t{0});
  return meta;
}

}  // namespace train
}  // namespace scal3r
