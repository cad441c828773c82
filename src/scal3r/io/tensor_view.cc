#include "scal3r/io/tensor_view.h"

#include <cmath>
#include <cstring>
#include <limits>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

struct DTypeInfo {
  DType dtype;
  const char* name;
  size_t size;
  const char* storage_class;
  const char* safetensors_tag;
};

constexpr DTypeInfo kDTypes[] = {
    {DType::kFloat32, "float32", 4, "FloatStorage", "F32"},
    {DType::kFloat16, "float16", 2, "HalfStorage", "F16"},
    {DType::kBFloat16, "bfloat16", 2, "BFloat16Storage", "BF16"},
    {DType::kFloat64, "float64", 8, "DoubleStorage", "F64"},
    {DType::kInt64, "int64", 8, "LongStorage", "I64"},
    {DType::kInt32, "int32", 4, "IntStorage", "I32"},
    {DType::kUInt8, "uint8", 1, "ByteStorage", "U8"},
    {DType::kBool, "bool", 1, "BoolStorage", "BOOL"},
};

const DTypeInfo& Info(DType dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (info.dtype == dtype) return info;
  }
  return kDTypes[0];
}

template <typename T>
T Load(const uint8_t* p) {
  T value;
  std::memcpy(&value, p, sizeof(T));
  return value;
}

// a * b for non-negative values; false on int64 overflow.
bool MulNoOverflow(int64_t a, int64_t b, int64_t* out) {
  if (a != 0 && b > std::numeric_limits<int64_t>::max() / a) return false;
  *out = a * b;
  return true;
}

}  // namespace

std::string DTypeName(DType dtype) { return Info(dtype).name; }
size_t DTypeSize(DType dtype) { return Info(dtype).size; }

bool DTypeFromStorageClass(const std::string& name, DType* dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (name == info.storage_class) {
      *dtype = info.dtype;
      return true;
    }
  }
  return false;
}

bool DTypeFromSafetensorsTag(const std::string& tag, DType* dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (tag == info.safetensors_tag) {
      *dtype = info.dtype;
      return true;
    }
  }
  return false;
}

std::string SafetensorsTag(DType dtype) { return Info(dtype).safetensors_tag; }

uint16_t FloatToHalf(float value) {
  // IEEE binary32 -> binary16, round to nearest even (bit by bit: clang has no _Float16 on
  // x86-64 without AVX-512 FP16 flags).
  uint32_t f = 0;
  std::memcpy(&f, &value, sizeof(f));
  const uint32_t sign = (f >> 16) & 0x8000u;
  const uint32_t abs = f & 0x7fffffffu;
  if (abs >= 0x7f800000u) {  // inf, nan (quiet, payload kept where it fits)
    return static_cast<uint16_t>(sign | 0x7c00u | (abs > 0x7f800000u ? 0x200u | ((abs >> 13) & 0x3ffu) : 0u));
  }
  if (abs >= 0x477ff000u) return static_cast<uint16_t>(sign | 0x7c00u);  // >= 65520 rounds to inf
  auto round = [](uint32_t kept, uint32_t rest, uint32_t half) {
    return kept + ((rest > half || (rest == half && (kept & 1u))) ? 1u : 0u);
  };
  if (abs < 0x38800000u) {  // below 2^-14: a subnormal half (or zero)
    if (abs < 0x33000000u) return static_cast<uint16_t>(sign);  // below 2^-25: zero
    const uint32_t mantissa = (abs & 0x7fffffu) | 0x800000u;
    const int shift = 126 - static_cast<int>(abs >> 23);  // 14 .. 24
    return static_cast<uint16_t>(
        sign | round(mantissa >> shift, mantissa & ((1u << shift) - 1u), 1u << (shift - 1)));
  }
  // Normal: rebias the exponent (127 -> 15); a carry out of the mantissa is the next exponent.
  return static_cast<uint16_t>(sign | round((abs - 0x38000000u) >> 13, abs & 0x1fffu, 0x1000u));
}

double HalfToDouble(uint16_t bits) {
  const int sign = (bits >> 15) & 1;
  const int exponent = (bits >> 10) & 0x1f;
  const int mantissa = bits & 0x3ff;
  double value;
  if (exponent == 0) {
    value = std::ldexp(static_cast<double>(mantissa), -24);
  } else if (exponent == 31) {
    value = mantissa == 0 ? std::numeric_limits<double>::infinity()
                          : std::numeric_limits<double>::quiet_NaN();
  } else {
    value = std::ldexp(static_cast<double>(mantissa | 0x400), exponent - 25);
  }
  return sign ? -value : value;
}

double BFloat16ToDouble(uint16_t bits) {
  const uint32_t wide = static_cast<uint32_t>(bits) << 16;
  float f;
  std::memcpy(&f, &wide, sizeof(f));
  return static_cast<double>(f);
}

int64_t TensorView::numel() const {
  int64_t n = 1;
  for (const int64_t s : shape) n *= s;
  return n;
}

bool TensorView::IsContiguous() const {
  int64_t expected = 1;
  for (int64_t d = dim() - 1; d >= 0; --d) {
    const size_t i = static_cast<size_t>(d);
    if (shape[i] != 1 && strides[i] != expected) return false;
    expected *= shape[i];
  }
  return true;
}

