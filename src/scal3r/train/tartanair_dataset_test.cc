// The 4-view sampler, the colour jitter, and the batch loader's epoch order over every sequence
// (tiny TartanAir folders written by the test).
#include "scal3r/train/tartanair_dataset.h"

#include <algorithm>
#include <set>

#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/npy.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace train {
namespace {

TEST(ViewSampler, FramesAreInTheSequenceAndFollowTheCaseProbabilities) {
  ViewSamplerOptions o;
  std::mt19937_64 rng(7);
  int video = 0, fixed = 0, total = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    const int64_t length = 40, start = trial % 30;
    const SampledViews s = SampleViews(length, start, o, rng);
    ASSERT_EQ(s.frames.size(), 4u);
    EXPECT_EQ(std::set<int64_t>(s.frames.begin(), s.frames.end()).size(), 4u) << "distinct frames";
    for (const int64_t f : s.frames) {
      EXPECT_GE(f, start);
      EXPECT_LT(f, length);
    }
    EXPECT_EQ(*std::min_element(s.frames.begin(), s.frames.end()), start);  // the start frame is always in
    if (s.is_video) {
      ++video;
      EXPECT_TRUE(std::is_sorted(s.frames.begin(), s.frames.end()));
      const int64_t d = s.frames[1] - s.frames[0];
      if (s.frames[2] - s.frames[1] == d && s.frames[3] - s.frames[2] == d) ++fixed;
    }
    ++total;
  }
  // video 0.8; of those, 0.8 fixed (random strides are equal by chance now and then).
  EXPECT_NEAR(static_cast<double>(video) / total, 0.8, 0.03);
  EXPECT_NEAR(static_cast<double>(fixed) / video, 0.8, 0.06);
}

TEST(ViewSampler, ExactAndRepeatCases) {
  ViewSamplerOptions o;
  std::mt19937_64 rng(3);
  // Exactly 3 frames after the start: consecutive, no randomness.
  const SampledViews exact = SampleViews(10, 6, o, rng);
  EXPECT_EQ(exact.frames, (std::vector<int64_t>{6, 7, 8, 9}));
  EXPECT_TRUE(exact.is_video);
  // Two frames after the start: the repeat branch puts frames in twice.
  bool repeated = false;
  for (int k = 0; k < 50; ++k) {
    const SampledViews r = SampleViews(10, 7, o, rng);
    ASSERT_EQ(r.frames.size(), 4u);
    for (const int64_t f : r.frames) EXPECT_LT(f, 10);
    repeated = repeated || std::set<int64_t>(r.frames.begin(), r.frames.end()).size() < 4;
  }
  EXPECT_TRUE(repeated);
  o.allow_repeat = false;
  EXPECT_THROW(SampleViews(10, 7, o, rng), scal3r::Error);
}

TEST(ColorJitter, IdentityAndSequenceConsistency) {
  const std::vector<uint8_t> rgb = {0, 128, 255, 10, 20, 30, 200, 100, 50, 255, 255, 255};
  ColorJitter identity;
  const std::vector<float> planes = identity.Apply(rgb, 2, 2);
  for (int c = 0; c < 3; ++c) {
    for (int i = 0; i < 4; ++i) EXPECT_NEAR(planes[c * 4 + i], (rgb[i * 3 + c] / 255.0f - 0.5f) / 0.5f, 1e-6);
  }
  std::mt19937_64 rng(11);
  const ColorJitter j = ColorJitter::Draw(rng);
  EXPECT_GE(j.brightness, 0.5);
  EXPECT_LE(j.brightness, 1.5);
  EXPECT_LE(std::abs(j.hue), 0.1);
  // One draw gives the same result for every view of a sample; values stay in [-1, 1].
  const std::vector<float> a = j.Apply(rgb, 2, 2), b = j.Apply(rgb, 2, 2);
  EXPECT_EQ(a, b);
  for (const float v : a) {
    EXPECT_GE(v, -1.0f);
    EXPECT_LE(v, 1.0f);
  }
  // Brightness alone scales.
  ColorJitter bright;
  bright.brightness = 0.5;
  const std::vector<float> half = bright.Apply(rgb, 2, 2);
  EXPECT_NEAR(half[2], ((200 / 255.0f) * 0.5f - 0.5f) / 0.5f, 1e-6);  // red plane, pixel 2 (R = 200)
}

