// Test helper shared by the CUT3R parity tests (cut3r_parity_test, ttt3r_parity_test): the replay
// of a recorded sequence through a Cut3rStream, compared key by key with the reference's outputs.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/tensor_testing.h"

namespace scal3r {
namespace testing {

using TensorMap = std::map<std::string, torch::Tensor>;
using nn::Cut3rFrameOutput;
using nn::Cut3rStream;
using nn::Cut3rStreamOptions;
using nn::LoadedCut3r;
using nn::StateUpdateOptions;

struct ReplayResult {
  std::vector<torch::Tensor> states;  // per view, after the update and the reset [S, D]
  std::vector<Cut3rFrameOutput> outputs;
};

// Replays a recorded sequence (sequence.pth: frames, num_refs, refs_padded, reset, update, img_mask)
// through a Cut3rStream with `update`. With `ref` (outputs.pth), compares every per-view key under
// `prefix` that the recording has (CUT3R's outputs and intermediates, and the TTT3R rule's) within
// the fixture READMEs' tolerances; *compared counts the keys compared. Call it under
// ASSERT_NO_FATAL_FAILURE.
inline void ReplayCut3rSequence(const LoadedCut3r& loaded, const TensorMap& seq, const StateUpdateOptions& update,
                                const TensorMap* ref, const std::string& prefix, int* compared,
                                ReplayResult* result) {
  constexpr double kOutAtol = 1e-4, kTokAtol = 2e-4, kRtol = 1e-4;
  Cut3rStreamOptions options;
  options.record_intermediates = true;
  options.state_update = update;
  Cut3rStream stream(loaded.model, options);
  const torch::Tensor frames = seq.at("frames");
  std::vector<torch::Tensor> camera_tokens;
  for (int64_t i = 0; i < frames.size(0); ++i) {
    SCOPED_TRACE(prefix + "view " + std::to_string(i));
    const std::string v = prefix + "v" + std::to_string(i) + ".";
    std::vector<torch::Tensor> refs;
    std::vector<int64_t> ref_ids;
    for (int64_t k = 0; k < seq.at("num_refs")[i].item<int64_t>(); ++k) {
      const int64_t r = seq.at("refs_padded")[i][k].item<int64_t>();
      ASSERT_GE(r, 0);
      ASSERT_LT(r, i);
      refs.push_back(camera_tokens.at(static_cast<size_t>(r)));
      ref_ids.push_back(r);
    }
    const bool reset = seq.at("reset")[i].item<bool>();
    const bool updates = seq.at("update")[i].item<bool>() && seq.at("img_mask")[i].item<bool>();
    const torch::Tensor state_in = stream.state();
    Cut3rFrameOutput out = stream.Step(frames[i], refs, reset);
    if (updates) {
      stream.Commit();
    } else {
      stream.Discard();
    }
    if (reset) stream.Reset();
    camera_tokens.push_back(out.camera_token);
    result->states.push_back(stream.state().squeeze(0));
    if (ref == nullptr) {
      result->outputs.push_back(out);
      continue;
    }
    const auto check = [&](const std::string& key, const torch::Tensor& ours, double atol, double rtol) {
      const auto it = ref->find(v + key);
      if (it == ref->end()) return;
      ExpectClose(ours.defined() ? ours.squeeze(0) : ours, it->second, atol, rtol, v + key);
      ++*compared;
    };
    check("pts3d_in_self_view", out.head.pts3d_in_self_view, kOutAtol, kRtol);
    check("conf_self", out.head.conf_self, kOutAtol, kRtol);
    check("pts3d_in_other_view", out.head.pts3d_in_other_view, kOutAtol, kRtol);
    check("conf", out.head.conf, kOutAtol, kRtol);
    check("rgb", out.head.rgb, kOutAtol, kRtol);
    check("camera_pose", out.head.camera_pose, kOutAtol, kRtol);
    check("pose_raw7", out.head.pose_raw7, kOutAtol, kRtol);
    check("camera_token", out.camera_token, kTokAtol, kRtol);
    check("camera_token_in", out.camera_token_in, kTokAtol, kRtol);
    check("query_tokens", out.query_tokens, kTokAtol, kRtol);
    check("rel_pose_head_in", out.rel_pose_head_in, kTokAtol, kRtol);
    check("rel_pose_raw9", out.rel_pose_raw9, kOutAtol, kRtol);
    check("relative_poses", out.relative_poses, kOutAtol, kRtol);
    check("state", stream.state(), kTokAtol, kRtol);
    check("mem", stream.memory(), kTokAtol, kRtol);
    // The rule itself.
    check("state_new", out.new_state, kTokAtol, kRtol);
    check("ttt3r_weight", out.ttt3r_weight, 1e-5, 0.0);
    if (ref->count(v + "state_update_mask") > 0) {
      ASSERT_TRUE(out.ttt3r_weight.defined()) << v << "ttt3r_weight not computed";
      check("state_update_mask", updates ? out.ttt3r_weight : torch::zeros_like(out.ttt3r_weight), 1e-5, 0.0);
    }
    check("ttt3r_signal", out.ttt3r_signal, 2e-5, 1e-4);
    for (size_t l = 0; l < out.state_cross_logits.size(); ++l) {
      check("cross_attn_logits.l" + std::to_string(l + 1), out.state_cross_logits[l], kTokAtol, kRtol);
    }
    for (size_t l = 0; l < out.dec_img.size(); ++l) {
      check("dec_img.l" + std::to_string(l + 1), out.dec_img[l], kTokAtol, kRtol);
      check("dec_state.l" + std::to_string(l + 1), out.dec_state[l], kTokAtol, kRtol);
    }
    check("enc_tokens", out.enc_tokens, kTokAtol, kRtol);
    if (const auto it = ref->find(v + "patch_pos"); it != ref->end()) {
      EXPECT_TRUE(torch::equal(out.patch_pos.squeeze(0), it->second)) << v << "patch_pos";
    }
    if (const auto it = ref->find(v + "ref_frame_indices"); it != ref->end()) {
      ASSERT_EQ(it->second.size(0), static_cast<int64_t>(ref_ids.size()));
      for (size_t k = 0; k < ref_ids.size(); ++k) {
        EXPECT_EQ(it->second[static_cast<int64_t>(k)].item<int64_t>(), ref_ids[k]);
      }
    }
    // The applied update, exactly: new * m + state * (1 - m) (before the reset).
    if (updates && !reset && out.ttt3r_weight.defined()) {
      const torch::Tensor m = out.ttt3r_weight.unsqueeze(-1);
      EXPECT_TRUE(torch::equal(stream.state(), out.new_state * m + state_in * (1 - m))) << v << "blend";
    }
  }
}

}  // namespace testing
}  // namespace scal3r
