#include "scal3r/train/loop_training.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>

#include <Eigen/Dense>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/model_metadata.h"
#include "scal3r/io/safetensors.h"
#include "scal3r/nn/state_dict.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/adamw_util.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace train {
namespace {

#define SCAL3R_CHECK_OPTION_OP_EQ(name, bound) SCAL3R_CHECK_OPTION_OP(name, ==, bound)

std::string FormatDouble(double value, int digits = 6) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*g", digits, value);
  return buffer;
}

// Sample points of a frame in its camera: (u, v) at the centres of a grid_width x grid_height
// grid, valid depth only.
std::vector<Eigen::Vector3f> SamplePoints(const std::vector<float>& depth, const Eigen::Matrix3f& K, int width,
                                          int height, const PlaceOverlapOptions& o) {
  std::vector<Eigen::Vector3f> points;
  const Eigen::Matrix3f K_inv = K.inverse();
  for (int gy = 0; gy < o.grid_height; ++gy) {
    for (int gx = 0; gx < o.grid_width; ++gx) {
      const int x = static_cast<int>((gx + 0.5) * width / o.grid_width);
      const int y = static_cast<int>((gy + 0.5) * height / o.grid_height);
      const float d = depth[static_cast<size_t>(y) * width + x];
      if (!(d > 0.0f) || !std::isfinite(d)) continue;
      points.push_back(d * (K_inv * Eigen::Vector3f(x + 0.5f, y + 0.5f, 1.0f)));
    }
  }
  return points;
}

// A frame's samples in world coordinates; none when fewer than min_valid_fraction of the grid have
// valid depth (such a frame gets no overlap).
std::vector<Eigen::Vector3f> WorldSamples(const std::vector<float>& depth, const Eigen::Matrix3f& K,
                                          const Eigen::Matrix4f& world_from_cam, int width, int height,
                                          const PlaceOverlapOptions& o) {
  std::vector<Eigen::Vector3f> points = SamplePoints(depth, K, width, height, o);
  if (static_cast<double>(points.size()) < o.min_valid_fraction * o.grid_width * o.grid_height) return {};
  for (Eigen::Vector3f& p : points) p = world_from_cam.topLeftCorner<3, 3>() * p + world_from_cam.topRightCorner<3, 1>();
  return points;
}

// The fraction of `world_points` that camera b sees.
float SeenFraction(const std::vector<Eigen::Vector3f>& world_points, const std::vector<float>& depth_b,
                   const Eigen::Matrix3f& K_b, const Eigen::Matrix4f& world_from_b, int width, int height,
                   double tolerance) {
  if (world_points.empty()) return 0.0f;
  const Eigen::Matrix4f b_from_world = world_from_b.inverse();
  const Eigen::Matrix3f R = b_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3f t = b_from_world.topRightCorner<3, 1>();
  int seen = 0;
  for (const Eigen::Vector3f& X : world_points) {
    const Eigen::Vector3f p = R * X + t;
    if (p.z() <= 1e-3f) continue;
    const Eigen::Vector3f uv = K_b * (p / p.z());
    const int x = static_cast<int>(std::floor(uv.x())), y = static_cast<int>(std::floor(uv.y()));
    if (x < 0 || y < 0 || x >= width || y >= height) continue;
    const float d = depth_b[static_cast<size_t>(y) * width + x];
    if (d > 0.0f && std::abs(d - p.z()) <= tolerance * p.z()) ++seen;
  }
  return static_cast<float>(seen) / static_cast<float>(world_points.size());
}

}  // namespace

bool PlaceOverlapOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(frame_stride, 1);
  SCAL3R_CHECK_OPTION_GE(grid_width, 2);
  SCAL3R_CHECK_OPTION_GE(grid_height, 2);
  SCAL3R_CHECK_OPTION_GT(depth_tolerance, 0.0);
  SCAL3R_CHECK_OPTION_GE(min_valid_fraction, 0.0);
  SCAL3R_CHECK_OPTION_LE(min_valid_fraction, 1.0);
  return true;
}

bool PlaceLabelOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(positive_overlap, 0.0);
  SCAL3R_CHECK_OPTION_LE(positive_overlap, 1.0);
  SCAL3R_CHECK_OPTION_GE(negative_overlap, 0.0);
  SCAL3R_CHECK_OPTION_LT(negative_overlap, positive_overlap);
  return true;
}

