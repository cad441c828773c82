#include "scal3r/nn/precision.h"

#include <ATen/autocast_mode.h>
#include <torch/library.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

// libtorch 1.13's CPU autocast leaves layer_norm to run in its input's type, and its CPU kernel
// wants the weights in that type too: with bfloat16 activations and float32 weights it throws.
// Under CPU autocast, layer norms run in float32 (as CUDA autocast does): input and affine
// parameters cast up, autocast off for the call.
at::Tensor LayerNormFp32(const at::Tensor& input, at::IntArrayRef normalized_shape, const c10::optional<at::Tensor>& weight,
                         const c10::optional<at::Tensor>& bias, double eps, bool cudnn_enable) {
  c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::DispatchKey::AutocastCPU);
  auto up = [](const c10::optional<at::Tensor>& t) -> c10::optional<at::Tensor> {
    if (!t.has_value() || !t->defined()) return t;
    return t->to(at::kFloat);
  };
  return at::layer_norm(input.to(at::kFloat), normalized_shape, up(weight), up(bias), eps, cudnn_enable);
}

}  // namespace

Precision PrecisionFromString(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  if (name == "fp16") return Precision::kFp16;
  SCAL3R_THROW() << "unknown precision '" << name << "' (fp32, bf16, fp16)";
}

const char* ToString(Precision precision) {
  switch (precision) {
    case Precision::kFp32:
      return "fp32";
    case Precision::kBf16:
      return "bf16";
    case Precision::kFp16:
      return "fp16";
  }
  return "fp32";
}

void CheckPrecision(Precision precision, const torch::Device& device) {
  SCAL3R_THROW_CHECK(precision != Precision::kFp16 || device.is_cuda())
      << "precision fp16 needs a CUDA device (on the CPU use bf16)";
}

AutocastScope::AutocastScope(Precision precision, const torch::Device& device) {
  CheckPrecision(precision, device);
  if (precision == Precision::kFp32) return;
  active_ = true;
  cuda_ = device.is_cuda();
  const at::ScalarType dtype = precision == Precision::kBf16 ? at::kBFloat16 : at::kHalf;
  if (cuda_) {
    was_enabled_ = at::autocast::is_enabled();
    was_dtype_ = at::autocast::get_autocast_gpu_dtype();
    at::autocast::set_enabled(true);
    at::autocast::set_autocast_gpu_dtype(dtype);
  } else {
    was_enabled_ = at::autocast::is_cpu_enabled();
    was_dtype_ = at::autocast::get_autocast_cpu_dtype();
    at::autocast::set_cpu_enabled(true);
    at::autocast::set_autocast_cpu_dtype(dtype);
  }
}

AutocastScope::~AutocastScope() {
  if (!active_) return;
  if (cuda_) {
    at::autocast::set_enabled(was_enabled_);
    at::autocast::set_autocast_gpu_dtype(was_dtype_);
  } else {
    at::autocast::set_cpu_enabled(was_enabled_);
    at::autocast::set_autocast_cpu_dtype(was_dtype_);
  }
  if (!was_enabled_) at::autocast::clear_cache();
}

}  // namespace nn
}  // namespace scal3r

TORCH_LIBRARY_IMPL(aten, AutocastCPU, m) { m.impl("layer_norm", TORCH_FN(scal3r::nn::LayerNormFp32)); }
