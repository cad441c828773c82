// Training the loop-closure place descriptor (DINOv2 ViT + SALAD, nn/loop_descriptor.h) from
// scratch on synthetic places, with the loss and mining SALAD trains with on GSV-Cities
// (serizba/salad utils/losses.py: pytorch-metric-learning's MultiSimilarityLoss, alpha 1, beta 50,
// base 0, on dot products of the unit descriptors, over the pairs MultiSimilarityMiner keeps,
// epsilon 0.1, cosine similarity; batches of places with 4 images each).
//
// Places come from the synthetic ground truth instead of GPS: two frames of a sequence show the
// same place when each sees a large part of the other's 3-D points (depth and poses of
// `scal3r synth --layout tartanair`); they are different places when they share almost nothing or
// come from different sequences; pairs in between are ignored. Recall@k on held-out revisits is
// measured against two baselines in the same run: the mean of the same encoder's patch tokens and
// a tiny grey thumbnail.
//
// Files in `out`: model.safetensors (a flat state dict "backbone.model.*", "aggregator.*" that
// nn::LoadLoopDescriptorModel reads, metadata scal3r_loop_input = the descriptor input size and
// scal3r_loop_threshold = the similarity threshold calibrated on the validation sequences),
// checkpoint.safetensors (tensors, AdamW moments, step; resumable), log.jsonl, train.json,
// eval.json.
#pragma once

#include <filesystem>
#include <algorithm>
#include <functional>
#include <random>
#include <utility>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/io/tartanair.h"
#include "scal3r/nn/loop_descriptor.h"