bool LoopModelSpec::Check() const {
  SCAL3R_CHECK_OPTION_GT(backbone.embed_dim, 0);
  SCAL3R_CHECK_OPTION_OP_EQ(backbone.num_heads * 64, backbone.embed_dim);  // what the loader assumes
  SCAL3R_CHECK_OPTION_OP_EQ(aggregator.num_channels, backbone.embed_dim);
  SCAL3R_CHECK_OPTION_OP_EQ(input_size % backbone.patch_size, 0);
  SCAL3R_CHECK_OPTION_OP_EQ(input_size / backbone.patch_size, backbone.pos_grid);
  SCAL3R_CHECK_OPTION_GT((input_size / backbone.patch_size) * (input_size / backbone.patch_size),
                         aggregator.num_clusters);
  return true;
}

bool MultiSimilarityOptions::Check() const {
  SCAL3R_CHECK_OPTION_GT(alpha, 0.0);
  SCAL3R_CHECK_OPTION_GT(beta, 0.0);
  SCAL3R_CHECK_OPTION_GE(epsilon, 0.0);
  return true;
}

bool PlaceRecallOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(temporal_gap, 1);
  SCAL3R_CHECK_OPTION_GT(true_overlap, 0.0);
  SCAL3R_CHECK_OPTION_GT(query_overlap, 0.0);
  SCAL3R_CHECK_OPTION_GT(precision, 0.0);
  SCAL3R_CHECK_OPTION_LE(precision, 1.0);
  return true;
}

bool LoopTrainingRunOptions::Check() const {
  SCAL3R_CHECK_OPTION_OP(data.empty() && !eval_only, ==, false);
  SCAL3R_CHECK_OPTION_OP(out.empty(), ==, false);
  SCAL3R_CHECK_OPTION_OP(eval_only && (val_data.empty() || init.empty()), ==, false);
  SCAL3R_CHECK_OPTION_GE(places, 2);
  SCAL3R_CHECK_OPTION_GE(images_per_place, 2);
  SCAL3R_CHECK_OPTION_GE(steps, 1);
  SCAL3R_CHECK_OPTION_GT(lr, 0.0);
  SCAL3R_CHECK_OPTION_GE(min_lr, 0.0);
  SCAL3R_CHECK_OPTION_GE(weight_decay, 0.0);
  SCAL3R_CHECK_OPTION_GE(warmup_steps, 0);
  SCAL3R_CHECK_OPTION_GE(eval_every, 0);
  SCAL3R_CHECK_OPTION_GE(save_every, 1);
  SCAL3R_CHECK_OPTION_GE(max_seconds, 0.0);
  return overlap.Check() && labels.Check() && loss.Check() && recall.Check();
}

float FrameOverlap(const std::vector<float>& depth_a, const Eigen::Matrix3f& K_a, const Eigen::Matrix4f& world_from_a,
                   const std::vector<float>& depth_b, const Eigen::Matrix3f& K_b, const Eigen::Matrix4f& world_from_b,
                   int width, int height, const PlaceOverlapOptions& o) {
  return SeenFraction(WorldSamples(depth_a, K_a, world_from_a, width, height, o), depth_b, K_b, world_from_b, width,
                      height, o.depth_tolerance);
}

PlaceSequence LoadPlaceSequence(const TartanAirSequence& sequence, const PlaceOverlapOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid PlaceOverlapOptions";
  PlaceSequence out;
  out.dir = sequence.dir();
  std::vector<std::vector<float>> depths;
  std::vector<Eigen::Matrix3f> Ks;
  std::vector<Eigen::Matrix4f> poses;
  std::vector<torch::Tensor> images;
  int width = 0, height = 0;
  for (int64_t i = 0; i < sequence.size(); i += o.frame_stride) {
    TartanAirFrame f = sequence.Load(i);
    if (images.empty()) {
      width = f.image.width;
      height = f.image.height;
    }
    SCAL3R_THROW_CHECK(f.image.width == width && f.image.height == height)
        << sequence.dir().string() << ": frame " << i << " is " << f.image.width << "x" << f.image.height
        << ", the first frame " << width << "x" << height;
    MaskTartanAirDepth(&f.depth);
    images.push_back(torch::from_blob(f.image.pixels.data(), {height, width, 3}, torch::kUInt8)
                         .permute({2, 0, 1}).clone());
    depths.push_back(std::move(f.depth));
    Ks.push_back(f.intrinsics);
    poses.push_back(f.world_from_cam);
    out.frames.push_back(i);
  }
  SCAL3R_THROW_CHECK(!images.empty()) << sequence.dir().string() << ": no frames";
  out.images = torch::stack(images);
  const int F = static_cast<int>(images.size());
  std::vector<std::vector<Eigen::Vector3f>> world(F);
  for (int a = 0; a < F; ++a) world[a] = WorldSamples(depths[a], Ks[a], poses[a], width, height, o);
  out.overlap = Eigen::MatrixXf::Zero(F, F);
  for (int a = 0; a < F; ++a) {
    if (world[a].empty()) continue;
    for (int b = 0; b < F; ++b) {
      out.overlap(a, b) = a == b ? 1.0f : SeenFraction(world[a], depths[b], Ks[b], poses[b], width, height, o.depth_tolerance);
    }
  }
  return out;
}

