#include "scal3r/io/tensor_view.h"

#include <cmath>
#include <cstring>
#include <vector>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

TensorView FloatView(const std::vector<float>& storage, std::vector<int64_t> shape,
                     std::vector<int64_t> strides, int64_t offset) {
  TensorView v;
  v.dtype = DType::kFloat32;
  v.shape = std::move(shape);
  v.strides = std::move(strides);
  v.storage_offset = offset;
  v.storage_data = reinterpret_cast<const uint8_t*>(storage.data());
  v.storage_numel = static_cast<int64_t>(storage.size());
  return v;
}

TEST(TensorView, HalfAndBFloat16AreExact) {
  EXPECT_EQ(HalfToDouble(0x3c00), 1.0);
  EXPECT_EQ(HalfToDouble(0xc000), -2.0);
  EXPECT_EQ(HalfToDouble(0x3555), 0.333251953125);
  EXPECT_EQ(HalfToDouble(0x0001), std::ldexp(1.0, -24));  // smallest subnormal
  EXPECT_EQ(HalfToDouble(0x7bff), 65504.0);
  EXPECT_TRUE(std::isinf(HalfToDouble(0x7c00)));
  EXPECT_EQ(BFloat16ToDouble(0x3f80), 1.0);
  EXPECT_EQ(BFloat16ToDouble(0xc0a0), -5.0);
}

TEST(TensorView, StridedElementsAndContiguousCopy) {
  std::vector<float> storage(12);
  for (int i = 0; i < 12; ++i) storage[static_cast<size_t>(i)] = static_cast<float>(i);
  // Transposed 3x4 -> 4x3 view.
  const TensorView t = FloatView(storage, {4, 3}, {1, 4}, 0);
  EXPECT_FALSE(t.IsContiguous());
  EXPECT_EQ(t.ElementAsDouble(0), 0.0);
  EXPECT_EQ(t.ElementAsDouble(1), 4.0);
  EXPECT_EQ(t.ElementAsDouble(3), 1.0);
  EXPECT_EQ(t.SumFloat64(), 66.0);
  const std::vector<uint8_t> bytes = t.ContiguousBytes();
  std::vector<float> values(12);
  std::memcpy(values.data(), bytes.data(), bytes.size());
  EXPECT_EQ(values, (std::vector<float>{0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11}));
  // Broadcast (stride 0) and offset views.
  const TensorView row = FloatView(storage, {2, 3}, {0, 1}, 5);
  EXPECT_EQ(row.SumFloat64(), 2 * (5 + 6 + 7));
  EXPECT_NO_THROW(row.Validate("row"));
  EXPECT_TRUE(FloatView(storage, {3, 4}, {4, 1}, 0).IsContiguous());
}

TEST(TensorView, ValidateRejectsOutOfRangeViews) {
  std::vector<float> storage(12);
  EXPECT_THROW(FloatView(storage, {3, 4}, {4, 1}, 1).Validate("v"), Error);  // last = 12
  EXPECT_THROW(FloatView(storage, {13}, {1}, 0).Validate("v"), Error);
  EXPECT_THROW(FloatView(storage, {2}, {-1}, 1).Validate("v"), Error);
  EXPECT_THROW(FloatView(storage, {-1}, {1}, 0).Validate("v"), Error);
  EXPECT_THROW(FloatView(storage, {2, 2}, {1}, 0).Validate("v"), Error);
  EXPECT_THROW(FloatView(storage, {int64_t{1} << 40, int64_t{1} << 40}, {1, 1}, 0).Validate("v"),
               Error);
  EXPECT_NO_THROW(FloatView(storage, {0, 5}, {5, 1}, 100).Validate("empty"));
}

TEST(TensorView, DTypeTables) {
  DType d;
  ASSERT_TRUE(DTypeFromStorageClass("BFloat16Storage", &d));
  EXPECT_EQ(d, DType::kBFloat16);
  EXPECT_EQ(DTypeName(d), "bfloat16");
  EXPECT_EQ(DTypeSize(d), 2u);
  ASSERT_TRUE(DTypeFromSafetensorsTag("BOOL", &d));
  EXPECT_EQ(d, DType::kBool);
  EXPECT_EQ(SafetensorsTag(DType::kInt64), "I64");
  EXPECT_FALSE(DTypeFromStorageClass("ComplexFloatStorage", &d));
  EXPECT_FALSE(DTypeFromSafetensorsTag("F8_E4M3", &d));
  EXPECT_EQ(ContiguousStrides({2, 0}), (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(ContiguousStrides({2, 1, 3, 3}), (std::vector<int64_t>{9, 9, 3, 1}));
}

// Every half value survives half -> double -> float -> half (NaNs stay NaN); halfway cases
// round to even; overflow and underflow go to inf and zero.
TEST(Half, FloatToHalfRoundTripsEveryHalfAndRoundsToNearestEven) {
  for (uint32_t h = 0; h < 65536; ++h) {
    const double v = HalfToDouble(static_cast<uint16_t>(h));
    const uint16_t back = FloatToHalf(static_cast<float>(v));
    if (std::isnan(v)) {
      EXPECT_TRUE(std::isnan(HalfToDouble(back))) << h;
    } else {
      ASSERT_EQ(back, h) << "half 0x" << std::hex << h;
    }
  }
  EXPECT_EQ(FloatToHalf(1.0f + 1.0f / 2048), 0x3c00);  // halfway between 1 and 1 + 2^-10: even
  EXPECT_EQ(FloatToHalf(1.0f + 3.0f / 2048), 0x3c02);  // halfway, odd below: up
  EXPECT_EQ(FloatToHalf(65504.0f), 0x7bff);
  EXPECT_EQ(FloatToHalf(65519.0f), 0x7bff);
  EXPECT_EQ(FloatToHalf(65520.0f), 0x7c00);
  EXPECT_EQ(FloatToHalf(-1e9f), 0xfc00);
  EXPECT_EQ(FloatToHalf(std::ldexp(1.0f, -25)), 0x0000);          // halfway to the smallest: even
  EXPECT_EQ(FloatToHalf(std::ldexp(1.5f, -25)), 0x0001);
  EXPECT_EQ(FloatToHalf(std::ldexp(1.0f, -14) * (1 - 1.0f / 4096)), 0x0400);  // rounds up to the smallest normal
#if defined(__FLT16_MAX__) && !defined(__clang__)
  // GCC's _Float16 conversion agrees on a sweep of float bit patterns.
  for (uint64_t bits = 0; bits < (1ull << 32); bits += 4099) {
    const uint32_t b = static_cast<uint32_t>(bits);
    float f = 0;
    std::memcpy(&f, &b, 4);
    if (std::isnan(f)) continue;
    const _Float16 h = static_cast<_Float16>(f);
    uint16_t expected = 0;
    std::memcpy(&expected, &h, 2);
    ASSERT_EQ(FloatToHalf(f), expected) << "float bits 0x" << std::hex << b;
  }
#endif
}

}  // namespace
}  // namespace scal3r
