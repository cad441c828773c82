// Parity with the official Scal3R-CUT3R implementation on a recorded sequence.
//
// The fixture folder is $SCAL3R_CUT3R_FIXTURE (default ../shared/fixtures/cut3r_tiny): model.pth
// (weights + model string), sequence.pth (frames, reset/update flags, references per view),
// outputs.pth (the reference's outputs and intermediates per view). Everything about the model
// and the sequence is read from those files; the tolerances are the fixture README's suggestion.
#include <cmath>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/tensor_testing.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

std::filesystem::path FixtureDir() {
  return testing::DataDir("SCAL3R_CUT3R_FIXTURE", "fixtures/cut3r_tiny");
}

using testing::ExpectClose;

TEST(Cut3rParity, ReplaysRecordedSequence) {
  const auto dir = FixtureDir();
  SCAL3R_SKIP_IF_MISSING(dir / "model.pth");
  torch::set_num_threads(2);
  LoadedCut3r loaded = LoadCut3r(dir / "model.pth");
  const auto seq = LoadTensorMap(dir / "sequence.pth");
  const auto ref = LoadTensorMap(dir / "outputs.pth");

  constexpr double kOutAtol = 1e-4, kTokAtol = 2e-4, kRtol = 1e-4;
  Cut3rStreamOptions options;
  options.record_intermediates = true;
  Cut3rStream stream(loaded.model, options);
  ExpectClose(stream.initial_state().squeeze(0), ref.at("init_state"), kTokAtol, kRtol, "init_state");
  ExpectClose(stream.initial_memory().squeeze(0), ref.at("init_mem"), kTokAtol, kRtol, "init_mem");
  EXPECT_TRUE(torch::equal(loaded.model->StatePositions().squeeze(0), ref.at("state_pos")));

  const torch::Tensor frames = seq.at("frames");
  const int64_t num_views = frames.size(0);
  ASSERT_EQ(num_views, ref.at("num_views").item<int64_t>());
  std::vector<torch::Tensor> camera_tokens;  // ours, per view [1, D]
  int compared = 0;
  for (int64_t i = 0; i < num_views; ++i) {
    SCOPED_TRACE("view " + std::to_string(i));
    const std::string v = "v" + std::to_string(i) + ".";
    const int64_t K = seq.at("num_refs")[i].item<int64_t>();
    std::vector<torch::Tensor> refs;
    std::vector<int64_t> ref_ids;
    for (int64_t k = 0; k < K; ++k) {
      const int64_t r = seq.at("refs_padded")[i][k].item<int64_t>();
      ASSERT_GE(r, 0);
      ASSERT_LT(r, i);
      refs.push_back(camera_tokens[static_cast<size_t>(r)]);
      ref_ids.push_back(r);
    }
    const bool reset = seq.at("reset")[i].item<bool>();
    const bool update = seq.at("update")[i].item<bool>() && seq.at("img_mask")[i].item<bool>();
    const Cut3rFrameOutput out = stream.Step(frames[i], refs, reset);
    if (update) {
      stream.Commit();
    } else {
      stream.Discard();
    }
    if (reset) stream.Reset();
    camera_tokens.push_back(out.camera_token);

    const auto check = [&](const std::string& key, const torch::Tensor& ours, double atol) {
      const auto it = ref.find(v + key);
      if (it == ref.end()) return;
      ExpectClose(ours.squeeze(0), it->second, atol, kRtol, v + key);
      ++compared;
    };
    check("pts3d_in_self_view", out.head.pts3d_in_self_view, kOutAtol);
    check("conf_self", out.head.conf_self, kOutAtol);
    check("pts3d_in_other_view", out.head.pts3d_in_other_view, kOutAtol);
    check("conf", out.head.conf, kOutAtol);
    check("rgb", out.head.rgb, kOutAtol);
    check("camera_pose", out.head.camera_pose, kOutAtol);
    check("pose_raw7", out.head.pose_raw7, kOutAtol);
    check("camera_token", out.camera_token, kTokAtol);
    check("camera_token_in", out.camera_token_in, kTokAtol);
    check("state", stream.state(), kTokAtol);
    check("mem", stream.memory(), kTokAtol);
    check("query_tokens", out.query_tokens, kTokAtol);
    check("rel_pose_head_in", out.rel_pose_head_in, kTokAtol);
    check("rel_pose_raw9", out.rel_pose_raw9, kOutAtol);
    check("relative_poses", out.relative_poses, kOutAtol);
    const torch::Tensor ids = ref.at(v + "ref_frame_indices");
    ASSERT_EQ(ids.size(0), K);
    for (int64_t k = 0; k < K; ++k) EXPECT_EQ(ids[k].item<int64_t>(), ref_ids[static_cast<size_t>(k)]);
    for (size_t l = 0; l < out.dec_img.size(); ++l) {
      check("dec_img.l" + std::to_string(l + 1), out.dec_img[l], kTokAtol);
      check("dec_state.l" + std::to_string(l + 1), out.dec_state[l], kTokAtol);
    }
    check("enc_tokens", out.enc_tokens, kTokAtol);
    if (ref.count(v + "patch_pos") > 0) {
      EXPECT_TRUE(torch::equal(out.patch_pos.squeeze(0), ref.at(v + "patch_pos")));
    }
  }
  // Every per-view output of the fixture was compared (a wrong key name would silently skip).
  int expected_keys = 0;
  for (const auto& [key, tensor] : ref) {
    (void)tensor;
    if (key[0] == 'v' && key.find("ref_frame_indices") == std::string::npos &&
        key.find("patch_pos") == std::string::npos) {
      ++expected_keys;
    }
  }
  EXPECT_EQ(compared, expected_keys);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