std::vector<PlaceSequence> LoadPlaceSequences(const std::vector<std::filesystem::path>& roots,
                                              const PlaceOverlapOptions& o,
                                              const std::function<void(int64_t, int64_t)>& progress) {
  std::vector<TartanAirSequence> all;
  for (const auto& root : roots) {
    std::vector<TartanAirSequence> found = FindTartanAirSequences(root);
    SCAL3R_THROW_CHECK(!found.empty()) << root.string() << ": no TartanAir sequence";
    for (auto& s : found) all.push_back(std::move(s));
  }
  std::vector<PlaceSequence> out;
  for (size_t i = 0; i < all.size(); ++i) {
    out.push_back(LoadPlaceSequence(all[i], o));
    if (progress) progress(static_cast<int64_t>(i + 1), static_cast<int64_t>(all.size()));
  }
  return out;
}

std::vector<std::string> LoopPresetNames() { return {"loop-d64", "loop-d128", "loop-d192"}; }

LoopModelSpec LoopPreset(const std::string& name) {
  LoopModelSpec s;
  s.input_size = 112;
  s.backbone.patch_size = 14;
  s.backbone.pos_grid = 8;
  int64_t width = 0, depth = 0;
  if (name == "loop-d64") {
    width = 64, depth = 4;
  } else if (name == "loop-d128") {
    width = 128, depth = 4;
  } else if (name == "loop-d192") {
    width = 192, depth = 6;
  } else {
    SCAL3R_THROW() << "unknown loop-model preset '" << name << "' (presets: " << JoinStrings(LoopPresetNames(), ", ") << ")";
  }
  s.backbone.embed_dim = width;
  s.backbone.depth = depth;
  s.backbone.num_heads = width / 64;
  s.backbone.mlp_hidden = 4 * width;
  s.aggregator.num_channels = width;
  s.aggregator.num_clusters = 16;
  s.aggregator.cluster_dim = 32;
  s.aggregator.token_dim = 64;
  s.aggregator.hidden = 256;
  return s;
}

nn::LoopDescriptorModel MakeLoopModel(const LoopModelSpec& spec, uint64_t seed) {
  SCAL3R_THROW_CHECK(spec.Check()) << "invalid LoopModelSpec";
  torch::manual_seed(seed);
  nn::LoopDescriptorModel model(spec.backbone, spec.aggregator);
  torch::NoGradGuard no_grad;
  for (auto& item : model->named_parameters()) {
    const std::string& name = item.key();
    torch::Tensor& p = item.value();
    if (!StartsWith(name, "backbone.")) continue;  // SALAD keeps PyTorch's defaults
    const bool linear_weight = p.dim() == 2 && EndsWith(name, ".weight") && name.find("norm") == std::string::npos;
    if (linear_weight || name.find("pos_embed") != std::string::npos) {
      p.normal_(0.0, 0.02);
    } else if (name.find("cls_token") != std::string::npos) {
      p.normal_(0.0, 1e-6);
    } else if (name.find(".bias") != std::string::npos && name.find("norm") == std::string::npos &&
               name.find("patch_embed") == std::string::npos) {
      p.zero_();
    }
  }
  model->aggregator->dust_bin.fill_(1.0);
  return model;
}

