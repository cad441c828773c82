#include "scal3r/nn/flop_counter.h"

#include <cstring>

#include <torch/torch.h>

namespace scal3r {
namespace nn {
namespace {

thread_local FlopCounter* t_counter = nullptr;
constexpr char kStagePrefix[] = "scal3r::";

// What a start callback tells its end callback.
struct Context : at::ObserverContext {
  enum Kind { kStage, kCounted } kind;
  std::string previous_stage;
  explicit Context(Kind k) : kind(k) {}
};

double Product(c10::IntArrayRef v, size_t from = 0) {
  double p = 1;
  for (size_t i = from; i < v.size(); ++i) p *= static_cast<double>(v[i]);
  return p;
}

// Whether inputs [first, first + n) are tensors of the given ranks (the callbacks run before the op
// checks its arguments: a malformed call is left to the op's own error, counted as 0).
bool Ranks(c10::ArrayRef<const c10::IValue> in, size_t first, std::initializer_list<size_t> ranks) {
  size_t i = first;
  for (const size_t rank : ranks) {
    if (i >= in.size() || !in[i].isTensor() || in[i].toTensor().dim() != static_cast<int64_t>(rank)) return false;
    ++i;
  }
  return true;
}

// FLOPs of a counted op from its inputs; < 0 if the op is not one of them.
double OpFlops(const char* name, c10::ArrayRef<const c10::IValue> in) {
  const auto sizes = [&](size_t i) { return in[i].toTensor().sizes(); };
  if (std::strcmp(name, "aten::mm") == 0) {  // [M, K] x [K, N]
    if (!Ranks(in, 0, {2, 2})) return 0;
    return 2.0 * sizes(0)[0] * sizes(0)[1] * sizes(1)[1];
  }
  if (std::strcmp(name, "aten::addmm") == 0) {  // bias, [M, K], [K, N]
    if (!Ranks(in, 1, {2, 2})) return 0;
    return 2.0 * sizes(1)[0] * sizes(1)[1] * sizes(2)[1];
  }
  if (std::strcmp(name, "aten::bmm") == 0) {  // [B, M, K] x [B, K, N]
    if (!Ranks(in, 0, {3, 3})) return 0;
    return 2.0 * sizes(0)[0] * sizes(0)[1] * sizes(0)[2] * sizes(1)[2];
  }
  if (std::strcmp(name, "aten::baddbmm") == 0) {  // self, [B, M, K], [B, K, N]
    if (!Ranks(in, 1, {3, 3})) return 0;
    return 2.0 * sizes(1)[0] * sizes(1)[1] * sizes(1)[2] * sizes(2)[2];
  }
  if (std::strcmp(name, "aten::convolution") == 0) {
    // input [N, C, *in], weight [O, C / g, *k] (transposed: [C, O / g, *k]), bias, stride, padding,
    // dilation, transposed, output_padding, groups.
    if (in.size() < 9 || !in[0].isTensor() || !in[1].isTensor()) return 0;
    const auto x = sizes(0), w = sizes(1);
    if (x.size() < 3 || w.size() != x.size()) return 0;
    const bool transposed = in[6].toBool();
    if (transposed) return 2.0 * x[0] * Product(x, 1) * Product(w, 1);  // every input times its taps
    const std::vector<int64_t> stride = in[3].toIntVector(), padding = in[4].toIntVector(),
                               dilation = in[5].toIntVector();
    if (stride.empty() || padding.empty() || dilation.empty()) return 0;
    double out = 1;
    for (size_t d = 2; d < x.size(); ++d) {
      const size_t i = d - 2;
      const int64_t s = stride[std::min(i, stride.size() - 1)], p = padding[std::min(i, padding.size() - 1)],
                    dl = dilation[std::min(i, dilation.size() - 1)];
      out *= static_cast<double>((x[d] + 2 * p - dl * (w[d] - 1) - 1) / s + 1);
    }
    return 2.0 * x[0] * w[0] * out * Product(w, 1);
  }
  return -1;
}

}  // namespace

struct FlopCounterAccess {
  static std::unique_ptr<at::ObserverContext> Start(const at::RecordFunction& fn) {
    FlopCounter* c = t_counter;
    if (c == nullptr) return nullptr;
    const char* name = fn.name();
    if (fn.scope() == at::RecordScope::USER_SCOPE) {
      if (std::strncmp(name, kStagePrefix, sizeof(kStagePrefix) - 1) != 0) return nullptr;
      auto ctx = std::make_unique<Context>(Context::kStage);
      ctx->previous_stage = c->current_stage_;
      c->current_stage_ = name + sizeof(kStagePrefix) - 1;
      return ctx;
    }
    if (c->depth_ > 0) {
      // Inside a counted op: count nothing, but keep the nesting of counted ones.
      if (OpFlops(name, fn.inputs()) < 0) return nullptr;
      ++c->depth_;
      return std::make_unique<Context>(Context::kCounted);
    }
    const double flops = OpFlops(name, fn.inputs());
    if (flops < 0) return nullptr;
    c->by_stage_[c->current_stage_] += flops;
    ++c->depth_;
    return std::make_unique<Context>(Context::kCounted);
  }

  static void End(const at::RecordFunction&, at::ObserverContext* base) {
    FlopCounter* c = t_counter;
    if (c == nullptr || base == nullptr) return;
    auto* ctx = static_cast<Context*>(base);
    if (ctx->kind == Context::kStage) {
      c->current_stage_ = ctx->previous_stage;
    } else {
      --c->depth_;
    }
  }
};

void StageScope::Begin(const char* name) {
  scope_.reset();  // ends the previous stage first
  scope_ = std::make_unique<at::RecordFunction>(at::RecordScope::USER_SCOPE);
  if (scope_->isActive()) scope_->before(std::string(kStagePrefix) + name);
}

FlopCounter::FlopCounter() : previous_(t_counter) {
  t_counter = this;
  handle_ = at::addThreadLocalCallback(
      at::RecordFunctionCallback(&FlopCounterAccess::Start, &FlopCounterAccess::End)
          .needsInputs(true)
          .scopes({at::RecordScope::FUNCTION, at::RecordScope::USER_SCOPE}));
}

FlopCounter::~FlopCounter() {
  at::removeCallback(handle_);
  t_counter = previous_;
}

double FlopCounter::total() const {
  double sum = 0;
  for (const auto& [name, flops] : by_stage_) sum += flops;
  return sum;
}

double FlopCounter::stage(const std::string& name) const {
  const auto it = by_stage_.find(name);
  return it == by_stage_.end() ? 0.0 : it->second;
}

}  // namespace nn
}  // namespace scal3r
