// Training samples from TartanAir sequences (io/tartanair.h) as the reference's TartanAir_Multi
// dataset builds them (scal3r-cut3r.md 5.1): start frames, the 4-view sampler with random
// intervals (video with one fixed or random strides / shuffled collection / the "repeat" branch
// near a sequence's end), one resolution per batch from the reference's list, crop augmentation
// and one colour jitter per sample; and a seeded loader that assembles batches on worker threads.
// Randomness: std::mt19937_64 seeded from (seed, epoch, batch, sample), so a run is reproducible
// for a given seed and worker count, but not numpy's stream (the parity test feeds the
// reference's sampled frames instead).
#pragma once

#include <condition_variable>
#include <deque>
#include <filesystem>
#include <future>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <torch/torch.h>

#include "scal3r/io/tartanair.h"
#include "scal3r/train/relpose_loss.h"

namespace scal3r {
namespace train {

struct ViewSamplerOptions {
  int num_views = 4;
  int min_interval = 1;
  int max_interval = 20;
  double video_prob = 0.8;
  double fix_interval_prob = 0.8;
  int block_shuffle = 16;  // 0: shuffle the whole collection
  bool allow_repeat = true;
  bool Check() const;
};

struct SampledViews {
  std::vector<int64_t> frames;  // num_views frame indices of one sequence, view 0 first
  bool is_video = false;
};

// get_seq_from_start_id: frames for one sample starting at `start` of a `length`-frame sequence.
SampledViews SampleViews(int64_t length, int64_t start, const ViewSamplerOptions& options, std::mt19937_64& rng);

// The reference's training resolutions (width, height) for CUT3R at 512.
std::vector<std::pair<int, int>> ReferenceResolutions();

// Brightness, contrast, saturation factors in [1 - s, 1 + s] and hue shift in [-h, h], applied in
// a random order (torchvision ColorJitter semantics on [0, 1] RGB), one draw per sample.
struct ColorJitter {
  double brightness = 1.0, contrast = 1.0, saturation = 1.0, hue = 0.0;
  std::vector<int> order = {0, 1, 2, 3};
  static ColorJitter Draw(std::mt19937_64& rng, double strength = 0.5, double hue_range = 0.1);
  // rgb [H, W, 3] -> [3, H, W] planes in [-1, 1].
  std::vector<float> Apply(const std::vector<uint8_t>& rgb, int width, int height) const;
};

struct DatasetOptions {
  std::vector<std::filesystem::path> roots;  // folders searched for TartanAir sequences
  ViewSamplerOptions sampler;
  std::vector<std::pair<int, int>> resolutions = ReferenceResolutions();
  int aug_crop = 16;          // random 0..aug_crop-1 pixels added to the target before the rescale
  bool color_jitter = true;
  bool Check() const;
};

// One sample: per view the image planes and the loss targets.
struct TrainSample {
  std::string sequence;
  SampledViews views;
  std::vector<std::vector<float>> images;  // [3, H, W] in [-1, 1]
  std::vector<TrainView> targets;
};

struct TrainBatch {
  int width = 0, height = 0;
  std::vector<torch::Tensor> images;  // per view [B, 3, H, W]
  std::vector<ViewTarget> targets;    // per view
  std::vector<TrainSample> samples;   // (targets' sources, for logs)
};

class TartanAirDataset {
 public:
  // Finds the sequences under every root; throws scal3r::Error naming the root when it holds none
  // or a sequence is too short for the sampler.
  explicit TartanAirDataset(const DatasetOptions& options);
  int64_t size() const { return static_cast<int64_t>(starts_.size()); }  // start frames
  const std::vector<TartanAirSequence>& sequences() const { return sequences_; }
  const DatasetOptions& options() const { return options_; }
  // Sample `index` at resolution (width, height) with its own generator.
  TrainSample Get(int64_t index, int width, int height, std::mt19937_64& rng) const;
  // The given frames of one sequence at (width, height), optionally augmented with `rng`.
  TrainSample GetFrames(size_t sequence, const std::vector<int64_t>& frames, int width, int height,
                        std::mt19937_64* rng) const;

 private:
  DatasetOptions options_;
  std::vector<TartanAirSequence> sequences_;
  std::vector<std::pair<size_t, int64_t>> starts_;  // (sequence, start frame)
};

// Stacks samples of one resolution into a batch on `device`.
TrainBatch MakeBatch(std::vector<TrainSample> samples, const torch::Device& device);

struct LoaderOptions {
  int batch_size = 8;                // samples per step of this process
  int64_t samples_per_epoch = 4000;  // the reference's "4000 @" resizing
  int workers = 2;                   // batches prepared ahead on worker threads
  uint64_t seed = 0;
  // Data-parallel training: the global batch of a step is batch_size * world_size samples and this
  // process builds the slice [rank * batch_size, (rank + 1) * batch_size) of it (as a distributed
  // sampler gives each rank a disjoint part of the epoch's order). The slices of all ranks together
  // are exactly the batch one process builds with batch_size * world_size.
  int rank = 0, world_size = 1;
  bool Check() const;
};

// Batches of one epoch in a fixed order; batch b of epoch e depends only on (seed, e, b) (and the
// global batch size).
class BatchLoader {
 public:
  BatchLoader(const TartanAirDataset& dataset, const LoaderOptions& options, const torch::Device& device);
  ~BatchLoader();
  int64_t batches_per_epoch() const;
  // Starts epoch `epoch` at batch `first` (to resume mid-epoch).
  void StartEpoch(int64_t epoch, int64_t first = 0);
  // The next batch of the epoch; throws the worker's error (e.g. an unreadable file).
  TrainBatch Next();

 private:
  TrainBatch Build(int64_t epoch, int64_t batch) const;
  const TartanAirDataset& dataset_;
  LoaderOptions options_;
  torch::Device device_;
  int64_t epoch_ = 0, next_ = 0, scheduled_ = 0;
  std::deque<std::future<TrainBatch>> pending_;
};

}  // namespace train
}  // namespace scal3r
