#include "scal3r/train/loop_training.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace train {
namespace {

constexpr int kW = 64, kH = 48;

Eigen::Matrix3f Intrinsics() {
  Eigen::Matrix3f K;
  K << 50, 0, 32, 0, 50, 24, 0, 0, 1;
  return K;
}

Eigen::Matrix4f Translation(float x) {
  Eigen::Matrix4f T = Eigen::Matrix4f::Identity();
  T(0, 3) = x;
  return T;
}

TEST(FrameOverlap, CountsWhatTheOtherCameraSeesOfAPlane) {
  const std::vector<float> plane(kW * kH, 2.0f);
  PlaceOverlapOptions o;
  const Eigen::Matrix3f K = Intrinsics();
  EXPECT_FLOAT_EQ(FrameOverlap(plane, K, Eigen::Matrix4f::Identity(), plane, K, Eigen::Matrix4f::Identity(), kW, kH, o), 1.0f);
  // The footprint at 2 m is 64 * 2 / 50 = 2.56 m wide: half a footprint to the right sees the right
  // 8 of the 16 sample columns.
  EXPECT_FLOAT_EQ(FrameOverlap(plane, K, Eigen::Matrix4f::Identity(), plane, K, Translation(1.28f), kW, kH, o), 0.5f);
  // Turned around: nothing in front.
  Eigen::Matrix4f back = Eigen::Matrix4f::Identity();
  back(0, 0) = -1;
  back(2, 2) = -1;
  EXPECT_FLOAT_EQ(FrameOverlap(plane, K, Eigen::Matrix4f::Identity(), plane, K, back, kW, kH, o), 0.0f);
  // Occluded: the other camera sees a wall at 1 m where the points are at 2 m.
  const std::vector<float> wall(kW * kH, 1.0f);
  EXPECT_FLOAT_EQ(FrameOverlap(plane, K, Eigen::Matrix4f::Identity(), wall, K, Eigen::Matrix4f::Identity(), kW, kH, o), 0.0f);
  // Within the depth tolerance (10 %) it is seen.
  const std::vector<float> close(kW * kH, 2.1f);
  EXPECT_FLOAT_EQ(FrameOverlap(plane, K, Eigen::Matrix4f::Identity(), close, K, Eigen::Matrix4f::Identity(), kW, kH, o), 1.0f);
  // A frame of sky (depth < 0) has no valid samples: no overlap at all.
  const std::vector<float> sky(kW * kH, -1.0f);
  EXPECT_FLOAT_EQ(FrameOverlap(sky, K, Eigen::Matrix4f::Identity(), plane, K, Eigen::Matrix4f::Identity(), kW, kH, o), 0.0f);
}

// The loss of every anchor written out with loops, in double.
double ReferenceMultiSimilarity(const torch::Tensor& D, const torch::Tensor& pos, const torch::Tensor& neg,
                                const MultiSimilarityOptions& o) {
  const int64_t N = D.size(0);
  const torch::Tensor S = torch::matmul(D, D.t()).to(torch::kFloat64);
  const auto s = S.accessor<double, 2>();
  const auto p = pos.accessor<bool, 2>();
  const auto n = neg.accessor<bool, 2>();
  double total = 0.0;
  for (int64_t i = 0; i < N; ++i) {
    double min_pos = INFINITY, max_neg = -INFINITY;
    for (int64_t j = 0; j < N; ++j) {
      if (j == i) continue;
      if (p[i][j]) min_pos = std::min(min_pos, s[i][j]);
      if (n[i][j] && !p[i][j]) max_neg = std::max(max_neg, s[i][j]);
    }
    double sp = 0.0, sn = 0.0;
    for (int64_t j = 0; j < N; ++j) {
      if (j == i) continue;
      if (p[i][j] && s[i][j] - o.epsilon < max_neg) sp += std::exp(-o.alpha * (s[i][j] - o.base));
      if (n[i][j] && !p[i][j] && s[i][j] + o.epsilon > min_pos) sn += std::exp(o.beta * (s[i][j] - o.base));
    }
    total += std::log1p(sp) / o.alpha + std::log1p(sn) / o.beta;
  }
  return total / N;
}

TEST(MultiSimilarityLoss, EqualsTheFormulaWithTheMinerOnRandomBatches) {
  torch::manual_seed(3);
  const MultiSimilarityOptions o;
  for (int trial = 0; trial < 5; ++trial) {
    const int64_t N = 12;
    torch::Tensor D = torch::randn({N, 6}, torch::kFloat64);
    D = D / D.norm(2, 1, true);
    const torch::Tensor labels = torch::randint(0, 3, {N});
    const torch::Tensor pos = labels.unsqueeze(0).eq(labels.unsqueeze(1));
    // Some pairs are neither (ignored): every pair of two odd indices of different labels.
    const torch::Tensor odd = (torch::arange(N) % 2).to(torch::kBool);
    const torch::Tensor ignored = odd.unsqueeze(0).logical_and(odd.unsqueeze(1)).logical_and(pos.logical_not());
    const torch::Tensor neg = pos.logical_not().logical_and(ignored.logical_not());
    MultiSimilarityStats stats;
    const double loss = MultiSimilarityLoss(D, pos, neg, o, &stats).item<double>();
    EXPECT_NEAR(loss, ReferenceMultiSimilarity(D, pos, neg, o), 1e-9) << "trial " << trial;
    EXPECT_EQ(stats.positive_pairs, pos.sum().item<int64_t>() - N);  // the diagonal is not a pair
    EXPECT_LE(stats.mined_positive, stats.positive_pairs);
    EXPECT_LE(stats.mined_negative, stats.negative_pairs);
  }
}

TEST(MultiSimilarityLoss, SeparatedPlacesCostNothingAndAHardPairCostsItsTerms) {
  const MultiSimilarityOptions o;
  const auto unit = [](double angle) { return std::vector<double>{std::cos(angle), std::sin(angle)}; };
  const auto batch = [&](double pos_angle) {
    const auto a = unit(0.0), p = unit(pos_angle), n = unit(std::acos(0.5));
    return torch::tensor({a[0], a[1], p[0], p[1], n[0], n[1]}, torch::kFloat64).reshape({3, 2});
  };
  // Anchor 0 and 1 are one place, 2 another.
  const torch::Tensor pos = torch::tensor({0, 1, 0, 1, 0, 0, 0, 0, 0}, torch::kBool).reshape({3, 3});
  const torch::Tensor neg = torch::tensor({0, 0, 1, 0, 0, 1, 1, 1, 0}, torch::kBool).reshape({3, 3});
  // The positive equals the anchor (S = 1) and the negative is at S = 0.5: the miner keeps nothing.
  MultiSimilarityStats stats;
  EXPECT_DOUBLE_EQ(MultiSimilarityLoss(batch(0.0), pos, neg, o, &stats).item<double>(), 0.0);
  EXPECT_EQ(stats.mined_positive, 0);
  EXPECT_EQ(stats.mined_negative, 0);
  // The positive at S = 0.3, below the negative's 0.5: anchor 0 keeps both pairs.
  const torch::Tensor D = batch(std::acos(0.3));
  const torch::Tensor S = torch::matmul(D, D.t());
  const double s02 = S[0][2].item<double>(), s12 = S[1][2].item<double>();
  ASSERT_NEAR(s02, 0.5, 1e-12);
  double expected = std::log1p(std::exp(-0.3)) + std::log1p(std::exp(50.0 * 0.5)) / 50.0;  // anchor 0
  // Anchor 1: its positive (0.3) is kept when 0.3 - 0.1 < S_12; its negative when S_12 + 0.1 > 0.3.
  if (0.3 - 0.1 < s12) expected += std::log1p(std::exp(-0.3));
  if (s12 + 0.1 > 0.3) expected += std::log1p(std::exp(50.0 * s12)) / 50.0;
  EXPECT_NEAR(MultiSimilarityLoss(D, pos, neg, o).item<double>(), expected / 3.0, 1e-12);
}

// Two sequences of random images; sequence 0 revisits its start at the end.
std::vector<PlaceSequence> ToySequences(int frames) {
  torch::manual_seed(11);
  std::vector<PlaceSequence> out(2);
  for (int s = 0; s < 2; ++s) {
    PlaceSequence& q = out[s];
    q.dir = "toy_" + std::to_string(s);
    for (int i = 0; i < frames; ++i) q.frames.push_back(i);
    q.images = torch::randint(0, 256, {frames, 3, kH, kW}, torch::kUInt8);
    q.overlap = Eigen::MatrixXf::Zero(frames, frames);
    for (int a = 0; a < frames; ++a) {
      for (int b = 0; b < frames; ++b) {
        const int d = std::abs(a - b);
        q.overlap(a, b) = d == 0 ? 1.0f : d <= 2 ? 0.6f : d == 3 ? 0.2f : 0.0f;
      }
    }
  }
  out[0].overlap(0, frames - 1) = out[0].overlap(frames - 1, 0) = 0.7f;
  return out;
}

TEST(SamplePlaceBatch, PlacesAreCovisibleAndEveryPairIsLabelledFromTheOverlap) {
  const std::vector<PlaceSequence> seqs = ToySequences(20);
  const PlaceLabelOptions labels;
  std::mt19937_64 rng(5);
  const PlaceBatch b = SamplePlaceBatch(seqs, 6, 4, labels, &rng);
  ASSERT_EQ(b.images.size(0), 24);
  ASSERT_EQ(b.source.size(), 24u);
  const auto P = b.positive.accessor<bool, 2>();
  const auto Q = b.negative.accessor<bool, 2>();
  for (int place = 0; place < 6; ++place) {
    const auto [s, anchor] = b.source[4 * place];
    for (int k = 1; k < 4; ++k) {
      const auto [s2, f] = b.source[4 * place + k];
      EXPECT_EQ(s2, s);
      EXPECT_GE(seqs[s].MutualOverlap(anchor, f), labels.positive_overlap);
      EXPECT_TRUE(P[4 * place][4 * place + k]);
    }
  }
  for (int i = 0; i < 24; ++i) {
    EXPECT_TRUE(torch::equal(b.images[i], seqs[b.source[i].first].images[b.source[i].second]));
    for (int j = 0; j < 24; ++j) {
      const auto [si, fi] = b.source[i];
      const auto [sj, fj] = b.source[j];
      EXPECT_FALSE(P[i][j] && Q[i][j]);
      if (si != sj) {
        EXPECT_TRUE(Q[i][j]);
      } else {
        EXPECT_EQ(P[i][j], seqs[si].MutualOverlap(fi, fj) >= labels.positive_overlap);
        EXPECT_EQ(Q[i][j], seqs[si].AnyOverlap(fi, fj) < labels.negative_overlap);
      }
    }
  }
  // The same seed draws the same batch.
  std::mt19937_64 again(5);
  const PlaceBatch c = SamplePlaceBatch(seqs, 6, 4, labels, &again);
  EXPECT_EQ(c.source, b.source);
}

TEST(SamplePlaceBatch, NamesTheProblemWhenNoFrameHasEnoughCovisibleFrames) {
  std::vector<PlaceSequence> seqs = ToySequences(6);
  for (auto& s : seqs) s.overlap = Eigen::MatrixXf::Identity(6, 6);
  std::mt19937_64 rng(1);
  try {
    SamplePlaceBatch(seqs, 2, 4, PlaceLabelOptions(), &rng);
    FAIL() << "no place has 3 covisible frames";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mutual overlap"), std::string::npos) << e.what();
  }
}

TEST(LoopPreset, BuildsTheDescribedModelsAndRejectsUnknownNames) {
  for (const std::string& name : LoopPresetNames()) {
    const LoopModelSpec spec = LoopPreset(name);
    EXPECT_TRUE(spec.Check()) << name;
  }
  const LoopModelSpec spec = LoopPreset("loop-d64");
  nn::LoopDescriptorModel model = MakeLoopModel(spec, 0);
  model->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor d = model(torch::rand({2, 3, kH, kW}) * 2 - 1, spec.input_size).descriptor;
  EXPECT_EQ(d.size(1), spec.aggregator.num_clusters * spec.aggregator.cluster_dim + spec.aggregator.token_dim);
  EXPECT_NEAR(d.norm(2, 1).min().item<double>(), 1.0, 1e-5);
  // The initialisation: Linear weights N(0, 0.02^2) in the backbone, zero biases.
  const torch::Tensor w = model->backbone->model->named_parameters()["blocks.0.mlp.fc1.weight"];
  EXPECT_NEAR(w.std().item<double>(), 0.02, 0.002);
  EXPECT_EQ(model->backbone->model->named_parameters()["blocks.0.mlp.fc1.bias"].abs().max().item<double>(), 0.0);
  try {
    LoopPreset("loop-d100");
    FAIL() << "unknown preset accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("loop-d128"), std::string::npos) << e.what();
  }
}

TEST(EvaluatePlaceRecall, FindsExactRevisitsAndCalibratesTheThreshold) {
  // 16 random frames whose second half repeats the first: every query's true place is 8 frames back.
  std::vector<PlaceSequence> seqs = ToySequences(16);
  seqs.resize(1);
  PlaceSequence& s = seqs[0];
  s.images.slice(0, 8, 16).copy_(s.images.slice(0, 0, 8));
  s.overlap = Eigen::MatrixXf::Identity(16, 16);
  for (int i = 0; i < 8; ++i) s.overlap(i, i + 8) = s.overlap(i + 8, i) = 1.0f;
  PlaceRecallOptions o;
  o.temporal_gap = 8;
  const LoopModelSpec spec = LoopPreset("loop-d64");
  nn::LoopDescriptorModel model = MakeLoopModel(spec, 2);
  const PlaceRecallResult r = EvaluatePlaceRecall(model, spec.input_size, seqs, o);
  EXPECT_EQ(r.salad.queries, 8);
  EXPECT_DOUBLE_EQ(r.salad.recall1, 1.0);
  EXPECT_DOUBLE_EQ(r.mean_tokens.recall1, 1.0);
  EXPECT_DOUBLE_EQ(r.thumbnail.recall1, 1.0);
  // The 8 revisit pairs score 1 (identical images), the 28 other database pairs less: the cut falls
  // right below the revisits.
  EXPECT_LT(r.threshold, 1.0 - 1e-4);
  EXPECT_DOUBLE_EQ(r.threshold_precision, 1.0);
  EXPECT_DOUBLE_EQ(r.threshold_recall, 1.0);
}

TEST(LoopTraining, ATinyModelLearnsToTellToyPlacesApart) {
  // A fixed batch of the toy places: the multi-similarity loss must fall when the model trains on it.
  torch::set_num_threads(2);
  const std::vector<PlaceSequence> seqs = ToySequences(20);
  std::mt19937_64 rng(7);
  const PlaceBatch b = SamplePlaceBatch(seqs, 6, 4, PlaceLabelOptions(), &rng);
  const LoopModelSpec spec = LoopPreset("loop-d64");
  nn::LoopDescriptorModel model = MakeLoopModel(spec, 3);
  model->train();
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(1e-3).weight_decay(0.0));
  const torch::Tensor x = PlaceInput(b.images, spec.input_size, nullptr);
  double first = 0.0, last = 0.0;
  for (int step = 0; step < 25; ++step) {
    const torch::Tensor loss = MultiSimilarityLoss(model(x, spec.input_size).descriptor, b.positive, b.negative, {});
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
    opt.zero_grad();
    loss.backward();
    opt.step();
  }
  EXPECT_GT(first, 0.1);
  EXPECT_LT(last, 0.5 * first) << "first " << first << " last " << last;
}

TEST(PlaceInput, ResizesToTheModelInputInMinusOneToOne) {
  const torch::Tensor images = torch::full({2, 3, kH, kW}, 255, torch::kUInt8);
  const torch::Tensor plain = PlaceInput(images, 112, nullptr);
  EXPECT_EQ(plain.sizes(), torch::IntArrayRef({2, 3, 112, 112}));
  EXPECT_NEAR(plain.min().item<double>(), 1.0, 1e-6);
  std::mt19937_64 rng(0);
  const torch::Tensor aug = PlaceInput(torch::randint(0, 256, {2, 3, kH, kW}, torch::kUInt8), 112, &rng);
  EXPECT_EQ(aug.sizes(), torch::IntArrayRef({2, 3, 112, 112}));
  EXPECT_GE(aug.min().item<double>(), -1.0);
  EXPECT_LE(aug.max().item<double>(), 1.0);
}

}  // namespace
}  // namespace train
}  // namespace scal3r
