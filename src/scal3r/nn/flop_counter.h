// Counts the floating-point operations of the matrix products and convolutions libtorch runs on
// this thread (2 per multiply-add: mm, addmm, bmm, baddbmm, convolution incl. transposed), split by
// the named stage scopes (StageScope) they run in. For benchmarks: the achieved GFLOP/s of a stage
// against the GEMM rate of the same process. An op nested in a counted op (autocast's re-dispatch
// of the same product in the lower type) is counted once. Not counted: matrix-vector products
// (mv, addmv, dot, addbmm) and ops dispatched on other threads (autograd's backward, workers).
#pragma once

#include <map>
#include <memory>
#include <string>

#include <ATen/record_function.h>

namespace scal3r {
namespace nn {

// Marks a stage of a forward pass ("encoder", ...) for a FlopCounter (and libtorch's profiler:
// a user scope "scal3r::<name>"). Costs nothing when nobody observes. Begin() ends the previous
// stage of this scope object.
class StageScope {
 public:
  StageScope() = default;
  explicit StageScope(const char* name) { Begin(name); }
  void Begin(const char* name);
  void End() { scope_.reset(); }

 private:
  std::unique_ptr<at::RecordFunction> scope_;
};

class FlopCounter {
 public:
  FlopCounter();  // counts from here on this thread until destroyed
  ~FlopCounter();
  FlopCounter(const FlopCounter&) = delete;
  FlopCounter& operator=(const FlopCounter&) = delete;

  // Operations per stage name ("" outside any stage).
  const std::map<std::string, double>& by_stage() const { return by_stage_; }
  double total() const;
  double stage(const std::string& name) const;

 private:
  friend struct FlopCounterAccess;
  at::CallbackHandle handle_ = 0;
  FlopCounter* previous_ = nullptr;
  std::map<std::string, double> by_stage_;
  std::string current_stage_;
  int depth_ = 0;  // counted ops in progress
};

}  // namespace nn
}  // namespace scal3r