torch::Tensor MultiSimilarityLoss(const torch::Tensor& descriptors, const torch::Tensor& positive,
                                  const torch::Tensor& negative, const MultiSimilarityOptions& o,
                                  MultiSimilarityStats* stats) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid MultiSimilarityOptions";
  const int64_t N = descriptors.size(0);
  SCAL3R_THROW_CHECK(positive.sizes() == torch::IntArrayRef({N, N}) && negative.sizes() == torch::IntArrayRef({N, N}))
      << "MultiSimilarityLoss: masks must be [" << N << ", " << N << "]";
  const torch::Tensor off_diagonal = torch::eye(N, positive.options().dtype(torch::kBool)).logical_not();
  const torch::Tensor pos = positive.to(torch::kBool).logical_and(off_diagonal);
  const torch::Tensor neg = negative.to(torch::kBool).logical_and(off_diagonal).logical_and(pos.logical_not());
  const torch::Tensor S = torch::matmul(descriptors, descriptors.t());  // [N, N]
  const double inf = std::numeric_limits<double>::infinity();
  torch::Tensor keep_pos, keep_neg;
  {
    torch::NoGradGuard no_grad;
    const torch::Tensor Sd = S.detach();
    const torch::Tensor min_pos = torch::where(pos, Sd, torch::full_like(Sd, inf)).amin(1, true);
    const torch::Tensor max_neg = torch::where(neg, Sd, torch::full_like(Sd, -inf)).amax(1, true);
    keep_pos = pos.logical_and(Sd - o.epsilon < max_neg);
    keep_neg = neg.logical_and(Sd + o.epsilon > min_pos);
  }
  if (stats != nullptr) {
    stats->positive_pairs = pos.sum().item<int64_t>();
    stats->negative_pairs = neg.sum().item<int64_t>();
    stats->mined_positive = keep_pos.sum().item<int64_t>();
    stats->mined_negative = keep_neg.sum().item<int64_t>();
  }
  const torch::Tensor minus_inf = torch::full_like(S, -inf);
  const torch::Tensor zero = torch::zeros({N, 1}, S.options());
  // log(1 + sum exp(x)) over the kept entries: logsumexp with a zero column.
  const torch::Tensor pos_term =
      torch::logsumexp(torch::cat({zero, torch::where(keep_pos, -o.alpha * (S - o.base), minus_inf)}, 1), 1) / o.alpha;
  const torch::Tensor neg_term =
      torch::logsumexp(torch::cat({zero, torch::where(keep_neg, o.beta * (S - o.base), minus_inf)}, 1), 1) / o.beta;
  return (pos_term + neg_term).mean();
}

PlaceBatch SamplePlaceBatch(const std::vector<PlaceSequence>& sequences, int places, int images_per_place,
                            const PlaceLabelOptions& labels, std::mt19937_64* rng) {
  SCAL3R_THROW_CHECK(labels.Check()) << "invalid PlaceLabelOptions";
  SCAL3R_THROW_CHECK(!sequences.empty()) << "SamplePlaceBatch: no sequences";
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const auto positives_of = [&](const PlaceSequence& s, int a) {
    std::vector<int> p;
    for (int b = 0; b < static_cast<int>(s.frames.size()); ++b) {
      if (b != a && s.MutualOverlap(a, b) >= labels.positive_overlap) p.push_back(b);
    }
    return p;
  };
  PlaceBatch batch;
  int made = 0, tries = 0;
  while (made < places) {
    SCAL3R_THROW_CHECK(++tries < 100 * places + 1000)
        << "SamplePlaceBatch: no frame with " << images_per_place - 1 << " frames of mutual overlap >= "
        << labels.positive_overlap << " in the data (too few frames per sequence?)";
    const int si = static_cast<int>((*rng)() % sequences.size());
    const PlaceSequence& s = sequences[si];
    const int F = static_cast<int>(s.frames.size());
    // Two places per sequence (the second far from the first) when possible: negatives of the same world.
    int first = -1;
    for (int k = 0; k < 2 && made < places; ++k) {
      int anchor = -1;
      std::vector<int> pos;
      for (int attempt = 0; attempt < 20 && anchor < 0; ++attempt) {
        const int a = static_cast<int>((*rng)() % F);
        if (first >= 0 && s.AnyOverlap(first, a) >= labels.negative_overlap) continue;
        pos = positives_of(s, a);
        if (static_cast<int>(pos.size()) >= images_per_place - 1) anchor = a;
      }
      if (anchor < 0) break;
      if (first < 0) first = anchor;
      // Half of the time the positives come from the temporally farthest half (revisits).
      if (unit(*rng) < 0.5 && static_cast<int>(pos.size()) >= 2 * (images_per_place - 1)) {
        std::sort(pos.begin(), pos.end(), [&](int x, int y) { return std::abs(x - anchor) > std::abs(y - anchor); });
        pos.resize(pos.size() / 2);
      }
      std::shuffle(pos.begin(), pos.end(), *rng);
      batch.source.emplace_back(si, anchor);
      for (int j = 0; j < images_per_place - 1; ++j) batch.source.emplace_back(si, pos[j]);
      ++made;
    }
  }
  const int64_t N = static_cast<int64_t>(batch.source.size());
  std::vector<torch::Tensor> images;
  batch.positive = torch::zeros({N, N}, torch::kBool);
  batch.negative = torch::zeros({N, N}, torch::kBool);
  auto P = batch.positive.accessor<bool, 2>();
  auto Q = batch.negative.accessor<bool, 2>();
  for (int64_t i = 0; i < N; ++i) {
    const auto [si, fi] = batch.source[i];
    images.push_back(sequences[si].images[fi]);
    for (int64_t j = 0; j < N; ++j) {
      const auto [sj, fj] = batch.source[j];
      if (si != sj) {
        Q[i][j] = true;
      } else if (sequences[si].MutualOverlap(fi, fj) >= labels.positive_overlap) {
        P[i][j] = true;
      } else if (sequences[si].AnyOverlap(fi, fj) < labels.negative_overlap) {
        Q[i][j] = true;
      }
    }
  }
  batch.images = torch::stack(images);
  return batch;
}

