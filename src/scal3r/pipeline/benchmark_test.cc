// The 7-Scenes cloud score on a generated sequence with point maps made from its own ground truth:
// a perfect prediction scores 0, a prediction at another scale and in another world frame is
// aligned back to 0, a wrong depth is measured; plus the KITTI loop settings and variant names.
#include "scal3r/pipeline/benchmark.h"

#include <gtest/gtest.h>

#include "scal3r/io/benchmark_datasets_testing.h"
#include "scal3r/io/camera_intrinsics.h"
#include "scal3r/io/image_preprocess.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;

// Frame i's point map at the network resolution of CUT3R's 224 preprocessing, back-projected from
// the ground-truth depth with the dataset's intrinsics, scaled by `scale`; pixels left of column
// `bump_from` (network) get `bump` metres more depth along their ray.
struct PointMap {
  PreprocessedImage pre;
  std::vector<float> points, conf;
};

PointMap MakePointMap(const BenchmarkSequence& s, size_t i, float scale, int bump_from = 1 << 30, float bump = 0.0f,
                      int size = 224) {
  int w = 0, h = 0;
  const std::vector<float> depth = ReadSevenScenesDepth(s.depths[i], &w, &h);
  RgbImage image;
  image.width = w;
  image.height = h;
  image.pixels.assign(static_cast<size_t>(w) * h * 3, 128);
  PointMap m;
  m.pre = PreprocessLikeCut3r(image, size);
  const int nw = m.pre.image.width, nh = m.pre.image.height;
  m.points.assign(static_cast<size_t>(nw) * nh * 3, 0.0f);
  m.conf.assign(static_cast<size_t>(nw) * nh, 1.0f);
  for (int y = 0; y < nh; ++y) {
    for (int x = 0; x < nw; ++x) {
      // The depth map resized as cv2 INTER_NEAREST does, at the pixel's position in the frame.
      const int u = static_cast<int>(std::floor((x + m.pre.crop_left) * static_cast<double>(w) / m.pre.resized_width));
      const int v = static_cast<int>(std::floor((y + m.pre.crop_top) * static_cast<double>(h) / m.pre.resized_height));
      const Eigen::Vector2d o = NetworkToOriginalPixel(Eigen::Vector2d(x, y), m.pre, w, h);
      float z = depth[static_cast<size_t>(v) * w + u];
      if (z <= 0.0f) z = 5.0f;  // anything: no ground truth there
      if (x >= bump_from) z += bump;
      float* p = &m.points[3 * (static_cast<size_t>(y) * nw + x)];
      p[0] = scale * static_cast<float>((o.x() - 320.0) * z / 525.0);
      p[1] = scale * static_cast<float>((o.y() - 240.0) * z / 525.0);
      p[2] = scale * z;
    }
  }
  return m;
}

FramePointMap View(const PointMap& m, int64_t frame) {
  FramePointMap v;
  v.frame = frame;
  v.width = m.pre.image.width;
  v.height = m.pre.image.height;
  v.points = m.points.data();
  v.conf = m.conf.data();
  v.pre = &m.pre;
  v.original_width = 640;
  v.original_height = 480;
  return v;
}

