// The dataset layouts of `scal3r synth` read back by the project's own readers (TUM, KITTI and the
// trainer's TartanAir reader), world.json regenerating the same frames, the synth: spec parser.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/benchmark_datasets.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/tartanair.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/render/synth.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace render {
namespace {

SynthOptions Tiny(const std::string& world, const std::string& layout) {
  SynthOptions o;
  o.world.kind = world;
  o.world.seed = 5;
  o.path.seed = 5;
  o.path.frames = 6;
  o.width = 64;
  o.height = 48;
  o.layout = layout;
  return o;
}

void ExpectSamePoses(const Trajectory& got, const Trajectory& expected, double tolerance) {
  ASSERT_EQ(got.size(), expected.size());
  for (size_t i = 0; i < got.size(); ++i) {
    EXPECT_LT((got.world_from_cam[i] - expected.world_from_cam[i]).cwiseAbs().maxCoeff(), tolerance) << "frame " << i;
  }
}

TEST(SynthLayouts, TumLayoutReadsBack) {
  const auto dir = testing::MakeTempDir("synth_tum");
  const SynthOptions o = Tiny("indoor", "tum");
  WriteSynthDataset(o, dir);
  const SynthSequence s(o);
  const Trajectory gt = ReadTumTrajectory(dir / "groundtruth.txt");
  ExpectSamePoses(gt, s.GroundTruth(), 1e-9);
  for (size_t i = 0; i < gt.size(); ++i) EXPECT_NEAR(gt.timestamps_s[i], i / 30.0, 1e-12);
  // rgb.txt / depth.txt list every frame; depth PNGs are metres x 5000.
  std::ifstream list(dir / "rgb.txt");
  std::string line;
  int entries = 0;
  while (std::getline(list, line)) entries += (!line.empty() && line[0] != '#');
  EXPECT_EQ(entries, 6);
  SynthSequence render(o);
  const SynthFrame f = render.Render(3);
  char name[64];
  std::snprintf(name, sizeof(name), "%.6f.png", f.timestamp_s);
  const cv::Mat depth = cv::imread((dir / "depth" / name).string(), cv::IMREAD_ANYDEPTH);
  ASSERT_EQ(depth.type(), CV_16UC1);
  int valid = 0;
  for (int y = 0; y < o.height; ++y) {
    for (int x = 0; x < o.width; ++x) {
      const float d = f.depth[static_cast<size_t>(y) * o.width + x];
      const uint16_t stored = depth.at<uint16_t>(y, x);
      if (d > 0 && d < 13.0f) {
        EXPECT_NEAR(stored / 5000.0, d, 1.01e-4);
        ++valid;
      }
    }
  }
  EXPECT_GT(valid, o.width * o.height / 2);
  // The image written equals the frame rendered again (RGB, bit for bit).
  const RgbImage written = ReadImageRgb(dir / "rgb" / name);
  EXPECT_EQ(written.pixels, f.image.pixels);
  // intrinsics.txt: fx fy cx cy width height.
  std::ifstream k(dir / "intrinsics.txt");
  double fx, fy, cx, cy;
  int w, h;
  ASSERT_TRUE(static_cast<bool>(k >> fx >> fy >> cx >> cy >> w >> h));
  EXPECT_DOUBLE_EQ(fx, s.intrinsics().fx);
  EXPECT_DOUBLE_EQ(cx, 31.5);
  EXPECT_DOUBLE_EQ(cy, 23.5);
  EXPECT_EQ(w, 64);
  EXPECT_EQ(h, 48);
}

TEST(SynthLayouts, KittiLayoutReadsBack) {
  const auto dir = testing::MakeTempDir("synth_kitti");
  const SynthOptions o = Tiny("outdoor", "kitti");
  WriteSynthDataset(o, dir);
  ExpectSamePoses(ReadKittiTrajectory(dir / "poses.txt"), SynthSequence(o).GroundTruth(), 1e-9);
  EXPECT_TRUE(std::filesystem::is_regular_file(dir / "image_2" / "000005.png"));
  EXPECT_TRUE(std::filesystem::is_regular_file(dir / "times.txt"));
}

TEST(SynthLayouts, SevenScenesLayoutReadsBackThroughTheBenchmarkReader) {
  const auto root = testing::MakeTempDir("synth_7scenes");
  const SynthOptions o = Tiny("indoor", "7scenes");
  WriteSynthDataset(o, root / "office" / "seq-02");
  WriteSynthDataset(o, root / "office" / "seq-02");  // again: the split names it once
  EXPECT_EQ(ReadFileToString(root / "office" / "TestSplit.txt"), "sequence2\n");
  ASSERT_EQ(ListBenchmarkSequences(BenchmarkDataset::kSevenScenes, root), std::vector<std::string>{"office/seq-02"});
  const BenchmarkSequence b = LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "office/seq-02");
  SynthSequence s(o);
  ExpectSamePoses(b.ground_truth, s.GroundTruth(), 1e-9);
  // The rendering's intrinsics (intrinsics.txt), not 7-Scenes' 525 / 320 / 240.
  EXPECT_DOUBLE_EQ(b.depth_intrinsics(0, 0), s.intrinsics().fx);
  EXPECT_DOUBLE_EQ(b.depth_intrinsics(1, 2), s.intrinsics().cy);
  // Depth in millimetres: within half a millimetre of the rendered one where valid.
  int w = 0, h = 0;
  const std::vector<float> depth = ReadSevenScenesDepth(b.depths[3], &w, &h);
  const SynthFrame f = s.Render(3);
  ASSERT_EQ(depth.size(), f.depth.size());
  int valid = 0;
  for (size_t i = 0; i < depth.size(); ++i) {
    if (depth[i] <= 0.0f) continue;
    ++valid;
    EXPECT_NEAR(depth[i], f.depth[i], 5e-4) << i;
  }
  EXPECT_GT(valid, static_cast<int>(depth.size() / 2));
}