torch::Tensor PlaceInput(const torch::Tensor& images, int64_t size, std::mt19937_64* rng) {
  const int64_t N = images.size(0), H = images.size(2), W = images.size(3);
  const torch::Tensor x = images.to(torch::kFloat32) / 255.0;
  const auto resize = [&](const torch::Tensor& t) {
    return torch::nn::functional::interpolate(
        t, torch::nn::functional::InterpolateFuncOptions()
               .size(std::vector<int64_t>{size, size})
               .mode(torch::kBilinear)
               .align_corners(false));
  };
  if (rng == nullptr) return resize(x) * 2.0 - 1.0;
  std::uniform_real_distribution<double> side(0.8, 1.0), bright(-0.15, 0.15), contrast(0.8, 1.2);
  std::vector<torch::Tensor> out;
  for (int64_t i = 0; i < N; ++i) {
    const int64_t h = std::max<int64_t>(1, std::llround(side(*rng) * H));
    const int64_t w = std::max<int64_t>(1, std::llround(side(*rng) * W));
    const int64_t top = static_cast<int64_t>((*rng)() % (H - h + 1));
    const int64_t left = static_cast<int64_t>((*rng)() % (W - w + 1));
    torch::Tensor c = resize(x[i].slice(1, top, top + h).slice(2, left, left + w).unsqueeze(0));
    const double m = c.mean().item<double>();
    c = ((c - m) * contrast(*rng) + m + bright(*rng)).clamp(0.0, 1.0);
    out.push_back(c);
  }
  return torch::cat(out, 0) * 2.0 - 1.0;
}

namespace {

struct SequenceDescriptors {
  torch::Tensor salad, mean_tokens, thumbnail;  // [F, E*] unit rows
};

SequenceDescriptors Describe(nn::LoopDescriptorModel& model, int64_t size, const PlaceSequence& s) {
  c10::InferenceMode guard;
  SequenceDescriptors d;
  std::vector<torch::Tensor> salad, mean;
  const int64_t F = s.images.size(0);
  for (int64_t b = 0; b < F; b += 64) {
    const torch::Tensor x = PlaceInput(s.images.slice(0, b, std::min(F, b + 64)), size, nullptr);
    const nn::LoopDescriptorOutput out = model(x, size);
    salad.push_back(out.descriptor.to(torch::kFloat32));
    const torch::Tensor patches = out.backbone.tokens_norm.slice(1, 1).to(torch::kFloat32);
    const torch::Tensor m = patches.mean(1);
    mean.push_back(m / m.norm(2, 1, true).clamp_min(1e-12));
  }
  d.salad = torch::cat(salad, 0);
  d.mean_tokens = torch::cat(mean, 0);
  torch::Tensor grey = (s.images.to(torch::kFloat32) / 255.0).mean(1, true);
  grey = torch::adaptive_avg_pool2d(grey, {12, 16}).flatten(1);
  grey = grey - grey.mean(1, true);
  d.thumbnail = grey / grey.norm(2, 1, true).clamp_min(1e-12);
  return d;
}

struct RecallCounter {
  int64_t queries = 0, hit1 = 0, hit5 = 0;
  PlaceRecall Result() const {
    PlaceRecall r;
    r.queries = queries;
    r.recall1 = queries > 0 ? static_cast<double>(hit1) / queries : 0.0;
    r.recall5 = queries > 0 ? static_cast<double>(hit5) / queries : 0.0;
    return r;
  }
};

// Cosine similarities of unit descriptor rows [F, E] -> [F, F].
torch::Tensor Similarities(const torch::Tensor& D) { return torch::matmul(D, D.t()).contiguous(); }

// Adds sequence `s`'s queries to `counter` for the similarity matrix S of its frames.
void CountRecall(const PlaceSequence& s, const torch::Tensor& S, const PlaceRecallOptions& o, RecallCounter* counter) {
  const auto A = S.accessor<float, 2>();
  const int F = static_cast<int>(s.frames.size());
  for (int q = 0; q < F; ++q) {
    std::vector<int> db;
    bool has_revisit = false;
    for (int c = 0; c < F; ++c) {
      if (s.frames[q] - s.frames[c] < o.temporal_gap) continue;
      db.push_back(c);
      has_revisit = has_revisit || s.MutualOverlap(q, c) >= o.query_overlap;
    }
    if (!has_revisit) continue;
    std::sort(db.begin(), db.end(), [&](int x, int y) { return A[q][x] > A[q][y]; });
    ++counter->queries;
    for (size_t k = 0; k < std::min<size_t>(5, db.size()); ++k) {
      if (s.AnyOverlap(q, db[k]) >= o.true_overlap) {
        if (k == 0) ++counter->hit1;
        ++counter->hit5;
        break;
      }
    }
  }
}

}  // namespace

