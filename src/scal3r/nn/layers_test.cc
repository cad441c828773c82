#include "scal3r/nn/layers.h"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/cut3r_stream.h"

namespace scal3r {
namespace nn {
namespace {

TEST(Rope2d, RotatesPairsWithinHalves) {
  // D = 8: Q = 2 frequencies, f_j = 1 / 100^(j/2) = 1, 0.1. Rows in dims 0-3, columns in 4-7.
  const torch::Tensor x = torch::arange(1, 9, torch::kFloat32).reshape({1, 1, 1, 8});
  const torch::Tensor pos = torch::tensor({2, 3}, torch::kInt64).reshape({1, 1, 2});
  const torch::Tensor y = ApplyRope2d(x, pos, RopeOptions()).flatten();
  const auto expect = [&](int64_t i, double u, double v, double angle, bool first) {
    const double want = first ? u * std::cos(angle) - v * std::sin(angle)
                              : v * std::cos(angle) + u * std::sin(angle);
    EXPECT_NEAR(y[i].item<double>(), want, 1e-5) << "element " << i;
  };
  // Row half: pairs (0, 2) with f = 1 and (1, 3) with f = 0.1 at position 2.
  expect(0, 1, 3, 2.0, true);
  expect(2, 1, 3, 2.0, false);
  expect(1, 2, 4, 0.2, true);
  expect(3, 2, 4, 0.2, false);
  // Column half at position 3.
  expect(4, 5, 7, 3.0, true);
  expect(6, 5, 7, 3.0, false);
  expect(5, 6, 8, 0.3, true);
}

TEST(Rope2d, NegativePositionsFollowTheChosenSemantics) {
  const torch::Tensor x = torch::randn({1, 2, 3, 8});
  const torch::Tensor pos = torch::full({1, 3, 2}, -1, torch::kInt64);
  RopeOptions kernel;
  const torch::Tensor rotated = ApplyRope2d(x, pos, kernel);
  EXPECT_GT((rotated - x).abs().max().item<double>(), 1e-3);  // rotated by -theta
  // Rotating by +1 undoes it.
  const torch::Tensor back = ApplyRope2d(rotated, torch::ones({1, 3, 2}, torch::kInt64), kernel);
  EXPECT_LT((back - x).abs().max().item<double>(), 1e-5);
  RopeOptions fallback;
  fallback.identity_for_negative = true;
  EXPECT_TRUE(torch::equal(ApplyRope2d(x, pos, fallback), x));
  // Half input stays half, computed in float32.
  EXPECT_EQ(ApplyRope2d(x.to(torch::kFloat16), pos, kernel).scalar_type(), torch::kFloat16);
}

Cut3rModel TinyModel() {
  torch::manual_seed(3);
  Cut3rConfig c = Cut3rConfig::FromModelString(
      "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=16, pos_embed='RoPE100', rgb_head=True, "
      "pose_head=True, head_type='dpt', output_mode='pts3d+pose+relative_pose', enc_embed_dim=16, "
      "enc_depth=1, enc_num_heads=2, dec_embed_dim=16, dec_depth=4, dec_num_heads=2, "
      "state_dec_num_heads=2, local_mem_size=8))");
  c.dpt_layer_dims = {4, 4, 4, 4};
  c.dpt_feature_dim = 4;
  c.dpt_head_dim = 4;
  c.dpt_last_dim = 4;
  Cut3rModel model(c);
  model->eval();
  return model;
}

TEST(Cut3rStream, CommitDiscardResetAndSnapshots) {
  Cut3rModel model = TinyModel();
  Cut3rStream stream(model);
  const torch::Tensor image = torch::rand({1, 3, 32, 48}) * 2 - 1;
  const Cut3rFrameOutput first = stream.Step(image, {});
  EXPECT_EQ(first.head.pts3d_in_self_view.sizes(), (std::vector<int64_t>{1, 32, 48, 3}));
  EXPECT_TRUE(torch::equal(first.camera_token_in, model->pose_token.squeeze(1)));
  stream.Commit();
  const Cut3rStream::Snapshot snapshot = stream.Save();

  // A discarded step leaves the state as it was.
  const Cut3rFrameOutput second = stream.Step(image, {first.camera_token});
  stream.Discard();
  EXPECT_TRUE(torch::equal(stream.state(), snapshot.state));
  EXPECT_EQ(second.relative_poses.sizes(), (std::vector<int64_t>{1, 1, 4, 4}));
  // Queries never change the rest of the frame (asymmetric attention).
  stream.Restore(snapshot);
  const Cut3rFrameOutput no_query = stream.Step(image, {});
  stream.Discard();
  EXPECT_LT((no_query.camera_token - second.camera_token).abs().max().item<double>(), 1e-6);
  EXPECT_LT((no_query.head.pts3d_in_other_view - second.head.pts3d_in_other_view).abs().max().item<double>(),
            1e-5);
  // Restoring a snapshot reproduces the step exactly.
  stream.Restore(snapshot);
  const Cut3rFrameOutput again = stream.Step(image, {first.camera_token});
  EXPECT_TRUE(torch::equal(again.relative_poses, second.relative_poses));
  stream.Commit();
  EXPECT_FALSE(torch::equal(stream.state(), snapshot.state));
  stream.Reset();
  EXPECT_TRUE(torch::equal(stream.state(), stream.initial_state()));
  // Relative poses are rigid: orthonormal rotation rows.
  const torch::Tensor R = again.relative_poses[0][0].narrow(0, 0, 3).narrow(1, 0, 3);
  EXPECT_LT((torch::matmul(R, R.t()) - torch::eye(3)).abs().max().item<double>(), 1e-5);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
