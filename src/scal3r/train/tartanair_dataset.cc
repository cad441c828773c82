#include "scal3r/train/tartanair_dataset.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace train {
namespace {

int64_t UniformInt(std::mt19937_64& rng, int64_t lo, int64_t hi) {  // inclusive
  return std::uniform_int_distribution<int64_t>(lo, hi)(rng);
}
double Uniform01(std::mt19937_64& rng) { return std::uniform_real_distribution<double>(0.0, 1.0)(rng); }

std::vector<int64_t> BlockShuffle(std::vector<int64_t> x, int block, std::mt19937_64& rng) {
  if (block <= 0) {
    std::shuffle(x.begin(), x.end(), rng);
    return x;
  }
  for (size_t i = 0; i < x.size(); i += static_cast<size_t>(block)) {
    std::shuffle(x.begin() + static_cast<long>(i), x.begin() + static_cast<long>(std::min(x.size(), i + static_cast<size_t>(block))), rng);
  }
  return x;
}

uint64_t Mix(uint64_t a, uint64_t b) {  // splitmix64 of a combined key
  uint64_t z = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E019ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

float Gray(float r, float g, float b) { return 0.299f * r + 0.587f * g + 0.114f * b; }

}  // namespace

bool ViewSamplerOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(num_views, 2);
  SCAL3R_CHECK_OPTION_GE(min_interval, 1);
  SCAL3R_CHECK_OPTION_GE(max_interval, min_interval);
  SCAL3R_CHECK_OPTION_GE(block_shuffle, 0);
  return true;
}

SampledViews SampleViews(int64_t length, int64_t start, const ViewSamplerOptions& o, std::mt19937_64& rng) {
  SCAL3R_THROW_CHECK(start >= 0 && start < length) << "start frame " << start << " outside a " << length << "-frame sequence";
  const int64_t n = o.num_views;
  const int64_t remaining = length - 1 - start;
  SampledViews out;
  if (remaining >= n - 1) {
    if (remaining == n - 1) {  // exactly enough: consecutive frames
      for (int64_t i = 0; i < n; ++i) out.frames.push_back(start + i);
      out.is_video = true;
      return out;
    }
    const int64_t max_interval = std::min<int64_t>(o.max_interval, 2 * remaining / (n - 1));
    std::vector<int64_t> intervals;
    for (int64_t i = 0; i + 1 < n; ++i) intervals.push_back(UniformInt(rng, o.min_interval, max_interval));
    if (Uniform01(rng) < o.video_prob) {
      if (Uniform01(rng) < o.fix_interval_prob) {
        const int64_t fixed = UniformInt(rng, 1, std::min(remaining / (n - 1), max_interval));
        std::fill(intervals.begin(), intervals.end(), fixed);
      }
      out.is_video = true;
    }
    std::vector<int64_t> pos = {start};
    for (const int64_t d : intervals) pos.push_back(pos.back() + d);
    pos.erase(std::remove_if(pos.begin(), pos.end(), [&](int64_t p) { return p >= length; }), pos.end());
    // Positions past the end are replaced by random unused ones.
    std::vector<int64_t> candidates;
    for (int64_t p = start; p < length; ++p) {
      if (std::find(pos.begin(), pos.end(), p) == pos.end()) candidates.push_back(p);
    }
    std::shuffle(candidates.begin(), candidates.end(), rng);
    for (size_t k = 0; static_cast<int64_t>(pos.size()) < n; ++k) pos.push_back(candidates.at(k));
    if (out.is_video) {
      std::sort(pos.begin(), pos.end());
    } else {
      pos = BlockShuffle(pos, o.block_shuffle, rng);
    }
    out.frames = pos;
    return out;
  }
  SCAL3R_THROW_CHECK(o.allow_repeat && remaining >= 2)
      << "start frame " << start << " of a " << length << "-frame sequence leaves too few frames for " << n << " views";
  // The "repeat" branch: fewer unique frames than views.
  const int64_t uniq = remaining;
  const int64_t new_start = UniformInt(rng, 0, start);
  const int64_t new_max = std::max<int64_t>(1, std::min<int64_t>(o.max_interval, (length - 1 - new_start) / (uniq - 1)));
  std::vector<int64_t> intervals;
  for (int64_t i = 0; i + 1 < uniq; ++i) intervals.push_back(UniformInt(rng, 1, new_max));
  const double revisit = Uniform01(rng), video = Uniform01(rng);
  if (Uniform01(rng) < o.fix_interval_prob && video < o.video_prob) {
    std::fill(intervals.begin(), intervals.end(), UniformInt(rng, 1, new_max));
  }
  std::vector<int64_t> pos = {new_start};
  for (const int64_t d : intervals) pos.push_back(pos.back() + d);
  if (revisit < 0.5 || o.video_prob == 1.0) {
    out.is_video = video < o.video_prob;
    if (!out.is_video) pos = BlockShuffle(pos, o.block_shuffle, rng);
    std::vector<int64_t> rep;
    while (static_cast<int64_t>(rep.size()) < n) rep.push_back(pos[rep.size() % pos.size()]);
    out.frames = rep;
  } else {
    for (int64_t i = 0; i < n; ++i) out.frames.push_back(pos[static_cast<size_t>(UniformInt(rng, 0, static_cast<int64_t>(pos.size()) - 1))]);
    if (revisit >= 0.9) std::sort(out.frames.begin(), out.frames.end());
  }
  return out;
}