// Three raw TartanAir sequences of 6 frames (16x12, constant depth 2, camera sliding along NED x).
void WriteTinySequences(const std::filesystem::path& root) {
  for (int q = 0; q < 3; ++q) {
    const auto dir = root / ("seq_" + std::to_string(q));
    std::filesystem::create_directories(dir / "image_left");
    std::filesystem::create_directories(dir / "depth_left");
    std::ofstream(dir / "intrinsics.txt") << "10 10 7.5 5.5 16 12\n";
    std::ofstream poses(dir / "pose_left.txt");
    for (int f = 0; f < 6; ++f) {
      char stem[16];
      std::snprintf(stem, sizeof(stem), "%06d", f);
      cv::Mat img(12, 16, CV_8UC3, cv::Scalar(40 * q, 20 * f, 100));
      ASSERT_TRUE(cv::imwrite((dir / "image_left" / (std::string(stem) + "_left.png")).string(), img));
      WriteNpy(dir / "depth_left" / (std::string(stem) + "_left_depth.npy"), {12, 16}, std::vector<float>(12 * 16, 2.0f));
      poses << 0.1 * f << " 0 0 0 0 0 1\n";
    }
  }
}

TEST(BatchLoader, AnEpochShorterThanTheDatasetStillDrawsFromEverySequence) {
  const auto root = testing::MakeTempDir("loader_order");
  WriteTinySequences(root);
  DatasetOptions d;
  d.roots = {root};
  d.resolutions = {{16, 12}};
  d.aug_crop = 0;
  d.color_jitter = false;
  d.sampler.num_views = 2;
  const TartanAirDataset dataset(d);
  ASSERT_EQ(dataset.sequences().size(), 3u);
  LoaderOptions l;
  l.batch_size = 1;
  l.samples_per_epoch = 3;  // the "N @ D" resizing, N far below the 15 start frames
  l.workers = 0;
  BatchLoader loader(dataset, l, torch::kCPU);
  std::set<std::string> seen;
  for (int64_t epoch = 0; epoch < 8; ++epoch) {
    loader.StartEpoch(epoch);
    for (int64_t b = 0; b < loader.batches_per_epoch(); ++b) seen.insert(loader.Next().samples[0].sequence);
  }
  EXPECT_EQ(seen.size(), 3u) << "an epoch of N samples must be N draws from a permutation of the whole dataset";
  // The same epoch twice: the same samples (seeded by seed and epoch only).
  loader.StartEpoch(5);
  const auto a = loader.Next();
  loader.StartEpoch(5);
  const auto b = loader.Next();
  EXPECT_EQ(a.samples[0].sequence, b.samples[0].sequence);
  EXPECT_EQ(a.samples[0].views.frames, b.samples[0].views.frames);
  std::filesystem::remove_all(root);
}

// Data-parallel loading: rank r of n with batch b builds samples [r b, (r + 1) b) of the global
// batch that one process builds with batch n b, image for image; the ranks' slices are disjoint.
TEST(BatchLoader, RankSlicesTogetherAreTheGlobalBatch) {
  const auto root = testing::MakeTempDir("loader_ranks");
  WriteTinySequences(root);
  DatasetOptions d;
  d.roots = {root};
  d.resolutions = {{16, 12}, {12, 8}};
  d.sampler.num_views = 2;
  const TartanAirDataset dataset(d);
  LoaderOptions whole;
  whole.batch_size = 6;
  whole.samples_per_epoch = 12;
  whole.workers = 0;
  whole.seed = 7;
  BatchLoader one(dataset, whole, torch::kCPU);
  std::vector<std::unique_ptr<BatchLoader>> ranks;
  for (int r = 0; r < 3; ++r) {
    LoaderOptions l = whole;
    l.batch_size = 2;
    l.rank = r;
    l.world_size = 3;
    ranks.push_back(std::make_unique<BatchLoader>(dataset, l, torch::kCPU));
  }
  ASSERT_EQ(one.batches_per_epoch(), 2);
  for (const auto& r : ranks) ASSERT_EQ(r->batches_per_epoch(), 2);
  for (int64_t epoch = 0; epoch < 2; ++epoch) {
    one.StartEpoch(epoch);
    for (const auto& r : ranks) r->StartEpoch(epoch);
    for (int64_t b = 0; b < 2; ++b) {
      const TrainBatch global = one.Next();
      for (int r = 0; r < 3; ++r) {
        const TrainBatch part = ranks[static_cast<size_t>(r)]->Next();
        ASSERT_EQ(part.width, global.width);
        for (size_t v = 0; v < global.images.size(); ++v) {
          EXPECT_TRUE(torch::equal(part.images[v], global.images[v].narrow(0, 2 * r, 2))) << epoch << " " << b << " " << r;
          EXPECT_TRUE(torch::equal(part.targets[v].camera_pose, global.targets[v].camera_pose.narrow(0, 2 * r, 2)));
        }
        for (int k = 0; k < 2; ++k) {
          EXPECT_EQ(part.samples[static_cast<size_t>(k)].views.frames, global.samples[static_cast<size_t>(2 * r + k)].views.frames);
        }
      }
    }
  }
  LoaderOptions bad = whole;
  bad.world_size = 2;
  bad.rank = 2;
  EXPECT_FALSE(bad.Check());
  std::filesystem::remove_all(root);
}

}  // namespace
}  // namespace train
}  // namespace scal3r