TEST(SynthLayouts, TartanAirLayoutReadsBackThroughTheTrainersReader) {
  const auto dir = testing::MakeTempDir("synth_tartanair");
  const SynthOptions o = Tiny("outdoor", "tartanair");
  WriteSynthDataset(o, dir);
  const Trajectory expected = SynthSequence(o).GroundTruth();
  // pose_left.txt lines through the trainer's NED conversion: 1e-9.
  std::ifstream in(dir / "pose_left.txt");
  Trajectory got;
  double v[7];
  while (in >> v[0] >> v[1] >> v[2] >> v[3] >> v[4] >> v[5] >> v[6]) got.world_from_cam.push_back(TartanAirWorldFromCam(v));
  ExpectSamePoses(got, expected, 1e-9);
  // The whole sequence through TartanAirSequence: images, depth with the sky masked, poses (float).
  const TartanAirSequence seq = TartanAirSequence::Open(dir);
  EXPECT_EQ(seq.layout(), TartanAirLayout::kRaw);
  ASSERT_EQ(seq.size(), 6);
  SynthSequence render(o);
  const TartanAirFrame frame = seq.Load(2);
  const SynthFrame f = render.Render(2);
  EXPECT_EQ(frame.image.pixels, f.image.pixels);
  // The intrinsics come from intrinsics.txt, not TartanAir's fixed 320 / 320 / 240.
  EXPECT_FLOAT_EQ(frame.intrinsics(0, 0), static_cast<float>(render.intrinsics().fx));
  EXPECT_FLOAT_EQ(frame.intrinsics(0, 2), 31.5f);
  EXPECT_FLOAT_EQ(frame.intrinsics(1, 2), 23.5f);
  ASSERT_EQ(frame.depth.size(), f.depth.size());
  int sky = 0;
  for (size_t i = 0; i < f.depth.size(); ++i) {
    if (f.depth[i] < 0) {
      EXPECT_GE(frame.depth[i], 1000.0f);  // the reader's sky threshold
      ++sky;
    } else {
      EXPECT_EQ(frame.depth[i], f.depth[i]);
    }
  }
  EXPECT_GT(sky, 0);  // the outdoor world shows sky
  EXPECT_LT((frame.world_from_cam.cast<double>() - expected.world_from_cam[2]).cwiseAbs().maxCoeff(), 1e-4);
}