TEST(Benchmark, SevenScenesCloudScore) {
  const fs::path root = testing::MakeTempDir("benchmark_7scenes");
  testing::WriteMiniSequence(BenchmarkDataset::kSevenScenes, root, "fire/seq-04", 3);
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "fire/seq-04");

  // Perfect points and the ground-truth poses: everything 0, normals agree.
  SevenScenesCloudScorer perfect(s);
  for (size_t i = 0; i < 3; ++i) perfect.Add(View(MakePointMap(s, i, 1.0f), static_cast<int64_t>(i)));
  const SevenScenesScore p = perfect.Score(s.ground_truth);
  EXPECT_NEAR(p.alignment_scale, 1.0, 1e-6);
  EXPECT_LT(p.metrics.accuracy_mean, 1e-4);
  EXPECT_LT(p.metrics.completeness_mean, 1e-4);
  EXPECT_GT(p.metrics.nc_mean, 0.999);
  // 3 frames x the network pixels of the centre (7/16 x 7/12 of 640 x 480 = 280 x 280 of the 480 x
  // 480 square the 224 crop sees: (224 * 280 / 480)^2 ~ 17,000), minus nothing (the invalid
  // corner is outside the centre).
  EXPECT_NEAR(static_cast<double>(p.metrics.predicted_points) / 3.0, 224.0 * 224.0 * (280.0 / 480.0) * (280.0 / 480.0),
              600.0);

  // At CUT3R's 512 x 384 the scored centre is exactly its 224 x 224 crop (rows 80-303, columns
  // 144-367) of every frame.
  BenchmarkSequenceOptions first_only;
  first_only.max_frames = 1;
  const BenchmarkSequence s1 = LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "fire/seq-04", first_only);
  SevenScenesCloudScorer full(s1);
  const PointMap m512 = MakePointMap(s1, 0, 1.0f, 1 << 30, 0.0f, 512);
  ASSERT_EQ(m512.pre.image.width, 512);
  ASSERT_EQ(m512.pre.image.height, 384);
  full.Add(View(m512, 0));
  const SevenScenesScore f = full.Score(s1.ground_truth);
  EXPECT_EQ(f.metrics.predicted_points, 224u * 224u);
  EXPECT_LT(f.metrics.accuracy_mean, 1e-4);

  // Half the scale, another world frame (the run's first pose is the identity): aligned back.
  Trajectory estimate = s.ground_truth;
  const Eigen::Matrix4d first_inv = s.ground_truth.world_from_cam[0].inverse();
  for (Eigen::Matrix4d& m : estimate.world_from_cam) {
    m = first_inv * m;
    m.topRightCorner<3, 1>() *= 0.5;
  }
  SevenScenesCloudScorer scaled(s);
  for (size_t i = 0; i < 3; ++i) scaled.Add(View(MakePointMap(s, i, 0.5f), static_cast<int64_t>(i)));
  const SevenScenesScore h = scaled.Score(estimate);
  EXPECT_NEAR(h.alignment_scale, 2.0, 1e-4);
  EXPECT_LT(h.metrics.accuracy_mean, 1e-3);
  EXPECT_LT(h.metrics.completeness_median, 1e-3);

  // 5 cm more depth on the right part of every frame: accuracy sees it.
  SevenScenesCloudScorer bumped(s);
  for (size_t i = 0; i < 3; ++i) bumped.Add(View(MakePointMap(s, i, 1.0f, 112, 0.05f), static_cast<int64_t>(i)));
  const SevenScenesScore b = bumped.Score(s.ground_truth);
  EXPECT_GT(b.metrics.accuracy_mean, 0.01);
  EXPECT_LT(b.metrics.accuracy_mean, 0.05);

  // Bad input: a depth map of another size, a pose count mismatch.
  FramePointMap wrong = View(MakePointMap(s, 0, 1.0f), 0);
  wrong.original_width = 320;
  EXPECT_THROW(perfect.Add(wrong), Error);
  Trajectory two = s.ground_truth.Subset({0, 1});
  EXPECT_THROW(perfect.Score(two), Error);
}

TEST(Benchmark, KittiLoopSettingsAndNames) {
  double threshold = 0.0;
  int gap = 0;
  ASSERT_TRUE(KittiLoopSettings("08", &threshold, &gap));
  EXPECT_DOUBLE_EQ(threshold, 0.45);
  EXPECT_EQ(gap, 500);
  ASSERT_TRUE(KittiLoopSettings("02", &threshold, &gap));
  EXPECT_DOUBLE_EQ(threshold, 0.50);
  EXPECT_EQ(gap, 200);
  for (const char* none : {"01", "03", "04", "10"}) EXPECT_FALSE(KittiLoopSettings(none, &threshold, &gap)) << none;
  for (const char* v : {"scal3r", "chain", "global-anchor"}) EXPECT_EQ(ToString(BenchmarkVariantFromString(v)), v);
  EXPECT_THROW(BenchmarkVariantFromString("anchor"), Error);
}

}  // namespace
}  // namespace scal3r