std::vector<std::pair<int, int>> ReferenceResolutions() {
  return {{512, 384}, {512, 336}, {512, 288}, {512, 256}, {512, 208}, {512, 144},
          {384, 512}, {336, 512}, {288, 512}, {256, 512}};
}

ColorJitter ColorJitter::Draw(std::mt19937_64& rng, double s, double h) {
  ColorJitter j;
  std::uniform_real_distribution<double> factor(std::max(0.0, 1.0 - s), 1.0 + s), shift(-h, h);
  std::shuffle(j.order.begin(), j.order.end(), rng);
  j.brightness = factor(rng);
  j.contrast = factor(rng);
  j.saturation = factor(rng);
  j.hue = shift(rng);
  return j;
}

std::vector<float> ColorJitter::Apply(const std::vector<uint8_t>& rgb, int width, int height) const {
  const size_t n = static_cast<size_t>(width) * height;
  std::vector<float> px(3 * n);
  for (size_t i = 0; i < 3 * n; ++i) px[i] = rgb[i] / 255.0f;
  const auto clamp01 = [](float v) { return std::min(1.0f, std::max(0.0f, v)); };
  for (const int op : order) {
    if (op == 0) {
      for (float& v : px) v = clamp01(v * static_cast<float>(brightness));
    } else if (op == 1) {
      double mean = 0.0;
      for (size_t i = 0; i < n; ++i) mean += Gray(px[3 * i], px[3 * i + 1], px[3 * i + 2]);
      const float m = static_cast<float>(mean / static_cast<double>(n)), c = static_cast<float>(contrast);
      for (float& v : px) v = clamp01(c * v + (1 - c) * m);
    } else if (op == 2) {
      const float s = static_cast<float>(saturation);
      for (size_t i = 0; i < n; ++i) {
        const float g = Gray(px[3 * i], px[3 * i + 1], px[3 * i + 2]);
        for (int c = 0; c < 3; ++c) px[3 * i + c] = clamp01(s * px[3 * i + c] + (1 - s) * g);
      }
    } else if (hue != 0.0) {
      for (size_t i = 0; i < n; ++i) {  // RGB -> HSV, rotate hue, back
        const float r = px[3 * i], g = px[3 * i + 1], b = px[3 * i + 2];
        const float mx = std::max({r, g, b}), mn = std::min({r, g, b}), d = mx - mn;
        float hh = 0.f;
        if (d > 0.f) {
          if (mx == r) hh = std::fmod((g - b) / d + 6.f, 6.f);
          else if (mx == g) hh = (b - r) / d + 2.f;
          else hh = (r - g) / d + 4.f;
          hh /= 6.f;
        }
        const float sat = mx > 0.f ? d / mx : 0.f, val = mx;
        hh = std::fmod(hh + static_cast<float>(hue) + 1.f, 1.f);
        const float h6 = hh * 6.f;
        const int k = static_cast<int>(std::floor(h6)) % 6;
        const float f = h6 - std::floor(h6);
        const float p = val * (1 - sat), q = val * (1 - sat * f), t = val * (1 - sat * (1 - f));
        const float rgb_out[6][3] = {{val, t, p}, {q, val, p}, {p, val, t}, {p, q, val}, {t, p, val}, {val, p, q}};
        for (int c = 0; c < 3; ++c) px[3 * i + c] = rgb_out[k][c];
      }
    }
  }
  std::vector<float> planes(3 * n);
  for (size_t i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) planes[static_cast<size_t>(c) * n + i] = (px[3 * i + c] - 0.5f) / 0.5f;
  }
  return planes;
}

