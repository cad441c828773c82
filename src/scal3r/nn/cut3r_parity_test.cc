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
#include "scal3r/nn/cut3r_replay_testing.h"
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

  constexpr double kTokAtol = 2e-4, kRtol = 1e-4;
  Cut3rStream stream(loaded.model);
  ExpectClose(stream.initial_state().squeeze(0), ref.at("init_state"), kTokAtol, kRtol, "init_state");
  ExpectClose(stream.initial_memory().squeeze(0), ref.at("init_mem"), kTokAtol, kRtol, "init_mem");
  EXPECT_TRUE(torch::equal(loaded.model->StatePositions().squeeze(0), ref.at("state_pos")));
  ASSERT_EQ(seq.at("frames").size(0), ref.at("num_views").item<int64_t>());

  // CUT3R's own state update (the default), every per-view output and intermediate compared.
  int compared = 0;
  testing::ReplayResult replay;
  ASSERT_NO_FATAL_FAILURE(
      testing::ReplayCut3rSequence(loaded, seq, StateUpdateOptions(), &ref, "", &compared, &replay));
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