PlaceRecallResult EvaluatePlaceRecall(nn::LoopDescriptorModel& model, int64_t input_size,
                                      const std::vector<PlaceSequence>& sequences, const PlaceRecallOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid PlaceRecallOptions";
  const bool was_training = model->is_training();
  model->eval();
  RecallCounter salad, mean, thumb;
  std::vector<std::pair<float, bool>> pairs;  // (similarity, true place) of every database pair
  for (const PlaceSequence& s : sequences) {
    const SequenceDescriptors d = Describe(model, input_size, s);
    const torch::Tensor S = Similarities(d.salad);
    CountRecall(s, S, o, &salad);
    CountRecall(s, Similarities(d.mean_tokens), o, &mean);
    CountRecall(s, Similarities(d.thumbnail), o, &thumb);
    const auto A = S.accessor<float, 2>();
    const int F = static_cast<int>(s.frames.size());
    for (int q = 0; q < F; ++q) {
      for (int c = 0; c < F; ++c) {
        if (s.frames[q] - s.frames[c] >= o.temporal_gap) pairs.emplace_back(A[q][c], s.AnyOverlap(q, c) >= o.true_overlap);
      }
    }
  }
  if (was_training) model->train();
  PlaceRecallResult r;
  r.salad = salad.Result();
  r.mean_tokens = mean.Result();
  r.thumbnail = thumb.Result();
  std::sort(pairs.begin(), pairs.end(), [](const auto& x, const auto& y) { return x.first > y.first; });
  const int64_t total_true = std::count_if(pairs.begin(), pairs.end(), [](const auto& p) { return p.second; });
  int64_t tp = 0;
  for (size_t k = 0; k < pairs.size(); ++k) {
    tp += pairs[k].second ? 1 : 0;
    const double precision = static_cast<double>(tp) / static_cast<double>(k + 1);
    // The cut below pair k: pairs scoring above the next pair's similarity.
    if (k + 1 >= 5 && precision >= o.precision && (k + 1 == pairs.size() || pairs[k + 1].first < pairs[k].first)) {
      r.threshold = k + 1 < pairs.size() ? pairs[k + 1].first : 0.0;
      r.threshold_precision = precision;
      r.threshold_recall = total_true > 0 ? static_cast<double>(tp) / total_true : 0.0;
    }
  }
  return r;
}

nlohmann::json PlaceRecallJson(const PlaceRecallResult& r) {
  const auto one = [](const PlaceRecall& p) {
    return nlohmann::json{{"queries", p.queries}, {"recall1", p.recall1}, {"recall5", p.recall5}};
  };
  return {{"salad", one(r.salad)}, {"mean_tokens", one(r.mean_tokens)}, {"thumbnail", one(r.thumbnail)},
          {"threshold", r.threshold}, {"threshold_precision", r.threshold_precision},
          {"threshold_recall", r.threshold_recall}};
}

namespace {

double LoopLearningRate(const LoopTrainingRunOptions& o, int64_t step) {
  if (step < o.warmup_steps) return o.lr * static_cast<double>(step + 1) / static_cast<double>(o.warmup_steps);
  const double t = static_cast<double>(step - o.warmup_steps) / std::max<double>(1.0, o.steps - o.warmup_steps);
  return o.min_lr + (o.lr - o.min_lr) * 0.5 * (1.0 + std::cos(M_PI * std::min(1.0, t)));
}

void SaveLoopModel(nn::LoopDescriptorModel& model, const std::filesystem::path& path, const std::string& preset,
                   int64_t input_size, double threshold) {
  std::vector<SafetensorsEntry> entries;
  for (const auto& item : model->named_parameters()) entries.push_back({item.key(), nn::ViewOfTensor(item.value())});
  WriteSafetensors(path, entries,
                   {{"scal3r_loop_model", preset}, {"scal3r_loop_input", std::to_string(input_size)},
                    {"scal3r_loop_threshold", FormatDouble(threshold)}});
}

}  // namespace