namespace scal3r {
namespace train {

struct PlaceOverlapOptions {
  int frame_stride = 4;                 // every frame_stride-th frame of a sequence is used. >= 1
  int grid_width = 16, grid_height = 12;  // depth samples per frame. >= 2
  double depth_tolerance = 0.1;         // a point is seen when the other depth agrees within this fraction. > 0
  double min_valid_fraction = 0.2;      // frames with fewer valid (non-sky) samples get no overlap. [0, 1]
  bool Check() const;
};

// The frames of one sequence used as places, their images, and their co-visibility.
struct PlaceSequence {
  std::filesystem::path dir;
  std::vector<int64_t> frames;  // indices into the sequence
  torch::Tensor images;         // [F, 3, H, W] uint8
  // [F, F]: overlap(a, b) = the fraction of frame a's valid samples that frame b sees (in front,
  // inside the image, depth consistent); 1 on the diagonal; 0 for frames without enough samples.
  Eigen::MatrixXf overlap;
  // min(overlap(a, b), overlap(b, a)) and the max.
  float MutualOverlap(int a, int b) const { return std::min(overlap(a, b), overlap(b, a)); }
  float AnyOverlap(int a, int b) const { return std::max(overlap(a, b), overlap(b, a)); }
};

// overlap(a, b) for two frames (depth masked as the dataset does: sky < 0, invalid 0).
float FrameOverlap(const std::vector<float>& depth_a, const Eigen::Matrix3f& K_a, const Eigen::Matrix4f& world_from_a,
                   const std::vector<float>& depth_b, const Eigen::Matrix3f& K_b, const Eigen::Matrix4f& world_from_b,
                   int width, int height, const PlaceOverlapOptions& options);

// Loads every frame_stride-th frame of `sequence` and computes the overlap matrix. Throws
// scal3r::Error naming the file for unreadable frames, and for frames of different sizes.
PlaceSequence LoadPlaceSequence(const TartanAirSequence& sequence, const PlaceOverlapOptions& options);

// Every sequence below every root (FindTartanAirSequences). Throws naming the root when one has none.
std::vector<PlaceSequence> LoadPlaceSequences(const std::vector<std::filesystem::path>& roots,
                                              const PlaceOverlapOptions& options,
                                              const std::function<void(int64_t, int64_t)>& progress = nullptr);

struct PlaceLabelOptions {
  double positive_overlap = 0.4;   // same place: mutual overlap >= this
  double negative_overlap = 0.05;  // different places: any overlap < this (or another sequence)
  bool Check() const;
};

// The architecture of a loop model trained here.
struct LoopModelSpec {
  nn::Dinov2Options backbone;
  nn::SaladOptions aggregator;
  int64_t input_size = 112;  // descriptor input (square), a multiple of the patch size
  bool Check() const;
};
// Presets by name (LoopPresetNames); throws scal3r::Error listing them for an unknown name.
LoopModelSpec LoopPreset(const std::string& name);
std::vector<std::string> LoopPresetNames();

// A new model with DINOv2's initialisation (truncated normal 0.02 for Linear weights, the
// position table and the class token, zero biases, LayerScale 1) and PyTorch's defaults for
// SALAD's convolutions; dust bin 1.
nn::LoopDescriptorModel MakeLoopModel(const LoopModelSpec& spec, uint64_t seed);

struct MultiSimilarityOptions {
  double alpha = 1.0, beta = 50.0, base = 0.0;  // pytorch-metric-learning's names
  double epsilon = 0.1;                          // the miner's margin
  bool Check() const;
};

struct MultiSimilarityStats {
  int64_t positive_pairs = 0, negative_pairs = 0;  // labelled pairs in the batch
  int64_t mined_positive = 0, mined_negative = 0;  // kept by the miner
};

// descriptors: [N, E] unit rows; positive / negative: [N, N] bool (the diagonal is ignored).
// The miner keeps a positive (i, p) when S_ip - epsilon < max over i's negatives of S, a negative
// (i, n) when S_in + epsilon > min over i's positives of S; the loss of anchor i is
// log(1 + sum_p exp(-alpha (S_ip - base))) / alpha + log(1 + sum_n exp(beta (S_in - base))) / beta
// over the kept pairs, averaged over all N anchors (pml's MeanReducer).
torch::Tensor MultiSimilarityLoss(const torch::Tensor& descriptors, const torch::Tensor& positive,
                                  const torch::Tensor& negative, const MultiSimilarityOptions& options,
                                  MultiSimilarityStats* stats = nullptr);

// One batch: `places` places, `images_per_place` frames each (an anchor and frames whose mutual
// overlap with it is at least positive_overlap, drawn from as far in time as possible half of the
// time, so that revisits are learnt), with the labels of every pair.
struct PlaceBatch {
  torch::Tensor images;    // [N, 3, H, W] uint8
  torch::Tensor positive;  // [N, N] bool
  torch::Tensor negative;  // [N, N] bool
  std::vector<std::pair<int, int>> source;  // (sequence, frame slot) per image
};
PlaceBatch SamplePlaceBatch(const std::vector<PlaceSequence>& sequences, int places, int images_per_place,
                            const PlaceLabelOptions& labels, std::mt19937_64* rng);

// Augmentation and the model's input: a random crop of 80-100 % of each side, resized to
// size x size (bilinear), brightness / contrast jitter, in [-1, 1]. [N, 3, H, W] uint8 ->
// [N, 3, size, size] float. Without `rng` only the resize.
torch::Tensor PlaceInput(const torch::Tensor& images, int64_t size, std::mt19937_64* rng);

struct PlaceRecall {
  int64_t queries = 0;
  double recall1 = 0.0, recall5 = 0.0;
};
struct PlaceRecallResult {
  PlaceRecall salad, mean_tokens, thumbnail;  // the model, and the two baselines
  // Similarity threshold of the model: the lowest at which at least `precision` of the database
  // pairs scoring above it are true places (any overlap >= true_overlap); 1 when none reaches it.
  double threshold = 1.0;
  double threshold_precision = 0.0, threshold_recall = 0.0;  // at that threshold
};

struct PlaceRecallOptions {
  int64_t temporal_gap = 60;    // the database of a query: frames at least this many frames earlier
  double true_overlap = 0.2;    // a retrieved frame is right when its any-overlap with the query >= this
  double query_overlap = 0.4;   // queries: frames with a database frame of mutual overlap >= this
  double precision = 0.95;      // for the threshold
  bool Check() const;
};

// Recall@1/@5 over the revisits of `sequences` (each query against its own sequence's earlier
// frames), for the model and both baselines, and the calibrated threshold.
PlaceRecallResult EvaluatePlaceRecall(nn::LoopDescriptorModel& model, int64_t input_size,
                                      const std::vector<PlaceSequence>& sequences,
                                      const PlaceRecallOptions& options);

struct LoopTrainingRunOptions {
  std::vector<std::filesystem::path> data, val_data;
  std::string model = "loop-d128";  // preset, from scratch
  std::filesystem::path init;       // or a model.safetensors of this trainer
  std::filesystem::path out;
  PlaceOverlapOptions overlap;
  PlaceLabelOptions labels;
  MultiSimilarityOptions loss;
  PlaceRecallOptions recall;
  int places = 32, images_per_place = 4;
  int64_t steps = 1000;
  double lr = 3e-4, min_lr = 1e-6, weight_decay = 0.05;
  int64_t warmup_steps = 50;
  double clip_grad = 1.0;  // <= 0: off
  int64_t eval_every = 0;  // steps between recall evaluations (0: before and after only)
  int64_t save_every = 100;
  double max_seconds = 0.0;
  bool resume = false, eval_only = false;
  uint64_t seed = 0;
  bool Check() const;
};

struct LoopTrainingSummary {
  int64_t steps = 0, steps_this_run = 0;
  PlaceRecallResult initial, final;
  double images_per_s = 0.0, seconds = 0.0;
};

struct LoopStepReport {
  int64_t step = 0, steps = 0;
  double loss = 0.0, lr = 0.0, grad_norm = 0.0, images_per_s = 0.0;
  MultiSimilarityStats pairs;
};

// Throws scal3r::Error for bad data (naming the folder or file), a bad preset, a missing --init or
// checkpoint to resume; what was saved before stays valid.
LoopTrainingSummary RunLoopTraining(const LoopTrainingRunOptions& options,
                                    const std::function<void(const LoopStepReport&)>& progress = nullptr,
                                    const std::function<void(const std::string&)>& message = nullptr);

nlohmann::json PlaceRecallJson(const PlaceRecallResult& r);

}  // namespace train
}  // namespace scal3r