bool DatasetOptions::Check() const {
  SCAL3R_THROW_CHECK(!roots.empty()) << "no training data folder (--data)";
  SCAL3R_THROW_CHECK(!resolutions.empty()) << "no training resolution";
  for (const auto& [w, h] : resolutions) SCAL3R_THROW_CHECK(w > 0 && h > 0) << "bad resolution " << w << "x" << h;
  SCAL3R_CHECK_OPTION_GE(aug_crop, 0);
  return sampler.Check();
}

TartanAirDataset::TartanAirDataset(const DatasetOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid DatasetOptions";
  for (const auto& root : options_.roots) {
    std::vector<TartanAirSequence> found = FindTartanAirSequences(root);
    SCAL3R_THROW_CHECK(!found.empty()) << root.string() << ": no TartanAir sequence (raw or processed layout) found";
    for (auto& s : found) sequences_.push_back(std::move(s));
  }
  const int64_t n = options_.sampler.num_views;
  for (size_t s = 0; s < sequences_.size(); ++s) {
    const int64_t len = sequences_[s].size();
    const int64_t min_remaining = options_.sampler.allow_repeat ? 2 : n - 1;
    int64_t added = 0;
    for (int64_t start = 0; start < len; ++start) {
      if (len - 1 - start >= min_remaining) {
        starts_.emplace_back(s, start);
        ++added;
      }
    }
    SCAL3R_THROW_CHECK(added > 0) << sequences_[s].dir().string() << ": " << len << " frames are too few for "
                                  << n << "-view samples";
  }
}

TrainSample TartanAirDataset::GetFrames(size_t s, const std::vector<int64_t>& frames, int width, int height,
                                        std::mt19937_64* rng) const {
  TrainSample out;
  out.sequence = sequences_.at(s).dir().string();
  out.views.frames = frames;
  int extra = 0;
  ColorJitter jitter;
  if (rng != nullptr && options_.aug_crop > 1) extra = static_cast<int>(UniformInt(*rng, 0, options_.aug_crop - 1));
  if (rng != nullptr && options_.color_jitter) jitter = ColorJitter::Draw(*rng);
  for (const int64_t f : frames) {
    TartanAirFrame frame = sequences_[s].Load(f);
    MaskTartanAirDepth(&frame.depth);
    TrainView v = PrepareTrainView(frame, width, height, extra, extra);
    if (rng != nullptr && options_.color_jitter) {
      out.images.push_back(jitter.Apply(v.rgb, width, height));
    } else {
      RgbImage img{width, height, v.rgb};
      out.images.push_back(NormalizeToPlanes(img));
    }
    out.targets.push_back(std::move(v));
  }
  return out;
}

TrainSample TartanAirDataset::Get(int64_t index, int width, int height, std::mt19937_64& rng) const {
  const auto& [s, start] = starts_.at(static_cast<size_t>(index % size()));
  SampledViews views = SampleViews(sequences_[s].size(), start, options_.sampler, rng);
  TrainSample out = GetFrames(s, views.frames, width, height, &rng);
  out.views = views;
  return out;
}

TrainBatch MakeBatch(std::vector<TrainSample> samples, const torch::Device& device) {
  SCAL3R_THROW_CHECK(!samples.empty()) << "empty batch";
  TrainBatch batch;
  const int W = samples[0].targets[0].width, H = samples[0].targets[0].height;
  batch.width = W;
  batch.height = H;
  const size_t views = samples[0].targets.size();
  for (size_t v = 0; v < views; ++v) {
    std::vector<torch::Tensor> img, pts, valid, sky, pose;
    for (auto& s : samples) {
      img.push_back(torch::from_blob(s.images[v].data(), {3, H, W}).clone());
      pts.push_back(torch::from_blob(s.targets[v].pts3d.data(), {H, W, 3}).clone());
      valid.push_back(torch::from_blob(s.targets[v].valid.data(), {H, W}, torch::kUInt8).to(torch::kBool));
      sky.push_back(torch::from_blob(s.targets[v].sky.data(), {H, W}, torch::kUInt8).to(torch::kBool));
      const Eigen::Matrix<float, 4, 4, Eigen::RowMajor> T = s.targets[v].world_from_cam;
      pose.push_back(torch::from_blob(const_cast<float*>(T.data()), {4, 4}).clone());
    }
    batch.images.push_back(torch::stack(img).to(device));
    batch.targets.push_back({torch::stack(pts).to(device), torch::stack(valid).to(device), torch::stack(pose).to(device),
                             torch::stack(sky).to(device)});
  }
  batch.samples = std::move(samples);
  return batch;
}

