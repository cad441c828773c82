// Test helper shared by the parity tests: element-wise closeness of two tensors.
#pragma once

#include <string>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace scal3r {
namespace testing {

// |actual - expected| <= atol + rtol |expected| everywhere (in float64); a failure reports the
// largest absolute difference.
inline void ExpectClose(const torch::Tensor& actual, const torch::Tensor& expected, double atol, double rtol,
                        const std::string& what) {
  ASSERT_TRUE(actual.defined()) << what << " not computed";
  ASSERT_EQ(actual.sizes(), expected.sizes()) << what;
  if (expected.numel() == 0) return;
  const torch::Tensor a = actual.to(torch::kFloat64), b = expected.to(torch::kFloat64);
  const double worst = ((a - b).abs() - (atol + rtol * b.abs())).max().item<double>();
  EXPECT_LE(worst, 0.0) << what << ": max abs difference " << (a - b).abs().max().item<double>();
}

}  // namespace testing
}  // namespace scal3r
