#include "scal3r/nn/flop_counter.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/precision.h"

namespace scal3r {
namespace nn {
namespace {

TEST(FlopCounter, MatrixProductsAndLinearLayers) {
  torch::manual_seed(0);
  const torch::Tensor a = torch::randn({64, 32}), b = torch::randn({32, 16});
  torch::nn::Linear linear(32, 16);
  const torch::Tensor x = torch::randn({8, 5, 32});
  const torch::Tensor p = torch::randn({3, 7, 9}), q = torch::randn({3, 9, 4});
  FlopCounter counter;
  (void)torch::mm(a, b);
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 64 * 32 * 16);
  (void)linear(x);  // [40, 32] x [32, 16] with a bias, however libtorch folds it
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 64 * 32 * 16 + 2.0 * 40 * 32 * 16);
  (void)torch::matmul(p, q);  // batched
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 64 * 32 * 16 + 2.0 * 40 * 32 * 16 + 2.0 * 3 * 7 * 9 * 4);
  (void)(a + 1).relu();  // element-wise work is not counted
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 64 * 32 * 16 + 2.0 * 40 * 32 * 16 + 2.0 * 3 * 7 * 9 * 4);
}

TEST(FlopCounter, Convolutions) {
  torch::manual_seed(0);
  const torch::Tensor x = torch::randn({2, 4, 10, 12});
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(4, 6, 3).padding(1));
  torch::nn::Conv2d strided(torch::nn::Conv2dOptions(4, 6, 3).stride(2));  // 4 x 5 outputs
  torch::nn::ConvTranspose2d up(torch::nn::ConvTranspose2dOptions(4, 6, 2).stride(2));
  FlopCounter counter;
  (void)conv(x);
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 2 * 6 * 10 * 12 * 4 * 9);
  (void)strided(x);
  EXPECT_DOUBLE_EQ(counter.total(), 2.0 * 2 * 6 * 10 * 12 * 4 * 9 + 2.0 * 2 * 6 * 4 * 5 * 4 * 9);
  const double before = counter.total();
  (void)up(x);  // every input value times its 6 x 2 x 2 taps
  EXPECT_DOUBLE_EQ(counter.total() - before, 2.0 * 2 * 4 * 10 * 12 * 6 * 4);
}

TEST(FlopCounter, StagesNestingAndAutocast) {
  torch::manual_seed(0);
  const torch::Tensor a = torch::randn({16, 8}), b = torch::randn({8, 4});
  const double mm = 2.0 * 16 * 8 * 4;
  (void)torch::mm(a, b);  // before any counter: not counted
  FlopCounter outer;
  {
    StageScope stage("encoder");
    (void)torch::mm(a, b);
    stage.Begin("decoder");
    (void)torch::mm(a, b);
    (void)torch::mm(a, b);
  }
  (void)torch::mm(a, b);  // outside any stage
  {
    // bf16 autocast re-dispatches the product in the lower type: still one product.
    const AutocastScope autocast(Precision::kBf16, torch::Device(torch::kCPU));
    StageScope stage("heads");
    (void)torch::mm(a, b);
  }
  {
    FlopCounter inner;  // the innermost counter counts; the outer one misses these
    (void)torch::mm(a, b);
    EXPECT_DOUBLE_EQ(inner.total(), mm);
  }
  EXPECT_DOUBLE_EQ(outer.stage("encoder"), mm);
  EXPECT_DOUBLE_EQ(outer.stage("decoder"), 2 * mm);
  EXPECT_DOUBLE_EQ(outer.stage("heads"), mm);
  EXPECT_DOUBLE_EQ(outer.stage(""), mm);
  EXPECT_DOUBLE_EQ(outer.total(), 5 * mm);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
