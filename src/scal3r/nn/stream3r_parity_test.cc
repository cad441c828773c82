// Parity with the official Scal3R-STream3R implementation on a recorded streaming session.
//
// The fixture folder is $SCAL3R_STREAM3R_FIXTURE (default ../shared/fixtures/stream3r_tiny):
// model.pth ({'state_dict', 'config'}), config.json (hyperparameters that shapes cannot tell),
// sequence.pth (images, per-step input index, resets, reference indices), outputs.pth (the
// reference's outputs per step and intermediates of some steps). Sizes, steps, layers and
// references are read from the files; tolerances are the README's (1e-5 outputs, 3e-5
// intermediates, intrinsics relative 1e-5).
#include <map>
#include <regex>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "scal3r/nn/stream3r_loader.h"
#include "scal3r/nn/stream3r_stream.h"
#include "scal3r/nn/tensor_testing.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

constexpr double kOutputAtol = 1e-5;
constexpr double kIntermediateAtol = 3e-5;
constexpr double kIntrinsicRtol = 1e-5;

std::filesystem::path FixtureDir() { return testing::DataDir("SCAL3R_STREAM3R_FIXTURE", "fixtures/stream3r_tiny"); }

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  if (a.numel() == 0) return 0.0;
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

using testing::ExpectClose;

// Zero-padded to `kmax` rows along dim 0 (unused reference slots are zero in the fixture).
torch::Tensor PadRows(const torch::Tensor& x, int64_t kmax) {
  std::vector<int64_t> shape = x.sizes().vec();
  shape[0] = kmax;
  torch::Tensor out = torch::zeros(shape, x.options().dtype(torch::kFloat32));
  if (x.size(0) > 0) out.narrow(0, 0, x.size(0)).copy_(x);
  return out;
}

struct Replay {
  std::vector<Stream3rFrameOutput> steps;
};

// Runs the fixture's schedule; with_queries = false runs every step without references.
Replay RunSchedule(const LoadedStream3r& loaded, const std::map<std::string, torch::Tensor>& seq, bool with_queries) {
  Stream3rStreamOptions options;
  options.record_intermediates = true;
  Stream3rStream stream(loaded.model, options);
  Replay replay;
  const torch::Tensor input_index = seq.at("step_input_index");
  const int64_t T = input_index.size(0);
  for (int64_t t = 0; t < T; ++t) {
    if (seq.at("step_reset_before")[t].item<bool>()) stream.Reset();
    EXPECT_EQ(stream.cache().empty(), seq.at("step_anchor")[t].item<bool>()) << "step " << t;
    std::vector<torch::Tensor> refs;
    const int64_t K = seq.at("num_refs")[t].item<int64_t>();
    for (int64_t k = 0; with_queries && k < K; ++k) {
      const int64_t r = seq.at("ref_indices")[t][k].item<int64_t>();
      EXPECT_GE(r, 0);
      EXPECT_LT(r, t);
      refs.push_back(replay.steps[static_cast<size_t>(r)].camera_token);
    }
    const torch::Tensor image = seq.at("images")[input_index[t].item<int64_t>()].unsqueeze(0);
    replay.steps.push_back(stream.Step(image, refs));
    stream.Commit();
  }
  return replay;
}

class Stream3rParity : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FixtureDir();
    SCAL3R_SKIP_IF_MISSING(dir_ / "model.pth");
    torch::set_num_threads(2);
    Stream3rLoadOptions options;
    options.config_json = dir_ / "config.json";
    loaded_ = LoadStream3r(dir_ / "model.pth", options);
    seq_ = LoadTensorMap(dir_ / "sequence.pth");
    ref_ = LoadTensorMap(dir_ / "outputs.pth");
  }
  std::filesystem::path dir_;
  LoadedStream3r loaded_;
  std::map<std::string, torch::Tensor> seq_, ref_;
};

