#include "scal3r/nn/cut3r_stream.h"

#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

Cut3rStream::Cut3rStream(Cut3rModel model, const Cut3rStreamOptions& options)
    : model_(std::move(model)), options_(options) {
  SCAL3R_THROW_CHECK(options_.state_update.Check()) << "invalid state update options";
  c10::InferenceMode guard;
  init_state_ = model_->InitialState();
  init_memory_ = model_->pose_retriever->mem.detach().clone();
  state_ = init_state_;
  memory_ = init_memory_;
}

Cut3rFrameOutput Cut3rStream::Step(const torch::Tensor& image,
                                   const std::vector<torch::Tensor>& reference_tokens,
                                   bool reset_flag) {
  c10::InferenceMode guard;
  const bool use_pose_token = num_steps_ == 0 || (reset_flag && options_.pose_token_on_reset);
  const StateUpdateOptions& rule = options_.state_update;
  // TTT3R applies from the second view of the stream on (also after a reset: State A).
  const bool ttt3r = rule.ttt3r() && num_steps_ > 0;
  Cut3rForwardOptions forward;
  forward.record_intermediates = options_.record_intermediates;
  forward.state_attention = ttt3r && rule.mode == Ttt3rMode::kAttn;
  forward.timings = options_.timings;
  Cut3rFrameOutput out = model_->ForwardFrame(image, state_, memory_, use_pose_token, reference_tokens, forward);
  pending_state_ = out.new_state;
  pending_memory_ = out.new_mem;
  if (ttt3r) {
    torch::Tensor logit;  // [B, S] before the bias
    if (rule.mode == Ttt3rMode::kAttn) {
      out.ttt3r_signal = out.state_attention;
      logit = out.ttt3r_signal;
    } else {
      // How far each token moved: 1 - cos over the channels, state = the state entering the view.
      const torch::Tensor cosine = torch::cosine_similarity(out.new_state.to(torch::kFloat32),
                                                            state_.to(torch::kFloat32), -1, 1e-8);
      out.ttt3r_signal = 1 - cosine;
      logit = out.ttt3r_signal * rule.scale;
    }
    out.ttt3r_weight = torch::sigmoid(logit + rule.bias);  // [B, S]
    const torch::Tensor m = out.ttt3r_weight.unsqueeze(-1).to(out.new_state.scalar_type());
    pending_state_ = out.new_state * m + state_ * (1 - m);
  } else if (rule.ttt3r()) {
    out.ttt3r_weight = torch::ones({out.new_state.size(0), out.new_state.size(1)},
                                   out.new_state.options().dtype(torch::kFloat32));
  }
  ++num_steps_;
  return out;
}

void Cut3rStream::Commit() {
  SCAL3R_CHECK(pending_state_.defined()) << "Commit() without a pending step";
  state_ = pending_state_;
  memory_ = pending_memory_;
  Discard();
}

void Cut3rStream::Discard() {
  pending_state_ = torch::Tensor();
  pending_memory_ = torch::Tensor();
}

void Cut3rStream::Reset() {
  state_ = init_state_;
  memory_ = init_memory_;
  Discard();
}

void Cut3rStream::Restore(const Snapshot& snapshot) {
  state_ = snapshot.state;
  memory_ = snapshot.memory;
  num_steps_ = snapshot.num_steps;
  Discard();
}

void Cut3rStream::Save(BinaryWriter& w) const {
  SCAL3R_THROW_CHECK(!pending_state_.defined()) << "Cut3rStream::Save with a step neither committed nor discarded";
  w.Tag("cut3r_stream");
  w.Put<int64_t>(num_steps_);
  // The state is the initial one after a reset: saved as that (no copy), restored as the same tensor.
  const bool initial = state_.is_same(init_state_) && memory_.is_same(init_memory_);
  w.Put<uint8_t>(initial);
  if (initial) return;
  PutTensor(w, state_);
  PutTensor(w, memory_);
}

void Cut3rStream::Load(BinaryReader& r) {
  r.Expect("cut3r_stream");
  const torch::Device device = init_state_.device();
  Snapshot s;
  s.num_steps = r.Get<int64_t>();
  if (r.Get<uint8_t>() != 0) {
    s.state = init_state_;
    s.memory = init_memory_;
  } else {
    s.state = GetTensor(r, device);
    s.memory = GetTensor(r, device);
    SCAL3R_THROW_CHECK(s.state.sizes() == init_state_.sizes() && s.memory.sizes() == init_memory_.sizes())
        << r.name() << ": a CUT3R state " << s.state.sizes() << " and memory " << s.memory.sizes()
        << ", the model's are " << init_state_.sizes() << " and " << init_memory_.sizes() << " (another model?)";
  }
  Restore(s);
}

}  // namespace nn
}  // namespace scal3r