TEST(SynthLayouts, WorldJsonRegeneratesTheFolder) {
  const auto dir = testing::MakeTempDir("synth_regenerate");
  SynthOptions o = Tiny("indoor", "kitti");
  o.motion_blur_samples = 3;
  WriteSynthDataset(o, dir);
  std::ifstream in(dir / "world.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j.at("seed").get<uint64_t>(), 5u);
  const SynthOptions back = SynthOptionsFromJson(j, "world.json");
  EXPECT_EQ(back.motion_blur_samples, 3);
  const auto dir2 = testing::MakeTempDir("synth_regenerate2");
  WriteSynthDataset(back, dir2);
  for (const char* name : {"image_2/000000.png", "image_2/000005.png"}) {
    EXPECT_EQ(ReadImageRgb(dir / name).pixels, ReadImageRgb(dir2 / name).pixels) << name;
  }
  nlohmann::json bad = j;
  bad["colour"] = 1;
  try {
    SynthOptionsFromJson(bad, "world.json");
    FAIL() << "unknown key accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("colour"), std::string::npos);
  }
}

TEST(SynthSpec, ParsesKeysAndNamesBadOnes) {
  const SynthOptions o = ParseSynthSpec("synth:outdoor?seed=3&frames=250&size=128x96&route=loop&noise=0&jitter=0");
  EXPECT_EQ(o.world.kind, "outdoor");
  EXPECT_EQ(o.world.seed, 3u);
  EXPECT_EQ(o.path.seed, 3u);
  EXPECT_EQ(o.path.frames, 250);
  EXPECT_EQ(o.width, 128);
  EXPECT_EQ(o.height, 96);
  EXPECT_EQ(o.path.route, "loop");
  EXPECT_EQ(o.noise_sigma, 0.0);
  EXPECT_FALSE(o.photometric_jitter);
  for (const std::string bad : {"synth:cave", "synth:indoor?seed", "synth:indoor?sizes=3", "synth:indoor?size=12",
                                "synth:indoor?frames=x", "synth:indoor?jitter=2"}) {
    EXPECT_THROW(ParseSynthSpec(bad), Error) << bad;
  }
  try {
    ParseSynthSpec("synth:indoor?colour=1");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("colour"), std::string::npos);
  }
  // Unknown route: named when the sequence is built.
  try {
    SynthSequence s(ParseSynthSpec("synth:indoor?route=figure8&frames=5"));
    FAIL() << "route accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("figure8"), std::string::npos);
  }
}

TEST(SynthSpec, FrameSourceStreamsFramesWithTimestampNames) {
  std::shared_ptr<SynthSequence> sequence;
  FrameSourceOptions fo;
  fo.frame_interval = 2;
  auto source = OpenSynthFrameSource("synth:indoor?seed=1&frames=7&size=64x48", fo, &sequence);
  EXPECT_EQ(source->size_hint(), 4);
  std::vector<std::string> names;
  while (auto f = source->Next()) {
    EXPECT_EQ(f->image.width, 64);
    EXPECT_EQ(f->image.pixels, sequence->Render(f->index).image.pixels);
    names.push_back(f->name);
  }
  EXPECT_EQ(names, (std::vector<std::string>{"0.000000.png", "0.066667.png", "0.133333.png", "0.200000.png"}));
}

}  // namespace
}  // namespace render
}  // namespace scal3r
