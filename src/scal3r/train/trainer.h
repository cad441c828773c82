// The two training stages on one optimiser:
// - relative pose (Scal3R, scal3r-cut3r.md 5.2-5.4): a frozen CUT3R backbone; only
//   relative_pose_token, prev_pose_proj and the relative-pose head require grad; the training
//   forward runs the decoder recurrently over the views with full state updates, view i querying
//   every earlier view (k = 0 = view i - 1, features detached);
// - backbone (CUT3R's own objective, cut3r-training.md, train/backbone_training.h): every tensor
//   the image-only objective reaches, full BPTT through the state over the views.
// Both: AdamW with the reference's parameter groups, grad-norm clipping, per-iteration warm-up +
// cosine LR; checkpoints as safetensors that resume training and load in `scal3r run`.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/train/backbone_training.h"
#include "scal3r/train/cut3r_loss.h"
#include "scal3r/train/relpose_loss.h"

namespace scal3r {
namespace train {

enum class TrainStage { kRelativePose, kBackbone };
// "relpose" / "backbone"; ParseTrainStage throws scal3r::Error naming anything else.
std::string TrainStageName(TrainStage stage);
TrainStage ParseTrainStage(const std::string& name);

// The trainable tensors by state-dict name (in named_parameters order); every other parameter is
// set to requires_grad false, these to true. Throws when the model has no relative-pose queries.
NamedTensors SetTrainable(nn::Cut3rModel& model);

struct OptimizerOptions {
  double lr = 1e-4;
  double min_lr = 1e-6;
  double warmup_epochs = 5.0;
  double epochs = 40.0;
  double weight_decay = 0.05;
  double beta1 = 0.9, beta2 = 0.95, eps = 1e-8;
  double clip_grad_norm = 1.0;  // <= 0: no clipping
  bool Check() const;
};

// misc.adjust_learning_rate: lr * e / warmup during warm-up, then cosine to min_lr at `epochs`;
// e = epoch + iteration / iterations_per_epoch.
double LearningRate(double epoch_f, const OptimizerOptions& options);

// misc.get_parameter_groups: group 0 (weight decay) = tensors with more than one dimension whose
// name does not end in ".bias"; group 1 (no decay) = the rest. Names per group, in order.
std::pair<std::vector<std::string>, std::vector<std::string>> ParameterGroups(const NamedTensors& trainable);

// The reference's training forward. images[i]: [B, 3, H, W] in [-1, 1] of view i.
std::vector<ViewPrediction> TrainingForward(nn::Cut3rModel& model, const std::vector<torch::Tensor>& images);

struct BackboneStageOptions {
  bool freeze_encoder = false;  // the reference's freeze='encoder' (its later stages)
  Cut3rLossOptions loss;
  bool Check() const { return loss.Check(); }
};

struct StepStats {
  double loss = 0.0, trans = 0.0, rot = 0.0;  // relative-pose stage
  double points = 0.0, pose = 0.0, rgb = 0.0;  // backbone stage: the terms of Cut3rLoss
  double lr = 0.0;
  double grad_norm = 0.0;  // before clipping
  double clip_coef = 1.0;
  double reduce_s = 0.0;  // in the gradient hook
};

// AdamW over the trainable tensors with the two parameter groups.
class Trainer {
 public:
  // The relative-pose stage.
  Trainer(nn::Cut3rModel model, const OptimizerOptions& options, const RelativePoseLossOptions& loss = {});
  // The backbone stage.
  Trainer(nn::Cut3rModel model, const OptimizerOptions& options, const BackboneStageOptions& backbone);

  // One iteration at fractional epoch `epoch_f`: LR, forward, loss, backward, clipping, AdamW
  // step, zero grad. The loss breakdown of the forward is returned through *loss when not null.
  StepStats Step(const std::vector<torch::Tensor>& images, const std::vector<ViewTarget>& targets, double epoch_f,
                 RelativePoseLoss* loss = nullptr);
  // The backbone stage's iteration: BackboneTrainingForward, Cut3rTrainingLoss (is_metric: [B]
  // bool), the same update.
  StepStats StepBackbone(const std::vector<torch::Tensor>& images, const std::vector<BackboneTarget>& targets,
                         const torch::Tensor& is_metric, double epoch_f, Cut3rLoss* loss = nullptr);
  TrainStage stage() const { return stage_; }
  // Called with the trainable tensors after backward and before clipping (data-parallel training:
  // the all-reduce that averages their gradients over the processes); returns seconds spent, which
  // StepStats::reduce_s reports.
  void set_gradient_hook(std::function<double(const NamedTensors&)> hook) { gradient_hook_ = std::move(hook); }

  nn::Cut3rModel& model() { return model_; }
  const NamedTensors& trainable() const { return trainable_; }
  torch::optim::AdamW& optimizer() { return *optimizer_; }
  int64_t step() const { return step_; }

  // Trainable tensors ("param/<name>"), AdamW moments ("exp_avg/<name>", "exp_avg_sq/<name>"),
  // and metadata: "model" (the model string, so that the file alone names the architecture),
  // "scal3r_train" (JSON: step, epoch_f, adam step count, options). Written atomically.
  void SaveCheckpoint(const std::filesystem::path& path, const std::string& model_string,
                      const nlohmann::json& extra) const;
  // Restores what SaveCheckpoint wrote; returns its "scal3r_train" JSON. Throws naming the file
  // and key for a missing tensor or a shape mismatch.
  nlohmann::json LoadCheckpoint(const std::filesystem::path& path);

 private:
  void SetUpOptimizer();
  // Sets the LR for epoch_f into stats and the optimiser.
  void SetLearningRate(double epoch_f, StepStats* stats);
  // zero_grad, backward, clipping (stats: grad norm, clip factor), AdamW step, zero_grad.
  void ApplyGradients(const torch::Tensor& loss, StepStats* stats);

  nn::Cut3rModel model_;
  OptimizerOptions options_;
  TrainStage stage_ = TrainStage::kRelativePose;
  RelativePoseLossOptions loss_options_;
  BackboneStageOptions backbone_options_;
  NamedTensors trainable_;
  std::vector<std::string> decay_, no_decay_;
  std::unique_ptr<torch::optim::AdamW> optimizer_;
  std::function<double(const NamedTensors&)> gradient_hook_;
  int64_t step_ = 0;
};

}  // namespace train
}  // namespace scal3r
