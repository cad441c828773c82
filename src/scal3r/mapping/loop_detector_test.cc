#include "scal3r/mapping/loop_detector.h"

#include <random>
#include <sstream>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

Eigen::VectorXf RandomUnit(std::mt19937& rng, int dim) {
  std::normal_distribution<float> normal;
  Eigen::VectorXf v(dim);
  for (int i = 0; i < dim; ++i) v(i) = normal(rng);
  return v.normalized();
}

Eigen::VectorXf Near(std::mt19937& rng, const Eigen::VectorXf& v, float noise) {
  return (v + noise * RandomUnit(rng, static_cast<int>(v.size()))).normalized();
}

LoopDetectorOptions SmallOptions() {
  LoopDetectorOptions o;
  o.index.dimension = 64;
  o.temporal_gap = 20;
  o.nms_window = 5;
  o.num_init_frames = 3;
  return o;
}

TEST(PlaceIndex, ExactInnerProductSearch) {
  std::mt19937 rng(1);
  PlaceIndexOptions options;
  options.dimension = 32;
  auto index = PlaceIndex::Create(options);
  std::vector<Eigen::VectorXf> v;
  for (int i = 0; i < 50; ++i) {
    v.push_back(RandomUnit(rng, 32));
    index->Add(1000 + i, v.back());
  }
  const auto matches = index->Query(v[7], 3);
  ASSERT_EQ(matches.size(), 3u);
  EXPECT_EQ(matches[0].keyframe_id, 1007);
  EXPECT_NEAR(matches[0].similarity, 1.0f, 1e-5f);
  EXPECT_GE(matches[0].similarity, matches[1].similarity);
  EXPECT_EQ(index->Query(v[0], 100).size(), 50u);
  EXPECT_THROW(index->Add(1, Eigen::VectorXf::Zero(31)), Error);
}

TEST(LoopDetector, FindsPlantedRevisitsOnly) {
  std::mt19937 rng(2);
  LoopDetector detector(SmallOptions());
  std::vector<Eigen::VectorXf> frames;
  for (int t = 0; t < 100; ++t) frames.push_back(RandomUnit(rng, 64));
  frames[80] = Near(rng, frames[10], 0.05f);  // a revisit of frame 10
  frames[90] = Near(rng, frames[85], 0.05f);  // similar but too close in time
  std::vector<LoopCandidate> found;
  for (int t = 0; t < 100; ++t) {
    for (const auto& c : detector.ProcessKeyframe(t, frames[static_cast<size_t>(t)])) found.push_back(c);
  }
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(detector.TakePendingReferences(), (std::vector<frame_t>{10}));
  EXPECT_TRUE(detector.TakePendingReferences().empty());
  EXPECT_EQ(found[0].query_frame, 80);
  EXPECT_EQ(found[0].past_frame, 10);
  EXPECT_GT(found[0].similarity, 0.85f);
  EXPECT_EQ(detector.num_indexed(), 97);  // init frames 0..2 are not added
}

TEST(LoopDetector, NmsThresholdAndMaxPerFrame) {
  std::mt19937 rng(3);
  LoopDetectorOptions options = SmallOptions();
  options.max_loops_per_frame = 1;
  LoopDetector detector(options);
  const Eigen::VectorXf place = RandomUnit(rng, 64);
  int accepted = 0;
  for (int t = 0; t < 60; ++t) {
    // Frames 10-12 and 40-44 show the same place; everything else is random.
    const bool same = (t >= 10 && t <= 12) || (t >= 40 && t <= 44);
    const auto c = detector.ProcessKeyframe(t, same ? Near(rng, place, 0.05f) : RandomUnit(rng, 64));
    EXPECT_LE(c.size(), 1u);
    accepted += static_cast<int>(c.size());
    // The first revisit frame is accepted; its neighbours (40-44 against 10-12) are suppressed.
    if (t == 40) {
      EXPECT_EQ(c.size(), 1u);
    }
    if (t > 40 && t <= 44) {
      EXPECT_TRUE(c.empty()) << t;
    }
  }
  EXPECT_EQ(accepted, 1);
  // Below the threshold nothing is accepted.
  options.similarity_threshold = 0.999;
  LoopDetector strict(options);
  for (int t = 0; t < 60; ++t) {
    EXPECT_TRUE(strict.ProcessKeyframe(t, t == 50 ? Near(rng, place, 0.2f) : (t == 5 ? place : RandomUnit(rng, 64))).empty());
  }
}

TEST(LoopDetector, OnlyArchivedKeyframesAreInjected) {
  std::mt19937 rng(4);
  LoopDetector detector(SmallOptions());
  std::vector<Eigen::VectorXf> frames;
  for (int t = 0; t < 100; ++t) frames.push_back(RandomUnit(rng, 64));
  frames[70] = Near(rng, frames[10], 0.05f);
  frames[95] = Near(rng, frames[40], 0.05f);
  const auto archived = [](frame_t f) { return f != 10; };  // frame 10 fell out of the archive
  std::vector<LoopCandidate> found;
  for (int t = 0; t < 100; ++t) {
    for (const auto& c : detector.ProcessKeyframe(t, frames[static_cast<size_t>(t)], archived)) found.push_back(c);
  }
  ASSERT_EQ(found.size(), 1u);
  EXPECT_EQ(found[0].past_frame, 40);
  EXPECT_EQ(detector.TakePendingReferences(), (std::vector<frame_t>{40}));
}

// Save / Load (run checkpoints): the loaded index holds the same ids and vectors (the same matches,
// the same similarities, bit for bit) and takes more; another dimension or description is refused.
TEST(PlaceIndex, SavedAndLoadedGivesTheSameMatches) {
  std::mt19937 rng(2);
  for (const char* description : {"Flat", "HNSW8"}) {
    SCOPED_TRACE(description);
    PlaceIndexOptions options;
    options.dimension = 32;
    options.description = description;
    auto index = PlaceIndex::Create(options);
    for (int i = 0; i < 40; ++i) index->Add(500 + 3 * i, RandomUnit(rng, 32));
    std::ostringstream os;
    BinaryWriter w(&os);
    index->Save(w);
    auto loaded = PlaceIndex::Create(options);
    BinaryReader r(os.str(), "index.bin");
    loaded->Load(r);
    EXPECT_TRUE(r.at_end());
    ASSERT_EQ(loaded->size(), 40);
    const Eigen::VectorXf extra = RandomUnit(rng, 32);
    index->Add(9999, extra);
    loaded->Add(9999, extra);
    for (int q = 0; q < 10; ++q) {
      const Eigen::VectorXf query = RandomUnit(rng, 32);
      const std::vector<PlaceMatch> a = index->Query(query, 5), b = loaded->Query(query, 5);
      ASSERT_EQ(a.size(), b.size());
      for (size_t k = 0; k < a.size(); ++k) {
        EXPECT_EQ(a[k].keyframe_id, b[k].keyframe_id);
        EXPECT_EQ(a[k].similarity, b[k].similarity);
      }
    }
    EXPECT_EQ(loaded->Query(extra, 1).at(0).keyframe_id, 9999);
    PlaceIndexOptions other = options;
    other.dimension = 16;
    auto wrong = PlaceIndex::Create(other);
    BinaryReader again(os.str(), "index.bin");
    EXPECT_THROW(wrong->Load(again), Error);
  }
}

}  // namespace
}  // namespace scal3r
