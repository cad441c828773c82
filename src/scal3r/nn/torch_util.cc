#include "scal3r/nn/torch_util.h"

#include <cstring>

#include "scal3r/io/checkpoint.h"

namespace scal3r {
namespace nn {

torch::Dtype TorchDtype(DType dtype) {
  switch (dtype) {
    case DType::kFloat32:
      return torch::kFloat32;
    case DType::kFloat16:
      return torch::kFloat16;
    case DType::kBFloat16:
      return torch::kBFloat16;
    case DType::kFloat64:
      return torch::kFloat64;
    case DType::kInt64:
      return torch::kInt64;
    case DType::kInt32:
      return torch::kInt32;
    case DType::kUInt8:
      return torch::kUInt8;
    case DType::kBool:
      return torch::kBool;
  }
  return torch::kFloat32;
}

torch::Tensor TensorFromView(const TensorView& view) {
  torch::Tensor tensor = torch::empty(view.shape, torch::TensorOptions().dtype(TorchDtype(view.dtype)));
  const std::vector<uint8_t> bytes = view.ContiguousBytes();
  if (!bytes.empty()) std::memcpy(tensor.data_ptr(), bytes.data(), bytes.size());
  return tensor;
}

std::map<std::string, torch::Tensor> LoadTensorMap(const std::filesystem::path& path) {
  std::map<std::string, torch::Tensor> out;
  for (const CheckpointTensor& t : LoadCheckpoint(path).tensors) out[t.key] = TensorFromView(t.view);
  return out;
}

}  // namespace nn
}  // namespace scal3r
