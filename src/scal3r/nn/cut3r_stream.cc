#include "scal3r/nn/cut3r_stream.h"

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

Cut3rStream::Cut3rStream(Cut3rModel model, const Cut3rStreamOptions& options)
    : model_(std::move(model)), options_(options) {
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
  Cut3rFrameOutput out = model_->ForwardFrame(image, state_, memory_, use_pose_token,
                                              reference_tokens, options_.record_intermediates);
  pending_state_ = out.new_state;
  pending_memory_ = out.new_mem;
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

}  // namespace nn
}  // namespace scal3r
