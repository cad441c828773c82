// The streaming backbone as the online pipeline sees it: one frame in (with the reference
// camera tokens of its relative-pose queries), point maps, confidences, the frame's own camera
// token and relative poses out; the memory (CUT3R's recurrent state, STream3R's KV cache) left
// pending until the caller commits it (keyframe-gated writes), discards it, or resets it.
//
// Implementations: Cut3rBackbone (cut3r_stream.h) and Stream3rBackbone (stream3r_stream.h).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/precision.h"
#include "scal3r/nn/stream3r_stream.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {
namespace nn {

struct BackboneFrame {
  torch::Tensor camera_token;    // [B, D] the feature later frames use as a reference
  torch::Tensor relative_poses;  // [B, K, 4, 4] cur_from_ref = inv(c2w_cur) c2w_ref, k = 0 first
  torch::Tensor points_cam;      // [B, H, W, 3] points in the camera frame (clouds, depth maps)
  torch::Tensor conf_cam;        // [B, H, W] their confidence (>= 1)
  // The points and confidence the keyframe test reads (the reference's choice per backbone:
  // CUT3R its self-view points, STream3R its world points of the segment, transformed by the
  // current pose all the same).
  torch::Tensor keyframe_points, keyframe_conf;
  torch::Tensor world_from_cam;  // [B, 4, 4] float64, the backbone's own pose (segment world); may be undefined
  // [B, 3, 3] the intrinsics the backbone predicts at its input (STream3R; OpenCV pixels);
  // undefined for intrinsics-free backbones (CUT3R: estimated from points_cam downstream).
  torch::Tensor intrinsic;
};

class Backbone {
 public:
  virtual ~Backbone() = default;
  virtual std::string name() const = 0;
  virtual bool has_relative_pose() const = 0;  // the checkpoint has relative-pose queries
  virtual bool has_absolute_pose() const = 0;  // world_from_cam is computed
  // image: [B, 3, H, W] in [-1, 1] on the model's device (the CUT3R convention; STream3R maps it
  // to [0, 1] as the reference's eval does). reset_flag: the frame is flagged reset (CUT3R uses
  // its pose token); the reset itself is Reset().
  virtual BackboneFrame Step(const torch::Tensor& image, const std::vector<torch::Tensor>& reference_tokens,
                             bool reset_flag) = 0;
  virtual void Commit() = 0;
  virtual void Discard() = 0;
  virtual void Reset() = 0;
  // The compute precision of Step (its outputs stay float32). Throws scal3r::Error where the
  // backbone does not support it (STream3R: fp32 only so far).
  virtual void set_precision(Precision precision) = 0;
  // The stream's memory (CUT3R state + pose memory + step count; STream3R KV caches) into a run
  // checkpoint between frames (nothing pending), and back into a backbone of the same model.
  // Default: throws (a backbone that cannot be checkpointed).
  virtual void SaveState(BinaryWriter& w) const;
  virtual void LoadState(BinaryReader& r);
};

class Cut3rBackbone : public Backbone {
 public:
  explicit Cut3rBackbone(Cut3rModel model, const Cut3rStreamOptions& options = {});
  std::string name() const override { return "cut3r"; }
  bool has_relative_pose() const override { return model_->config.relative_pose; }
  bool has_absolute_pose() const override { return model_->config.pose_head; }
  BackboneFrame Step(const torch::Tensor& image, const std::vector<torch::Tensor>& reference_tokens,
                     bool reset_flag) override;
  void Commit() override { stream_.Commit(); }
  void Discard() override { stream_.Discard(); }
  void Reset() override { stream_.Reset(); }
  void set_precision(Precision precision) override;
  void SaveState(BinaryWriter& w) const override;
  void LoadState(BinaryReader& r) override;
  const Cut3rFrameOutput& last() const { return last_; }

 private:
  Cut3rModel model_;
  Cut3rStream stream_;
  Cut3rFrameOutput last_;
  Precision precision_ = Precision::kFp32;
};

class Stream3rBackbone : public Backbone {
 public:
  explicit Stream3rBackbone(Stream3rModel model, const Stream3rStreamOptions& options = {});
  std::string name() const override { return "stream3r"; }
  bool has_relative_pose() const override { return model_->config.rel_pose; }
  bool has_absolute_pose() const override { return true; }
  BackboneFrame Step(const torch::Tensor& image, const std::vector<torch::Tensor>& reference_tokens,
                     bool reset_flag) override;
  void Commit() override { stream_.Commit(); }
  void Discard() override { stream_.Discard(); }
  void Reset() override { stream_.Reset(); }
  void set_precision(Precision precision) override;
  void SaveState(BinaryWriter& w) const override;
  void LoadState(BinaryReader& r) override;
  const Stream3rFrameOutput& last() const { return last_; }
  const Stream3rStream& stream() const { return stream_; }

 private:
  Stream3rModel model_;
  Stream3rStream stream_;
  Stream3rFrameOutput last_;
};

// Camera-frame points [B, H, W, 3] from depth [B, H, W, 1] and intrinsics [B, 3, 3] (pixel
// centres at integer coordinates, as VGGT's unprojection).
torch::Tensor UnprojectDepth(const torch::Tensor& depth, const torch::Tensor& intrinsic);

}  // namespace nn
}  // namespace scal3r
