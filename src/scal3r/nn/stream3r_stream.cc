#include "scal3r/nn/stream3r_stream.h"

#include "scal3r/nn/torch_util.h"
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

namespace {

void PutKv(BinaryWriter& w, const KvPair& kv) {
  PutTensor(w, kv.k);
  PutTensor(w, kv.v);
  // The spare capacity of the buffer k and v are views of (0: none).
  const bool in_buffer = kv.k.defined() && kv.k_buf.defined() && kv.k.data_ptr() == kv.k_buf.data_ptr() &&
                         kv.v.data_ptr() == kv.v_buf.data_ptr();
  w.Put<int64_t>(in_buffer ? kv.k_buf.size(2) : 0);
}

KvPair GetKv(BinaryReader& r, const torch::Device& device) {
  KvPair kv;
  kv.k = GetTensor(r, device);
  kv.v = GetTensor(r, device);
  const int64_t capacity = r.Get<int64_t>();
  if (capacity > 0 && kv.k.defined()) {
    SCAL3R_THROW_CHECK(kv.k.dim() == 4 && kv.v.defined() && kv.v.sizes() == kv.k.sizes() && capacity >= kv.k.size(2) &&
                       capacity <= 2 * kv.k.size(2) + 4096)
        << r.name() << ": KV cache buffer of " << capacity << " tokens for a cache of " << kv.k.sizes();
    std::vector<int64_t> shape = kv.k.sizes().vec();
    shape[2] = capacity;
    kv.k_buf = torch::empty(shape, kv.k.options());
    kv.v_buf = torch::empty(shape, kv.v.options());
    kv.k_buf.narrow(2, 0, kv.k.size(2)).copy_(kv.k);
    kv.v_buf.narrow(2, 0, kv.v.size(2)).copy_(kv.v);
    kv.k = kv.k_buf.narrow(2, 0, kv.k.size(2));
    kv.v = kv.v_buf.narrow(2, 0, kv.v.size(2));
  }
  return kv;
}

}  // namespace

void Stream3rStream::Save(BinaryWriter& w) const {
  SCAL3R_THROW_CHECK(!has_pending_) << "Stream3rStream::Save with a step neither committed nor discarded";
  w.Tag("stream3r_stream");
  w.Put<int64_t>(num_steps_);
  w.Put<int64_t>(tokens_per_frame_);
  w.Put<int64_t>(cache_.num_frames);
  for (const std::vector<KvPair>* kvs : {&cache_.aggregator, &cache_.camera}) {
    w.Put<uint64_t>(kvs->size());
    for (const KvPair& kv : *kvs) PutKv(w, kv);
  }
}

void Stream3rStream::Load(BinaryReader& r) {
  r.Expect("stream3r_stream");
  const torch::Device device = model_->aggregator->camera_token.device();
  num_steps_ = r.Get<int64_t>();
  tokens_per_frame_ = r.Get<int64_t>();
  cache_ = Stream3rCache();
  cache_.num_frames = r.Get<int64_t>();
  for (std::vector<KvPair>* kvs : {&cache_.aggregator, &cache_.camera}) {
    const uint64_t n = r.GetCount(3);
    for (uint64_t i = 0; i < n; ++i) kvs->push_back(GetKv(r, device));
  }
  Discard();
}

}  // namespace nn
}  // namespace scal3r
