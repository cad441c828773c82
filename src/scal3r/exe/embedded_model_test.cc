// The committed demonstration model (models/scal3r-synth.safetensors) as a user meets it: its
// metadata, `scal3r run` without --weights on a few rendered frames of held-out worlds (seeds never
// used in training), finite outputs, and their depth within a loose bound of the rendered truth and
// better than a flat prediction.
// CI never trains; this loads the file from the source tree, and is skipped (visibly) while
// models/ has no model.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/exe/cli_test_utils.h"
#include "scal3r/io/checkpoint.h"
#include "scal3r/io/npy.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

const std::filesystem::path kModel = std::filesystem::path(SCAL3R_SOURCE_DIR) / "models" / "scal3r-synth.safetensors";

class EmbeddedModelTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!std::filesystem::is_regular_file(kModel)) {
      GTEST_SKIP() << kModel << " is not committed yet (models/README.md): nothing to check";
    }
    dir_ = testing::MakeTempDir("embedded_model");
  }
  void TearDown() override {
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }
  std::filesystem::path dir_;
};

TEST_F(EmbeddedModelTest, MetadataNamesItsArchitectureAndInput) {
  ASSERT_TRUE(std::filesystem::is_regular_file(kModel)) << kModel << " is part of the repository";
  EXPECT_LT(std::filesystem::file_size(kModel), 25u * 1000 * 1000);
  const Checkpoint c = LoadCheckpoint(kModel);
  std::map<std::string, std::string> meta(c.metadata.begin(), c.metadata.end());
  ASSERT_TRUE(meta.count("model"));
  EXPECT_NE(meta["model"].find("relative_pose"), std::string::npos) << meta["model"];
  EXPECT_NE(meta["model"].find("pose_head=True"), std::string::npos) << meta["model"];
  EXPECT_EQ(meta["scal3r_input"], "128x96");
  for (const auto& t : c.tensors) EXPECT_EQ(DTypeName(t.view.dtype), "float16") << t.key;
}

struct DepthScore {
  double abs_rel = 0.0, flat_abs_rel = 0.0;
  int frames = 0;
};

// Median-scaled AbsRel of the run's depth maps against the rendered depth (sky and invalid pixels
// excluded), and that of a flat prediction (the GT median everywhere).
DepthScore ScoreDepth(const std::filesystem::path& data, const std::filesystem::path& run, int frames) {
  DepthScore s;
  for (int i = 0; i < frames; ++i) {
    char stem[32];
    std::snprintf(stem, sizeof(stem), "%06d", i);
    const NpyArray gt = ReadNpy(data / "depth_left" / (std::string(stem) + "_left_depth.npy"));
    const NpyArray pred = ReadNpy(run / "maps" / (std::string(stem) + "_left_depth.npy"));
    EXPECT_EQ(gt.shape, pred.shape);
    std::vector<double> g, p;
    for (size_t k = 0; k < gt.values.size() && k < pred.values.size(); ++k) {
      const double d = gt.values[k], e = pred.values[k];
      EXPECT_TRUE(std::isfinite(e)) << "non-finite depth in frame " << i;
      if (d > 0 && d < 1000) {
        g.push_back(d);
        p.push_back(std::max(e, 1e-6));
      }
    }
    if (g.empty()) continue;
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    const double mg = median(g), scale = mg / median(p);
    double a = 0, f = 0;
    for (size_t k = 0; k < g.size(); ++k) {
      a += std::abs(p[k] * scale - g[k]) / g[k];
      f += std::abs(mg - g[k]) / g[k];
    }
    s.abs_rel += a / static_cast<double>(g.size());
    s.flat_abs_rel += f / static_cast<double>(g.size());
    ++s.frames;
  }
  if (s.frames > 0) {
    s.abs_rel /= s.frames;
    s.flat_abs_rel /= s.frames;
  }
  return s;
}

DepthScore RenderAndRun(const std::filesystem::path& dir, const std::string& world, const std::string& seed, int frames) {
  const auto data = dir / (world + "_data"), run = dir / (world + "_run");
  auto r = testing::RunScal3r({"synth", "--world", world, "--seed", seed, "--frames", std::to_string(frames), "--size",
                               "128x96", "--layout", "tartanair", "--out", data.string()}, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  ::unsetenv("SCAL3R_MODELS");
  r = testing::RunScal3r({"run", "--input", (data / "image_left").string(), "--out", run.string(), "--save-maps",
                          "--threads", "2"}, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("embedded demonstration model"), std::string::npos) << r.err;
  return ScoreDepth(data, run, frames);
}

TEST_F(EmbeddedModelTest, RunsWithoutWeightsOnAHeldOutRoom) {
  ASSERT_TRUE(std::filesystem::is_regular_file(kModel));
  const DepthScore room = RenderAndRun(dir_, "indoor", "2001", 8);
  EXPECT_EQ(room.frames, 8);
  EXPECT_LT(room.abs_rel, 0.35);
  EXPECT_LT(room.abs_rel, room.flat_abs_rel) << room.abs_rel << " vs flat " << room.flat_abs_rel;
}

TEST_F(EmbeddedModelTest, RunsWithoutWeightsOnAHeldOutStreet) {
  ASSERT_TRUE(std::filesystem::is_regular_file(kModel));
  const DepthScore street = RenderAndRun(dir_, "outdoor", "2002", 8);
  EXPECT_EQ(street.frames, 8);
  EXPECT_LT(street.abs_rel, 0.35);
  EXPECT_LT(street.abs_rel, street.flat_abs_rel) << street.abs_rel << " vs flat " << street.flat_abs_rel;
}

}  // namespace
}  // namespace scal3r
