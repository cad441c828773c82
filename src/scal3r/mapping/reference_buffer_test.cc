// Reference selection and buffer pruning against the reference pipeline fixture
// ($SCAL3R_PIPELINE_FIXTURE, default ../shared/fixtures/cut3r_tiny_pipeline), with the recorded
// keyframe decisions and resets; plus loop injection on a hand-made stream.
#include "scal3r/mapping/reference_buffer.h"

#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

std::vector<frame_t> Indices(const TensorView& v) {
  std::vector<frame_t> out;
  for (int64_t k = 0; k < v.numel(); ++k) out.push_back(static_cast<frame_t>(v.ElementAsDouble(k)));
  return out;
}

TEST(ReferenceBufferPipelineParity, ReplaysRecordedRuns) {
  const auto dir = testing::DataDir("SCAL3R_PIPELINE_FIXTURE", "fixtures/cut3r_tiny_pipeline");
  SCAL3R_SKIP_IF_MISSING(dir / "summary.json");
  std::ifstream in(dir / "summary.json");
  const nlohmann::json params = nlohmann::json::parse(in).at("params");
  const Checkpoint sequence = LoadCheckpoint(dir / "sequence.pth");
  const TensorView& reset = sequence.FindTensor("reset")->view;
  for (const char* file : {"outputs.pth", "outputs_kfgate.pth"}) {
    SCOPED_TRACE(file);
    const Checkpoint run = LoadCheckpoint(dir / file);
    const auto get = [&](const std::string& key) -> const TensorView& {
      const CheckpointTensor* t = run.FindTensor(key);
      if (t == nullptr) throw std::runtime_error("fixture lacks " + key);
      return t->view;
    };
    ReferenceBufferOptions options;
    options.kf_window = params.at("kf_window").get<int>();
    options.nkf_buffer_size = params.at("nkf_buffer_size").get<int>();
    options.max_ref_frames = params.at("max_ref_frames").get<int>();
    ReferenceBuffer buffer(options);
    std::set<frame_t> keyframes;
    for (int i = 0; i < params.at("num_views").get<int>(); ++i) {
      SCOPED_TRACE("view " + std::to_string(i));
      const std::string v = "v" + std::to_string(i) + ".";
      const ReferenceSelection s = buffer.Select(i);
      EXPECT_EQ(s.buffer_at_query, Indices(get(v + "buffer_at_query")));
      EXPECT_EQ(s.requested, Indices(get(v + "refs_requested")));
      EXPECT_EQ(s.model_order, Indices(get(v + "ref_frame_indices")));
      buffer.Append(i);
      if (get(v + "is_keyframe").ElementAsDouble(0) != 0.0) keyframes.insert(i);
      buffer.Prune(keyframes);
      EXPECT_EQ(buffer.indices(), Indices(get(v + "buffer_after_pruning")));
      if (reset.ElementAsDouble(i) != 0.0) buffer.Reset();
    }
  }
}

TEST(ReferenceBuffer, LoopInjectionFromTheArchive) {
  ReferenceBufferOptions options;
  options.kf_window = 2;
  options.max_ref_frames = 3;
  ReferenceBuffer buffer(options);
  std::set<frame_t> keyframes;
  for (frame_t i = 0; i < 10; ++i) {
    buffer.Select(i);
    buffer.Append(i);
    keyframes.insert(i);
    buffer.Prune(keyframes);
  }
  EXPECT_EQ(buffer.indices(), (std::vector<frame_t>{8, 9}));
  EXPECT_TRUE(buffer.InArchive(2));
  buffer.AddLoopCandidate(2);
  const ReferenceSelection s = buffer.Select(10);
  EXPECT_EQ(s.requested, (std::vector<frame_t>{8, 9, 2}));
  EXPECT_EQ(s.model_order, (std::vector<frame_t>{2, 9, 8}));  // the loop reference first
  EXPECT_EQ(s.loop_references, (std::vector<frame_t>{2}));
  buffer.Append(10);
  keyframes.insert(10);
  buffer.Prune(keyframes);
  // The next view no longer queries the loop keyframe.
  const ReferenceSelection next = buffer.Select(11);
  EXPECT_EQ(std::count(next.model_order.begin(), next.model_order.end(), 2), 0);
  // A pending loop outside the archive is not injected and the model drops it.
  buffer.AddLoopCandidate(100);
  const ReferenceSelection missing = buffer.Select(12);
  EXPECT_EQ(std::count(missing.model_order.begin(), missing.model_order.end(), 100), 0);
}

}  // namespace
}  // namespace scal3r