bool LoaderOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(batch_size, 1);
  SCAL3R_CHECK_OPTION_GE(samples_per_epoch, 1);
  SCAL3R_CHECK_OPTION_GE(workers, 0);
  SCAL3R_CHECK_OPTION_GE(world_size, 1);
  SCAL3R_CHECK_OPTION_GE(rank, 0);
  SCAL3R_CHECK_OPTION_LT(rank, world_size);
  return true;
}

BatchLoader::BatchLoader(const TartanAirDataset& dataset, const LoaderOptions& options, const torch::Device& device)
    : dataset_(dataset), options_(options), device_(device) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid LoaderOptions";
}

BatchLoader::~BatchLoader() {
  for (auto& f : pending_) {
    if (f.valid()) f.wait();
  }
}

int64_t BatchLoader::batches_per_epoch() const {
  return std::max<int64_t>(1, options_.samples_per_epoch / (int64_t{options_.batch_size} * options_.world_size));
}

TrainBatch BatchLoader::Build(int64_t epoch, int64_t b) const {
  // The epoch's sample order as the reference's ResizedDataset ("N @ D") builds it: a seeded
  // permutation of the whole dataset, tiled to samples_per_epoch. (A permutation of [0, N) taken
  // modulo the dataset size would only ever visit the first N start frames, i.e. the first few
  // sequences, whenever N is below the dataset size.)
  std::mt19937_64 order_rng(Mix(options_.seed, static_cast<uint64_t>(epoch)));
  std::vector<int64_t> order(static_cast<size_t>(dataset_.size()));
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), order_rng);
  std::mt19937_64 batch_rng(Mix(Mix(options_.seed, static_cast<uint64_t>(epoch)), static_cast<uint64_t>(b) + 1));
  const auto& res = dataset_.options().resolutions;
  const auto [W, H] = res[static_cast<size_t>(UniformInt(batch_rng, 0, static_cast<int64_t>(res.size()) - 1))];
  // Sample k of the global batch, each with its own generator; this rank builds its slice.
  const int64_t global = int64_t{options_.batch_size} * options_.world_size;
  const int64_t first = int64_t{options_.rank} * options_.batch_size;
  std::vector<TrainSample> samples;
  for (int64_t k = 0; k < first + options_.batch_size; ++k) {
    const int64_t slot = (b * global + k) % options_.samples_per_epoch;
    std::mt19937_64 rng(Mix(batch_rng(), static_cast<uint64_t>(k)));
    if (k >= first) samples.push_back(dataset_.Get(order[static_cast<size_t>(slot) % order.size()], W, H, rng));
  }
  return MakeBatch(std::move(samples), device_);
}

void BatchLoader::StartEpoch(int64_t epoch, int64_t first) {
  for (auto& f : pending_) {
    if (f.valid()) f.wait();
  }
  pending_.clear();
  epoch_ = epoch;
  next_ = first;
  scheduled_ = first;
}

TrainBatch BatchLoader::Next() {
  SCAL3R_THROW_CHECK(next_ < batches_per_epoch()) << "epoch " << epoch_ << " has no batch " << next_;
  const int64_t ahead = std::max(1, options_.workers);
  while (scheduled_ < batches_per_epoch() && scheduled_ - next_ < ahead) {
    const int64_t e = epoch_, b = scheduled_++;
    if (options_.workers == 0) {
      std::promise<TrainBatch> p;
      p.set_value(Build(e, b));
      pending_.push_back(p.get_future());
    } else {
      pending_.push_back(std::async(std::launch::async, [this, e, b] { return Build(e, b); }));
    }
  }
  std::future<TrainBatch> f = std::move(pending_.front());
  pending_.pop_front();
  ++next_;
  return f.get();
}

}  // namespace train
}  // namespace scal3r
