// Plain tensor views into checkpoint files: dtype, shape, strides and a data pointer plus the
// owner that keeps the bytes alive. io/ stays free of libtorch; nn/ wraps views as torch::Tensor.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace scal3r {

// The dtypes torch checkpoints and safetensors files carry.
enum class DType { kFloat32, kFloat16, kBFloat16, kFloat64, kInt64, kInt32, kUInt8, kBool };

// torch's names: "float32", "float16", "bfloat16", "float64", "int64", "int32", "uint8", "bool".
std::string DTypeName(DType dtype);
// Bytes per element.
size_t DTypeSize(DType dtype);
// torch storage class name ("FloatStorage", ...) -> dtype; false if unknown.
bool DTypeFromStorageClass(const std::string& name, DType* dtype);
// safetensors tag ("F32", "F16", "BF16", "F64", "I64", "I32", "U8", "BOOL") <-> dtype.
bool DTypeFromSafetensorsTag(const std::string& tag, DType* dtype);
std::string SafetensorsTag(DType dtype);

// Float conversions of the 16-bit formats (IEEE half, bfloat16), exact.
double HalfToDouble(uint16_t bits);
// float -> IEEE half, rounded to nearest even (overflow to infinity).
uint16_t FloatToHalf(float value);
double BFloat16ToDouble(uint16_t bits);

struct TensorView {
  DType dtype = DType::kFloat32;
  std::vector<int64_t> shape;    // elements per dimension, row-major
  std::vector<int64_t> strides;  // in elements, same length as shape
  int64_t storage_offset = 0;    // in elements, into the storage
  // The storage: `storage_numel` elements of `dtype` starting at `storage_data` (possibly
  // unaligned; read elements with memcpy). All views of one storage share it.
  const uint8_t* storage_data = nullptr;
  int64_t storage_numel = 0;
  std::shared_ptr<const void> owner;  // keeps storage_data alive

  int64_t numel() const;
  int64_t nbytes() const { return numel() * static_cast<int64_t>(DTypeSize(dtype)); }
  int64_t dim() const { return static_cast<int64_t>(shape.size()); }
  // True when the elements are dense in row-major order (C-contiguous strides).
  bool IsContiguous() const;
  // Pointer to the first element of the view.
  const uint8_t* data() const {
    return storage_data + storage_offset * static_cast<int64_t>(DTypeSize(dtype));
  }
  // Element `k` of the view in row-major order, converted to double (bool: 0 or 1).
  double ElementAsDouble(int64_t k) const;
  // Sum of all elements in float64, in row-major order (bool: number of true values).
  double SumFloat64() const;
  // The view's bytes made contiguous (row-major, native little-endian layout).
  std::vector<uint8_t> ContiguousBytes() const;
  // Throws scal3r::Error (prefixed with `what`) unless every element lies inside the storage,
  // strides are non-negative and sizes are consistent.
  void Validate(const std::string& what) const;
};

// C-order strides of `shape` (numpy's rule: the product of the later sizes, so [2, 0] -> [0, 1]).
std::vector<int64_t> ContiguousStrides(const std::vector<int64_t>& shape);

}  // namespace scal3r
