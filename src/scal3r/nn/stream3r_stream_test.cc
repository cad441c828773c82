// The STream3R stream's cache rules on the tiny fixture model ($SCAL3R_STREAM3R_FIXTURE, default
// ../shared/fixtures/stream3r_tiny): commit / discard (the keyframe-only cache), reset (anchor
// tokens again), the sliding window (anchor + last n frames), and the query-token cap.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/backbone.h"
#include "scal3r/nn/stream3r_loader.h"
#include "scal3r/nn/stream3r_stream.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

class Stream3rStreamTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto dir = testing::DataDir("SCAL3R_STREAM3R_FIXTURE", "fixtures/stream3r_tiny");
    SCAL3R_SKIP_IF_MISSING(dir / "model.pth");
    torch::set_num_threads(2);
    loaded_ = LoadStream3r(dir / "model.pth");  // config.json next to it
    images_ = LoadTensorMap(dir / "sequence.pth").at("images");
  }
  torch::Tensor Image(int64_t i) const { return images_[i % images_.size(0)].unsqueeze(0); }
  LoadedStream3r loaded_;
  torch::Tensor images_;
};

TEST_F(Stream3rStreamTest, CommitDiscardReset) {
  Stream3rStream stream(loaded_.model);
  const int64_t P = loaded_.config.TokensPerFrame(images_.size(2), images_.size(3));
  const Stream3rFrameOutput first = stream.Step(Image(0), {});
  stream.Commit();
  EXPECT_EQ(stream.cache().num_frames, 1);
  EXPECT_EQ(stream.cache().aggregator[0].k.size(2), P);
  EXPECT_EQ(stream.cache().camera[0].k.size(2), 1);
  // A discarded frame (not a keyframe with the keyframe-only cache) leaves the cache as it was,
  // and the next frame sees exactly what it would have seen without it.
  const Stream3rFrameOutput second = stream.Step(Image(1), {first.camera_token});
  stream.Discard();
  EXPECT_EQ(stream.cache().num_frames, 1);
  const Stream3rFrameOutput again = stream.Step(Image(1), {first.camera_token});
  EXPECT_TRUE(torch::equal(again.pose_enc, second.pose_enc));
  EXPECT_TRUE(torch::equal(again.relative_poses, second.relative_poses));
  stream.Commit();
  EXPECT_EQ(stream.cache().aggregator[0].k.size(2), 2 * P);
  // A non-anchor frame differs from an anchor frame of the same image.
  EXPECT_GT((again.pose_enc - first.pose_enc).abs().max().item<double>(), 1e-4);
  // After a reset the frame is an anchor again: the same outputs as a fresh stream's first frame.
  stream.Reset();
  EXPECT_TRUE(stream.cache().empty());
  const Stream3rFrameOutput anchor = stream.Step(Image(0), {});
  EXPECT_TRUE(torch::equal(anchor.pose_enc, first.pose_enc));
  EXPECT_TRUE(torch::equal(anchor.depth, first.depth));
  stream.Commit();
  EXPECT_THROW(stream.Commit(), scal3r::Error);  // nothing pending
}

TEST_F(Stream3rStreamTest, SlidingWindowKeepsAnchorAndLastFrames) {
  Stream3rStreamOptions options;
  options.window = 2;
  Stream3rStream stream(loaded_.model, options);
  const int64_t P = loaded_.config.TokensPerFrame(images_.size(2), images_.size(3));
  std::vector<torch::Tensor> keys;  // layer-0 keys of each frame, as computed
  for (int64_t i = 0; i < 6; ++i) {
    const Stream3rFrameOutput out = stream.Step(Image(i), {});
    const torch::Tensor k = out.cache.aggregator[0].k;
    keys.push_back(k.narrow(2, k.size(2) - P, P).clone());
    stream.Commit();
    const int64_t frames = std::min<int64_t>(i + 1, 3);
    ASSERT_EQ(stream.cache().num_frames, frames);
    ASSERT_EQ(stream.cache().aggregator[0].k.size(2), frames * P);
    ASSERT_EQ(stream.cache().camera[0].k.size(2), frames);
  }
  const torch::Tensor k = stream.cache().aggregator[0].k;
  EXPECT_TRUE(torch::equal(k.narrow(2, 0, P), keys[0]));      // the anchor stays
  EXPECT_TRUE(torch::equal(k.narrow(2, P, P), keys[4]));      // then the last two frames
  EXPECT_TRUE(torch::equal(k.narrow(2, 2 * P, P), keys[5]));
}

