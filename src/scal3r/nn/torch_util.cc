#include "scal3r/nn/torch_util.h"

#include <cstring>
#include <set>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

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

TensorView ViewOfTensor(const torch::Tensor& tensor) {
  auto owned = std::make_shared<torch::Tensor>(tensor.detach().cpu().contiguous().clone());
  TensorView v;
  switch (owned->scalar_type()) {
    case torch::kFloat32: v.dtype = DType::kFloat32; break;
    case torch::kFloat64: v.dtype = DType::kFloat64; break;
    case torch::kFloat16: v.dtype = DType::kFloat16; break;
    case torch::kBFloat16: v.dtype = DType::kBFloat16; break;
    case torch::kInt64: v.dtype = DType::kInt64; break;
    case torch::kInt32: v.dtype = DType::kInt32; break;
    case torch::kUInt8: v.dtype = DType::kUInt8; break;
    case torch::kBool: v.dtype = DType::kBool; break;
    default: SCAL3R_THROW() << "no safetensors dtype for " << owned->scalar_type();
  }
  v.shape = owned->sizes().vec();
  v.strides = owned->strides().vec();
  v.storage_offset = 0;
  v.storage_data = static_cast<const uint8_t*>(owned->data_ptr());
  v.storage_numel = owned->numel();
  v.owner = owned;
  return v;
}

void SetComputeThreads(int threads) {
  SCAL3R_THROW_CHECK(threads >= 1) << "threads: " << threads << " (expected >= 1)";
  torch::set_num_threads(threads);
  SetOpenBlasThreads(threads);
}

int64_t CountParameters(const torch::nn::Module& module) {
  std::set<const void*> seen;
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) {
    if (seen.insert(p.unsafeGetTensorImpl()).second) n += p.numel();
  }
  return n;
}

void PutTensor(BinaryWriter& w, const torch::Tensor& tensor) {
  w.Put<uint8_t>(tensor.defined());
  if (!tensor.defined()) return;
  const torch::Tensor t = tensor.cpu();
  w.Put<int32_t>(static_cast<int32_t>(t.scalar_type()));
  w.PutVector(t.sizes().vec());
  w.PutVector(t.strides().vec());
  const torch::Tensor c = t.contiguous();
  w.PutBytes(c.data_ptr(), c.nbytes());
}

torch::Tensor GetTensor(BinaryReader& r, const torch::Device& device) {
  if (r.Get<uint8_t>() == 0) return torch::Tensor();
  const int32_t type = r.Get<int32_t>();
  SCAL3R_THROW_CHECK(type >= 0 && type < static_cast<int32_t>(torch::ScalarType::NumOptions))
      << r.name() << ": unknown tensor dtype " << type;
  const torch::ScalarType dtype = static_cast<torch::ScalarType>(type);
  const std::vector<int64_t> sizes = r.GetVector<int64_t>();
  const std::vector<int64_t> strides = r.GetVector<int64_t>();
  SCAL3R_THROW_CHECK(sizes.size() == strides.size()) << r.name() << ": tensor with " << sizes.size() << " sizes and "
                                                     << strides.size() << " strides";
  uint64_t bytes = c10::elementSize(dtype);
  for (size_t d = 0; d < sizes.size(); ++d) {
    SCAL3R_THROW_CHECK(sizes[d] >= 0 && strides[d] >= 0 && (sizes[d] == 0 || bytes <= r.remaining() / sizes[d]))
        << r.name() << ": a tensor of sizes " << torch::IntArrayRef(sizes) << " does not fit in the file";
    bytes *= static_cast<uint64_t>(sizes[d]);
  }
  torch::Tensor c = torch::empty(sizes, torch::TensorOptions().dtype(dtype));
  r.GetBytes(c.data_ptr(), c.nbytes());
  torch::Tensor t = torch::empty_strided(sizes, strides, torch::TensorOptions().dtype(dtype).device(device));
  t.copy_(c);
  return t;
}

}  // namespace nn
}  // namespace scal3r
