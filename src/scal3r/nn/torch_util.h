// Conversions between io/ tensor views and torch::Tensor (libtorch is only used in nn/ and up).
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include <torch/torch.h>

#include "scal3r/io/tensor_view.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {
namespace nn {

// torch dtype of an io dtype.
torch::Dtype TorchDtype(DType dtype);

// A CPU tensor with the view's dtype, shape and values. The bytes are copied (checkpoint views
// may be unaligned and must outlive no file), laid out contiguously.
torch::Tensor TensorFromView(const TensorView& view);

// A view of `tensor`'s values as a contiguous CPU copy (float32, float64, int64, uint8/bool,
// float16, bfloat16 as they are) that the view keeps alive: for writing safetensors.
TensorView ViewOfTensor(const torch::Tensor& tensor);

// Every tensor of a checkpoint file (see io/checkpoint.h), by key, as CPU tensors.
std::map<std::string, torch::Tensor> LoadTensorMap(const std::filesystem::path& path);

// A tensor in a run checkpoint (util/binary_archive.h): dtype, sizes, strides and values, exactly;
// undefined tensors too. GetTensor restores the same strides (a layout some kernels read
// differently) on `device`.
void PutTensor(BinaryWriter& w, const torch::Tensor& tensor);
torch::Tensor GetTensor(BinaryReader& r, const torch::Device& device);

// Threads for the whole process's compute: libtorch's intra-op pool and OpenBLAS's own threads
// (libtorch's float32 matrix products run in OpenBLAS, which does not follow libtorch's setting).
void SetComputeThreads(int threads);

// Parameters of a module, each tensor once (weights two heads share count once).
int64_t CountParameters(const torch::nn::Module& module);

}  // namespace nn
}  // namespace scal3r