TEST_F(Stream3rParity, ReplaysRecordedSession) {
  ASSERT_TRUE(loaded_.config.rel_pose);
  EXPECT_EQ(loaded_.config.max_ref_frames, seq_.at("max_ref_frames").item<int64_t>());
  const Replay replay = RunSchedule(loaded_, seq_, /*with_queries=*/true);
  const int64_t T = static_cast<int64_t>(replay.steps.size());
  const int64_t kmax = ref_.at("query_tokens_in").size(1);
  const int64_t H = seq_.at("images").size(2), W = seq_.at("images").size(3);
  std::set<std::string> compared;
  std::map<std::string, double> worst;  // max abs difference per key, printed at the end
  const auto check = [&](const std::string& key, int64_t t, const torch::Tensor& ours, double atol, double rtol = 0.0) {
    ExpectClose(ours, ref_.at(key)[t], atol, rtol, key + " step " + std::to_string(t));
    compared.insert(key);
    if (ours.sizes() == ref_.at(key)[t].sizes()) worst[key] = std::max(worst[key], MaxAbsDiff(ours, ref_.at(key)[t]));
  };
  for (int64_t t = 0; t < T; ++t) {
    const Stream3rFrameOutput& o = replay.steps[static_cast<size_t>(t)];
    const int64_t K = seq_.at("num_refs")[t].item<int64_t>();
    ASSERT_EQ(o.relative_poses.size(1), K);
    check("pose_enc", t, o.pose_enc[0], kOutputAtol);
    torch::Tensor iters = torch::stack(o.pose_enc_iters, 1)[0];
    check("pose_enc_iters", t, iters, kOutputAtol);
    check("extrinsic", t, o.extrinsic[0], kOutputAtol);
    check("intrinsic", t, o.intrinsic[0], 0.0, kIntrinsicRtol);
    check("world_points", t, o.world_points[0], kOutputAtol);
    check("world_points_conf", t, o.world_points_conf[0], kOutputAtol);
    check("depth", t, o.depth[0], kOutputAtol);
    check("depth_conf", t, o.depth_conf[0], kOutputAtol);
    check("camera_token", t, o.camera_token[0], kOutputAtol);
    check("query_tokens_in", t, PadRows(o.query_tokens_in[0], kmax), kOutputAtol);
    check("query_tokens_out", t, PadRows(o.query_tokens_out[0], kmax), kOutputAtol);
    check("rel_trans", t, PadRows(o.relative_poses[0].narrow(1, 0, 3).select(2, 3), kmax), kOutputAtol);
    check("rel_rot", t, PadRows(o.relative_poses[0].narrow(1, 0, 3).narrow(2, 0, 3), kmax), kOutputAtol);
    torch::Tensor rel = PadRows(o.relative_poses[0], kmax);
    check("rel_pose", t, rel, kOutputAtol);
    for (int64_t k = 0; k < K; ++k) EXPECT_EQ(ref_.at("ref_indices")[t][k].item<int64_t>(), seq_.at("ref_indices")[t][k].item<int64_t>());
  }
  // Intermediates of the recorded steps: "stepN.dino_patch_tokens", "stepN.agg.j",
  // "stepN.kv.j.{k,v}", "stepN.cam_kv.i.l.{k,v}".
  const std::regex agg_re(R"(step(\d+)\.agg\.(\d+))"), kv_re(R"(step(\d+)\.kv\.(\d+)\.([kv]))"),
      cam_re(R"(step(\d+)\.cam_kv\.(\d+)\.(\d+)\.([kv]))"), dino_re(R"(step(\d+)\.dino_patch_tokens)");
  int intermediates = 0;
  for (const auto& [key, expected] : ref_) {
    std::smatch m;
    torch::Tensor ours;
    if (std::regex_match(key, m, dino_re)) {
      ours = replay.steps.at(std::stoul(m[1])).dino_patch_tokens[0];
    } else if (std::regex_match(key, m, agg_re)) {
      ours = replay.steps.at(std::stoul(m[1])).aggregator_outputs.at(std::stoul(m[2]))[0];
    } else if (std::regex_match(key, m, kv_re)) {
      const KvPair& kv = replay.steps.at(std::stoul(m[1])).cache.aggregator.at(std::stoul(m[2]));
      ours = (m[3] == "k" ? kv.k : kv.v)[0];
    } else if (std::regex_match(key, m, cam_re)) {
      const size_t slot = std::stoul(m[2]) * static_cast<size_t>(loaded_.config.cam_trunk_depth) + std::stoul(m[3]);
      const KvPair& kv = replay.steps.at(std::stoul(m[1])).cache.camera.at(slot);
      ours = (m[4] == "k" ? kv.k : kv.v)[0];
    } else {
      continue;
    }
    ExpectClose(ours, expected, kIntermediateAtol, 0.0, key);
    if (ours.sizes() == expected.sizes()) worst["intermediates"] = std::max(worst["intermediates"], MaxAbsDiff(ours, expected));
    ++intermediates;
  }
  EXPECT_GT(intermediates, 0) << "no intermediates found in outputs.pth";
  // Every per-step output of the fixture was compared.
  for (const auto& [key, tensor] : ref_) {
    if (key.find('.') != std::string::npos || key == "num_refs" || key == "ref_indices") continue;
    EXPECT_TRUE(compared.count(key)) << "fixture output " << key << " not compared";
  }
  for (const auto& [key, d] : worst) std::printf("  max |ours - reference| %-18s %.3g\n", key.c_str(), d);
  std::printf("  %d intermediate tensors compared\n", intermediates);
  (void)H;
  (void)W;
}

// Asymmetric attention: the queries change nothing that the backbone computes.
TEST_F(Stream3rParity, BackboneIdenticalWithoutQueries) {
  const Replay with = RunSchedule(loaded_, seq_, true);
  const Replay without = RunSchedule(loaded_, seq_, false);
  for (size_t t = 0; t < with.steps.size(); ++t) {
    SCOPED_TRACE("step " + std::to_string(t));
    const Stream3rFrameOutput &a = with.steps[t], &b = without.steps[t];
    EXPECT_EQ(b.relative_poses.size(1), 0);
    ExpectClose(a.pose_enc, b.pose_enc, kOutputAtol, 0, "pose_enc");
    ExpectClose(a.world_points, b.world_points, kOutputAtol, 0, "world_points");
    ExpectClose(a.depth, b.depth, kOutputAtol, 0, "depth");
    ExpectClose(a.depth_conf, b.depth_conf, kOutputAtol, 0, "depth_conf");
    ExpectClose(a.camera_token, b.camera_token, kOutputAtol, 0, "camera_token");
    const int64_t P = b.aggregator_outputs.back().size(1);
    for (size_t j = 0; j < a.aggregator_outputs.size(); ++j) {
      ExpectClose(a.aggregator_outputs[j].narrow(1, 0, P), b.aggregator_outputs[j], kIntermediateAtol, 0, "agg");
    }
    ASSERT_EQ(a.cache.aggregator.size(), b.cache.aggregator.size());
    for (size_t j = 0; j < a.cache.aggregator.size(); ++j) {
      ASSERT_EQ(a.cache.aggregator[j].k.sizes(), b.cache.aggregator[j].k.sizes());  // no query in the cache
      ExpectClose(a.cache.aggregator[j].k, b.cache.aggregator[j].k, kIntermediateAtol, 0, "kv");
    }
  }
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