double TensorView::ElementAsDouble(int64_t k) const {
  int64_t offset = storage_offset;
  for (int64_t d = dim() - 1; d >= 0; --d) {
    const size_t i = static_cast<size_t>(d);
    offset += (k % shape[i]) * strides[i];
    k /= shape[i];
  }
  const uint8_t* p = storage_data + offset * static_cast<int64_t>(DTypeSize(dtype));
  switch (dtype) {
    case DType::kFloat32:
      return static_cast<double>(Load<float>(p));
    case DType::kFloat16:
      return HalfToDouble(Load<uint16_t>(p));
    case DType::kBFloat16:
      return BFloat16ToDouble(Load<uint16_t>(p));
    case DType::kFloat64:
      return Load<double>(p);
    case DType::kInt64:
      return static_cast<double>(Load<int64_t>(p));
    case DType::kInt32:
      return static_cast<double>(Load<int32_t>(p));
    case DType::kUInt8:
      return static_cast<double>(*p);
    case DType::kBool:
      return *p != 0 ? 1.0 : 0.0;
  }
  return 0.0;
}

namespace {

template <typename T, typename F>
double SumContiguous(const uint8_t* p, int64_t n, F to_double) {
  double sum = 0.0;
  for (int64_t k = 0; k < n; ++k) sum += to_double(Load<T>(p + k * static_cast<int64_t>(sizeof(T))));
  return sum;
}

}  // namespace

double TensorView::SumFloat64() const {
  const int64_t n = numel();
  if (n > 0 && IsContiguous()) {
    // Fast path for whole checkpoints: the same row-major order, without index arithmetic.
    const uint8_t* p = data();
    switch (dtype) {
      case DType::kFloat32:
        return SumContiguous<float>(p, n, [](float x) { return static_cast<double>(x); });
      case DType::kFloat16:
        return SumContiguous<uint16_t>(p, n, HalfToDouble);
      case DType::kBFloat16:
        return SumContiguous<uint16_t>(p, n, BFloat16ToDouble);
      case DType::kFloat64:
        return SumContiguous<double>(p, n, [](double x) { return x; });
      case DType::kInt64:
        return SumContiguous<int64_t>(p, n, [](int64_t x) { return static_cast<double>(x); });
      case DType::kInt32:
        return SumContiguous<int32_t>(p, n, [](int32_t x) { return static_cast<double>(x); });
      case DType::kUInt8:
        return SumContiguous<uint8_t>(p, n, [](uint8_t x) { return static_cast<double>(x); });
      case DType::kBool:
        return SumContiguous<uint8_t>(p, n, [](uint8_t x) { return x != 0 ? 1.0 : 0.0; });
    }
  }
  double sum = 0.0;
  for (int64_t k = 0; k < n; ++k) sum += ElementAsDouble(k);
  return sum;
}

std::vector<uint8_t> TensorView::ContiguousBytes() const {
  const size_t element_size = DTypeSize(dtype);
  const int64_t n = numel();
  std::vector<uint8_t> bytes(static_cast<size_t>(n) * element_size);
  if (n == 0) return bytes;
  if (IsContiguous()) {
    std::memcpy(bytes.data(), data(), bytes.size());
    return bytes;
  }
  std::vector<int64_t> index(shape.size(), 0);
  for (int64_t k = 0; k < n; ++k) {
    int64_t offset = storage_offset;
    for (size_t d = 0; d < shape.size(); ++d) offset += index[d] * strides[d];
    std::memcpy(bytes.data() + static_cast<size_t>(k) * element_size,
                storage_data + offset * static_cast<int64_t>(element_size), element_size);
    for (int64_t d = dim() - 1; d >= 0; --d) {
      const size_t i = static_cast<size_t>(d);
      if (++index[i] < shape[i]) break;
      index[i] = 0;
    }
  }
  return bytes;
}

void TensorView::Validate(const std::string& what) const {
  SCAL3R_THROW_CHECK(shape.size() == strides.size())
      << what << ": shape has " << shape.size() << " dimensions but strides " << strides.size();
  SCAL3R_THROW_CHECK(storage_offset >= 0 && storage_numel >= 0)
      << what << ": negative storage offset " << storage_offset << " or size " << storage_numel;
  int64_t numel_total = 1;
  int64_t last = storage_offset;  // largest element index touched
  for (size_t d = 0; d < shape.size(); ++d) {
    SCAL3R_THROW_CHECK(shape[d] >= 0) << what << ": negative size " << shape[d];
    SCAL3R_THROW_CHECK(strides[d] >= 0) << what << ": negative stride " << strides[d];
    SCAL3R_THROW_CHECK(MulNoOverflow(numel_total, shape[d], &numel_total))
        << what << ": element count overflows";
  }
  if (numel_total == 0) return;
  for (size_t d = 0; d < shape.size(); ++d) {
    int64_t span = 0;
    SCAL3R_THROW_CHECK(MulNoOverflow(shape[d] - 1, strides[d], &span) &&
                       last <= std::numeric_limits<int64_t>::max() - span)
        << what << ": extent overflows";
    last += span;
  }
  SCAL3R_THROW_CHECK(last < storage_numel)
      << what << ": view reaches element " << last << " of a storage with " << storage_numel
      << " elements";
  SCAL3R_THROW_CHECK(storage_data != nullptr) << what << ": no storage data";
}

std::vector<int64_t> ContiguousStrides(const std::vector<int64_t>& shape) {
  std::vector<int64_t> strides(shape.size(), 1);
  int64_t s = 1;
  for (size_t d = shape.size(); d-- > 0;) {
    strides[d] = s;
    s *= shape[d];
  }
  return strides;
}

}  // namespace scal3r
