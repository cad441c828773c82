// Parity of the TTT3R state update (state_update.h) with the official Scal3R research revision
// ("State A", model_update_type = 'ttt3r') on a recorded sequence.
//
// The fixture folder is $SCAL3R_TTT3R_FIXTURE (default ../shared/fixtures/cut3r_tiny_ttt3r):
// model.pth, sequence.pth (frames, reset/update flags, references per view), outputs.pth (per view
// every CUT3R output plus the rule's weight, signal, applied mask, proposed state and the state
// decoder's pre-softmax cross-attention logits; the second run under the "delta." prefix), and
// config.json, whose state_update section gives each run's mode, bias and scale and the
// defaults. Nothing about the model or the runs is assumed here; the tolerances are the fixture
// README's suggestion.
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/cut3r_replay_testing.h"
#include "scal3r/nn/tensor_testing.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace nn {
namespace {

using testing::ExpectClose;
using testing::ReplayCut3rSequence;
using testing::ReplayResult;
using testing::TensorMap;

std::filesystem::path FixtureDir() { return testing::DataDir("SCAL3R_TTT3R_FIXTURE", "fixtures/cut3r_tiny_ttt3r"); }

// One recorded run: its key prefix and the rule's settings (the fixture's defaults where a run
// does not name them).
struct RecordedRun {
  std::string prefix;
  StateUpdateOptions update;
};

std::vector<RecordedRun> RecordedRuns(const nlohmann::json& config) {
  const nlohmann::json& su = config.at("state_update");
  const nlohmann::json& defaults = su.at("defaults");
  std::vector<RecordedRun> runs;
  for (const char* name : {"outputs_pth_main_run", "outputs_pth_delta_run"}) {
    if (!su.contains(name)) continue;
    const nlohmann::json& r = su.at(name);
    const auto get = [&](const char* key) { return r.contains(key) ? r.at(key) : defaults.at(key); };
    RecordedRun run;
    run.prefix = r.value("key_prefix", std::string());
    run.update.rule = StateUpdateRuleFromString(su.value("model_update_type", std::string("ttt3r")));
    run.update.mode = Ttt3rModeFromString(get("ttt3r_mode").get<std::string>());
    run.update.bias = get("ttt3r_bias").get<double>();
    run.update.scale = get("ttt3r_scale").get<double>();
    runs.push_back(run);
  }
  return runs;
}

class Ttt3rParity : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FixtureDir();
    SCAL3R_SKIP_IF_MISSING(dir_ / "model.pth");
    torch::set_num_threads(2);
    loaded_ = LoadCut3r(dir_ / "model.pth");
    seq_ = LoadTensorMap(dir_ / "sequence.pth");
    ref_ = LoadTensorMap(dir_ / "outputs.pth");
    std::ifstream in(dir_ / "config.json");
    config_ = nlohmann::json::parse(in);
  }
  std::filesystem::path dir_;
  LoadedCut3r loaded_;
  TensorMap seq_, ref_;
  nlohmann::json config_;
};

TEST_F(Ttt3rParity, ReplaysEveryRecordedRun) {
  const std::vector<RecordedRun> runs = RecordedRuns(config_);
  ASSERT_FALSE(runs.empty()) << "config.json names no recorded run";
  ExpectClose(Cut3rStream(loaded_.model).initial_state().squeeze(0), ref_.at("init_state"), 2e-4, 1e-4,
              "init_state");
  ASSERT_EQ(seq_.at("frames").size(0), ref_.at("num_views").item<int64_t>());
  for (const RecordedRun& run : runs) {
    SCOPED_TRACE("run '" + run.prefix + "': " + Describe(run.update));
    int compared = 0;
    ReplayResult replay;
    ASSERT_NO_FATAL_FAILURE(ReplayCut3rSequence(loaded_, seq_, run.update, &ref_, run.prefix, &compared, &replay));
    // Every per-view key of this run was compared (a wrong key name would silently skip).
    int expected = 0;
    const std::string view_prefix = run.prefix + "v";
    for (const auto& [key, tensor] : ref_) {
      (void)tensor;
      if (key.rfind(view_prefix, 0) != 0 || key.find("ref_frame_indices") != std::string::npos ||
          key.find("patch_pos") != std::string::npos) {
        continue;
      }
      ++expected;
    }
    EXPECT_EQ(compared, expected);
    // The rule's own outputs are among them (from the second view on).
    EXPECT_EQ(ref_.count(run.prefix + "v1.ttt3r_weight"), 1u);
    EXPECT_EQ(ref_.count(run.prefix + "v1.ttt3r_signal"), 1u);
    EXPECT_GT(compared, 0);
  }
}

// The rule with a huge bias (w = 1) is CUT3R's update exactly, and the default path computes no
// attention signal.
TEST_F(Ttt3rParity, SaturatedWeightIsTheCut3rUpdate) {
  StateUpdateOptions saturated;
  saturated.rule = StateUpdateRule::kTtt3r;
  saturated.bias = 1e4;
  ReplayResult ttt3r;
  ASSERT_NO_FATAL_FAILURE(ReplayCut3rSequence(loaded_, seq_, saturated, nullptr, "", nullptr, &ttt3r));
  ReplayResult cut3r;
  ASSERT_NO_FATAL_FAILURE(ReplayCut3rSequence(loaded_, seq_, StateUpdateOptions(), nullptr, "", nullptr, &cut3r));
  ASSERT_EQ(ttt3r.states.size(), cut3r.states.size());
  for (size_t i = 0; i < cut3r.states.size(); ++i) {
    EXPECT_TRUE(torch::equal(ttt3r.states[i], cut3r.states[i])) << "view " << i;
    EXPECT_TRUE(torch::equal(ttt3r.outputs[i].head.pts3d_in_self_view, cut3r.outputs[i].head.pts3d_in_self_view));
    EXPECT_FALSE(cut3r.outputs[i].state_attention.defined()) << "the cut3r path computed the attention signal";
    EXPECT_FALSE(cut3r.outputs[i].ttt3r_weight.defined());
    EXPECT_EQ(ttt3r.outputs[i].state_attention.defined(), i > 0) << "view " << i;
  }
  // With the fixture's own settings the state differs from CUT3R's (the rule does something).
  const std::vector<RecordedRun> runs = RecordedRuns(config_);
  ASSERT_FALSE(runs.empty());
  ReplayResult weighted;
  ASSERT_NO_FATAL_FAILURE(ReplayCut3rSequence(loaded_, seq_, runs[0].update, nullptr, "", nullptr, &weighted));
  EXPECT_GT((weighted.states[1] - cut3r.states[1]).abs().max().item<double>(), 1e-3);
}

TEST(StateUpdateOptions, ParsesAndChecks) {
  EXPECT_EQ(StateUpdateRuleFromString("ttt3r"), StateUpdateRule::kTtt3r);
  EXPECT_EQ(Ttt3rModeFromString("delta"), Ttt3rMode::kDelta);
  EXPECT_THROW(StateUpdateRuleFromString("TTT3R"), scal3r::Error);
  EXPECT_THROW(Ttt3rModeFromString("mean"), scal3r::Error);
  StateUpdateOptions o;
  EXPECT_TRUE(o.Check());
  EXPECT_EQ(Describe(o), "cut3r");
  o.rule = StateUpdateRule::kTtt3r;
  o.mode = Ttt3rMode::kDelta;
  o.bias = -1.5;
  EXPECT_EQ(Describe(o), "ttt3r (delta, scale 10, bias -1.5)");
  o.scale = std::nan("");
  EXPECT_FALSE(o.Check());
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