// The causal cache grows in place (spare capacity) without ever changing what earlier frames left:
// after many frames it is exactly the concatenation of every frame's own keys and values.
TEST_F(Stream3rStreamTest, CausalCacheGrowsWithoutCopyingOrCorruption) {
  Stream3rStream stream(loaded_.model);
  const int64_t P = loaded_.config.TokensPerFrame(images_.size(2), images_.size(3));
  std::vector<torch::Tensor> keys, values;
  const int64_t frames = 12;
  for (int64_t i = 0; i < frames; ++i) {
    const Stream3rFrameOutput out = stream.Step(Image(i), {});
    const KvPair& kv = out.cache.aggregator.back();
    keys.push_back(kv.k.narrow(2, kv.k.size(2) - P, P).clone());
    values.push_back(kv.v.narrow(2, kv.v.size(2) - P, P).clone());
    if (i % 3 == 2) {  // a discarded step in between (keyframe-only cache) must leave no trace
      stream.Discard();
      keys.pop_back();
      values.pop_back();
      continue;
    }
    stream.Commit();
  }
  const KvPair& kv = stream.cache().aggregator.back();
  EXPECT_TRUE(torch::equal(kv.k, torch::cat(keys, 2)));
  EXPECT_TRUE(torch::equal(kv.v, torch::cat(values, 2)));
  ASSERT_TRUE(kv.k_buf.defined());
  EXPECT_EQ(kv.k.data_ptr(), kv.k_buf.data_ptr());  // a view of the buffer, not a copy
  // Spare capacity stays below a quarter of the cache plus one frame.
  const int64_t cached = kv.k.size(2), capacity = kv.k_buf.size(2);
  EXPECT_GE(capacity, cached);
  EXPECT_LE(capacity, cached + cached / 4 + P);
}

TEST_F(Stream3rStreamTest, BackboneAdapter) {
  Stream3rBackbone backbone(loaded_.model);
  EXPECT_TRUE(backbone.has_relative_pose());
  const torch::Tensor image = Image(0) * 2 - 1;  // the pipeline's [-1, 1] convention
  const BackboneFrame f = backbone.Step(image, {}, false);
  backbone.Commit();
  const int64_t H = images_.size(2), W = images_.size(3);
  ASSERT_EQ(f.points_cam.sizes(), (std::vector<int64_t>{1, H, W, 3}));
  // Camera-frame points: z is the depth, x/z and y/z follow the pinhole intrinsics.
  const torch::Tensor z = f.points_cam.select(-1, 2);
  EXPECT_TRUE(torch::allclose(z, backbone.last().depth.select(-1, 0)));
  const torch::Tensor K = backbone.last().intrinsic[0];
  const double u = (f.points_cam[0][5][7][0] / z[0][5][7]).item<double>() * K[0][0].item<double>() + K[0][2].item<double>();
  EXPECT_NEAR(u, 7.0, 1e-3);
  // The first frame is the world: its own pose is the identity up to the network's prediction,
  // and world_from_cam inverts the extrinsic.
  const torch::Tensor E = backbone.last().extrinsic[0].to(torch::kFloat64);
  const torch::Tensor T = f.world_from_cam[0];
  const torch::Tensor prod = torch::matmul(E.narrow(1, 0, 3), T.narrow(0, 0, 3).narrow(1, 0, 3));
  EXPECT_TRUE(torch::allclose(prod, torch::eye(3, prod.options()), 1e-5, 1e-5));
  // With a reference, one relative pose comes back.
  const BackboneFrame g = backbone.Step(Image(1) * 2 - 1, {f.camera_token}, false);
  EXPECT_EQ(g.relative_poses.size(1), 1);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
