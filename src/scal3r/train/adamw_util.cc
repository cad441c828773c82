#include "scal3r/train/adamw_util.h"

#include <cmath>

#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace train {
namespace {

// libtorch keys its optimiser state by the parameter's TensorImpl address.
std::string StateKey(const torch::Tensor& p) { return c10::guts::to_string(p.unsafeGetTensorImpl()); }

}  // namespace

GradientClip ClipGradientNorm(const NamedTensors& tensors, double max_norm, int64_t step) {
  std::vector<torch::Tensor> norms;
  for (const auto& [name, p] : tensors) {
    if (p.grad().defined()) norms.push_back(p.grad().detach().norm(2));
  }
  SCAL3R_THROW_CHECK(!norms.empty()) << "no gradient reached the trainable tensors";
  const torch::Tensor total = torch::stack(norms).norm(2);
  GradientClip clip;
  clip.norm = total.item<double>();
  SCAL3R_THROW_CHECK(std::isfinite(clip.norm)) << "non-finite gradient norm at step " << step;
  if (max_norm > 0.0) {
    const torch::Tensor coef = (max_norm / (total + 1e-6)).clamp_max(1.0);
    clip.coef = coef.item<double>();
    for (const auto& [name, p] : tensors) {
      if (p.grad().defined()) p.grad().detach().mul_(coef);
    }
  }
  return clip;
}

std::vector<SafetensorsEntry> AdamWCheckpointEntries(const NamedTensors& tensors, const torch::optim::AdamW& optimizer,
                                                     int64_t* adam_steps) {
  std::vector<SafetensorsEntry> entries;
  *adam_steps = 0;
  for (const auto& [name, p] : tensors) {
    entries.push_back({"param/" + name, nn::ViewOfTensor(p)});
    const auto it = optimizer.state().find(StateKey(p));
    if (it == optimizer.state().end()) continue;
    const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
    entries.push_back({"exp_avg/" + name, nn::ViewOfTensor(s.exp_avg())});
    entries.push_back({"exp_avg_sq/" + name, nn::ViewOfTensor(s.exp_avg_sq())});
    *adam_steps = s.step();
  }
  return entries;
}

void RestoreAdamWCheckpoint(const Checkpoint& checkpoint, const std::filesystem::path& path,
                            const NamedTensors& tensors, int64_t adam_steps, torch::optim::AdamW* optimizer) {
  torch::NoGradGuard no_grad;
  for (const auto& [name, p] : tensors) {
    const CheckpointTensor* t = checkpoint.FindTensor("param/" + name);
    SCAL3R_THROW_CHECK(t != nullptr) << path.string() << ": no tensor param/" << name;
    SCAL3R_THROW_CHECK(t->view.shape == p.sizes().vec()) << path.string() << ": param/" << name << " has another shape";
    torch::Tensor target = p;
    target.copy_(nn::TensorFromView(t->view).to(p.device()));
    const CheckpointTensor* m = checkpoint.FindTensor("exp_avg/" + name);
    const CheckpointTensor* v = checkpoint.FindTensor("exp_avg_sq/" + name);
    if (m == nullptr || v == nullptr || adam_steps <= 0) continue;
    auto state = std::make_unique<torch::optim::AdamWParamState>();
    state->step(adam_steps);
    state->exp_avg(nn::TensorFromView(m->view).to(p.device()));
    state->exp_avg_sq(nn::TensorFromView(v->view).to(p.device()));
    optimizer->state()[StateKey(p)] = std::move(state);
  }
}

}  // namespace train
}  // namespace scal3r