LoopTrainingSummary RunLoopTraining(const LoopTrainingRunOptions& o,
                                    const std::function<void(const LoopStepReport&)>& progress,
                                    const std::function<void(const std::string&)>& message) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid LoopTrainingRunOptions";
  const auto say = [&](const std::string& m) { if (message) message(m); };
  std::filesystem::create_directories(o.out);
  const std::filesystem::path ckpt_path = o.out / "checkpoint.safetensors";
  SCAL3R_THROW_CHECK(!o.resume || std::filesystem::is_regular_file(ckpt_path))
      << ckpt_path.string() << ": no checkpoint to resume";
  SCAL3R_THROW_CHECK(o.init.empty() || std::filesystem::is_regular_file(o.init)) << o.init.string() << ": not found";

  // The model: from the checkpoint's preset (resume), --init, or the preset from scratch.
  std::string preset = o.model;
  int64_t input_size = 0;
  std::unique_ptr<Checkpoint> resume_ckpt;
  nlohmann::json resume_meta;
  if (o.resume) {
    resume_ckpt = std::make_unique<Checkpoint>(LoadCheckpoint(ckpt_path));
    for (const auto& [k, v] : resume_ckpt->metadata) {
      if (k == "scal3r_loop_train") resume_meta = nlohmann::json::parse(v);
    }
    SCAL3R_THROW_CHECK(resume_meta.is_object()) << ckpt_path.string() << ": not a loop-training checkpoint";
    preset = resume_meta.value("model", preset);
  }
  nn::LoopDescriptorModel model(nullptr);
  if (!o.init.empty() && !o.resume) {
    model = nn::LoadLoopDescriptorModel(o.init);
    const ModelMetadata m = ReadModelMetadata(o.init);
    input_size = m.loop_input;
    if (!m.loop_model.empty()) preset = m.loop_model;
    SCAL3R_THROW_CHECK(input_size > 0) << o.init.string() << ": no scal3r_loop_input metadata (not a model of this trainer)";
  } else {
    const LoopModelSpec spec = LoopPreset(preset);
    input_size = spec.input_size;
    model = MakeLoopModel(spec, o.seed);
  }
  for (auto& p : model->parameters()) p.set_requires_grad(true);
  model->train();

  say("loading validation places");
  const std::vector<PlaceSequence> val = o.val_data.empty() ? std::vector<PlaceSequence>{} : LoadPlaceSequences(o.val_data, o.overlap);
  LoopTrainingSummary summary;
  if (o.eval_only) {
    summary.initial = summary.final = EvaluatePlaceRecall(model, input_size, val, o.recall);
    WriteFileAtomically(o.out / "eval.json", PlaceRecallJson(summary.final).dump(2) + "\n");
    return summary;
  }
  say("loading training places");
  const std::vector<PlaceSequence> data = LoadPlaceSequences(o.data, o.overlap, [&](int64_t d, int64_t t) {
    if (d == t || d % 20 == 0) say("  " + std::to_string(d) + "/" + std::to_string(t) + " sequences");
  });

  // AdamW, two groups as the backbone trainer (decay: matrices; none: biases, norms, tokens).
  std::vector<torch::Tensor> decay, no_decay;
  NamedTensors named;
  for (const auto& item : model->named_parameters()) {
    const std::string& name = item.key();
    const torch::Tensor& p = item.value();
    named.emplace_back(name, p);
    (p.dim() > 1 && !EndsWith(name, ".bias") && name.find("pos_embed") == std::string::npos && name.find("token") == std::string::npos
         ? decay : no_decay).push_back(p);
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(decay, std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay)));
  groups.emplace_back(no_decay, std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(o.lr).weight_decay(0.0)));
  torch::optim::AdamW optimizer(std::move(groups));

  int64_t step = 0;
  if (o.resume) {
    RestoreAdamWCheckpoint(*resume_ckpt, ckpt_path, named, resume_meta.value("adam_steps", int64_t{0}), &optimizer);
    step = resume_meta.value("step", int64_t{0});
    say("resumed at step " + std::to_string(step));
  }
  const auto save_checkpoint = [&]() {
    int64_t adam_steps = 0;
    const std::vector<SafetensorsEntry> entries = AdamWCheckpointEntries(named, optimizer, &adam_steps);
    const nlohmann::json meta = {{"step", step}, {"adam_steps", adam_steps}, {"model", preset}};
    WriteSafetensors(ckpt_path, entries, {{"scal3r_loop_train", meta.dump()}});
  };

  std::ofstream log(o.out / "log.jsonl", o.resume ? std::ios::app : std::ios::trunc);
  SCAL3R_THROW_CHECK(log.good()) << (o.out / "log.jsonl").string() << ": cannot write";
  const auto evaluate = [&](const std::string& when) {
    PlaceRecallResult r;
    if (val.empty()) return r;
    r = EvaluatePlaceRecall(model, input_size, val, o.recall);
    log << nlohmann::json{{"step", step}, {"eval", PlaceRecallJson(r)}}.dump() << "\n" << std::flush;
    say(when + " recall@1 " + FormatDouble(r.salad.recall1, 3) + " @5 " + FormatDouble(r.salad.recall5, 3) +
        " (mean tokens " + FormatDouble(r.mean_tokens.recall1, 3) + ", thumbnail " + FormatDouble(r.thumbnail.recall1, 3) +
        ", " + std::to_string(r.salad.queries) + " queries), threshold " + FormatDouble(r.threshold, 3));
    return r;
  };
  summary.initial = evaluate("before:");
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  int64_t images_done = 0;
  while (step < o.steps) {
    if (o.max_seconds > 0.0 && elapsed() >= o.max_seconds) {
      say("time limit reached at step " + std::to_string(step));
      break;
    }
    std::mt19937_64 rng(o.seed * 1000003ULL + static_cast<uint64_t>(step) * 7919ULL + 17ULL);
    const PlaceBatch batch = SamplePlaceBatch(data, o.places, o.images_per_place, o.labels, &rng);
    const torch::Tensor x = PlaceInput(batch.images, input_size, &rng);
    const double lr = LoopLearningRate(o, step);
    for (auto& g : optimizer.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    MultiSimilarityStats pairs;
    const torch::Tensor loss = MultiSimilarityLoss(model(x, input_size).descriptor, batch.positive, batch.negative, o.loss, &pairs);
    SCAL3R_THROW_CHECK(std::isfinite(loss.item<double>())) << "non-finite loop-training loss at step " << step;
    optimizer.zero_grad();
    loss.backward();
    const double grad_norm = ClipGradientNorm(named, o.clip_grad, step).norm;
    optimizer.step();
    ++step;
    ++summary.steps_this_run;
    images_done += batch.images.size(0);
    LoopStepReport report;
    report.step = step;
    report.steps = o.steps;
    report.loss = loss.item<double>();
    report.lr = lr;
    report.grad_norm = grad_norm;
    report.images_per_s = images_done / std::max(1e-9, elapsed());
    report.pairs = pairs;
    log << nlohmann::json{{"step", step}, {"loss", report.loss}, {"lr", lr}, {"grad_norm", grad_norm},
                          {"images_per_s", report.images_per_s},
                          {"mined_positive", pairs.mined_positive}, {"mined_negative", pairs.mined_negative},
                          {"positive_pairs", pairs.positive_pairs}, {"negative_pairs", pairs.negative_pairs}}.dump()
        << "\n" << std::flush;
    if (progress) progress(report);
    if (step % o.save_every == 0) save_checkpoint();
    if (o.eval_every > 0 && step % o.eval_every == 0 && step < o.steps) evaluate("step " + std::to_string(step) + ":");
  }
  summary.seconds = elapsed();
  summary.images_per_s = images_done / std::max(1e-9, summary.seconds);
  summary.steps = step;
  save_checkpoint();
  summary.final = evaluate("after:");
  const double threshold = val.empty() ? 0.85 : summary.final.threshold;
  SaveLoopModel(model, o.out / "model.safetensors", preset, input_size, threshold);
  nlohmann::json report = {
      {"model", preset}, {"input_size", input_size}, {"parameters", nn::CountParameters(*model)},
      {"steps", step}, {"steps_this_run", summary.steps_this_run}, {"seconds", summary.seconds},
      {"images_per_s", summary.images_per_s}, {"seed", o.seed},
      {"options", {{"places", o.places}, {"images_per_place", o.images_per_place}, {"lr", o.lr}, {"min_lr", o.min_lr},
                   {"weight_decay", o.weight_decay}, {"warmup_steps", o.warmup_steps}, {"clip_grad", o.clip_grad},
                   {"alpha", o.loss.alpha}, {"beta", o.loss.beta}, {"base", o.loss.base}, {"epsilon", o.loss.epsilon},
                   {"positive_overlap", o.labels.positive_overlap}, {"negative_overlap", o.labels.negative_overlap},
                   {"frame_stride", o.overlap.frame_stride}, {"temporal_gap", o.recall.temporal_gap},
                   {"data", nlohmann::json::array()}, {"val_data", nlohmann::json::array()}}},
      {"threshold", threshold}};
  for (const auto& d : o.data) report["options"]["data"].push_back(d.string());
  for (const auto& d : o.val_data) report["options"]["val_data"].push_back(d.string());
  if (!val.empty()) {
    report["initial_eval"] = PlaceRecallJson(summary.initial);
    report["final_eval"] = PlaceRecallJson(summary.final);
    WriteFileAtomically(o.out / "eval.json", PlaceRecallJson(summary.final).dump(2) + "\n");
  }
  WriteFileAtomically(o.out / "train.json", report.dump(2) + "\n");
  return summary;
}

}  // namespace train
}  // namespace scal3r
