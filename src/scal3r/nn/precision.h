// Compute precision of a forward pass: float32, or bfloat16 / float16 autocast (libtorch's
// autocast: matrix products and convolutions in the lower type with float32 accumulation, the
// ops autocast keeps in float32 in float32). What the pose graph reads stays float32: the
// relative-pose head runs outside autocast (cut3r_model.cc) and Backbone outputs are float32.
#pragma once

#include <string>

#include <torch/torch.h>

namespace scal3r {
namespace nn {

enum class Precision { kFp32, kBf16, kFp16 };

// "fp32" / "bf16" / "fp16"; throws scal3r::Error naming other values.
Precision PrecisionFromString(const std::string& name);
const char* ToString(Precision precision);

// Throws scal3r::Error for fp16 on a CPU device (libtorch's CPU autocast is bfloat16 only).
void CheckPrecision(Precision precision, const torch::Device& device);

// Autocast for `device`'s type in the scope (nothing for fp32); restores the previous settings
// and clears autocast's weight cache at the end.
class AutocastScope {
 public:
  AutocastScope(Precision precision, const torch::Device& device);
  ~AutocastScope();
  AutocastScope(const AutocastScope&) = delete;
  AutocastScope& operator=(const AutocastScope&) = delete;

 private:
  bool active_ = false, cuda_ = false, was_enabled_ = false;
  at::ScalarType was_dtype_ = at::kFloat;
};

}  // namespace nn
}  // namespace scal3r
