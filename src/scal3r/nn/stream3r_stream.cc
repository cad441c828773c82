#include "scal3r/nn/stream3r_stream.h"

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

bool Stream3rStreamOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(window, 0);
  return true;
}

Stream3rStream::Stream3rStream(Stream3rModel model, const Stream3rStreamOptions& options)
    : model_(std::move(model)), options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid Stream3rStreamOptions";
}

Stream3rFrameOutput Stream3rStream::Step(const torch::Tensor& image, const std::vector<torch::Tensor>& refs,
                                         Stream3rTimings* timings) {
  c10::InferenceMode guard;
  Stream3rFrameOutput out =
      model_->ForwardFrame(image, cache_, refs, options_.record_intermediates, options_.compute_maps, timings);
  pending_ = out.cache;
  has_pending_ = true;
  tokens_per_frame_ = model_->config.TokensPerFrame(image.size(2), image.size(3));
  ++num_steps_;
  return out;
}

void Stream3rStream::Commit() {
  SCAL3R_THROW_CHECK(has_pending_) << "Commit without a Step";
  cache_ = pending_.Trimmed(options_.window, tokens_per_frame_);
  pending_ = Stream3rCache();
  has_pending_ = false;
}

void Stream3rStream::Discard() {
  pending_ = Stream3rCache();
  has_pending_ = false;
}

void Stream3rStream::Reset() {
  cache_ = Stream3rCache();
  Discard();
}

}  // namespace nn
}  // namespace scal3r
