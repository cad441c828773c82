// TartanAir sequences for training, read directly in TartanAir's original layout
// (image_left/NNNNNN_left.png, depth_left/NNNNNN_left_depth.npy, pose_left.txt in NED; TartanAir's
// fixed intrinsics unless an intrinsics.txt says otherwise, as in `scal3r synth` output) or in the
// layout of CUT3R's preprocess_tartanair.py (NNNNNN_rgb.png, NNNNNN_depth.npy, NNNNNN_cam.npz),
// and the reference dataset's per-view preparation: depth masking, crop around the principal
// point, Lanczos rescale to the training resolution (+ crop augmentation), world points
// (scal3r-cut3r.md section 5.1; ../shared/fixtures/train_tiny/README.md (a), (b)).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scal3r/io/image_preprocess.h"

namespace scal3r {

enum class TartanAirLayout { kRaw, kProcessed };

struct TartanAirFrame {
  RgbImage image;
  std::vector<float> depth;          // [H, W] metres along the optical axis, as stored
  Eigen::Matrix3f intrinsics;        // pixels (fx = fy = 320, cx = 320, cy = 240 for TartanAir)
  Eigen::Matrix4f world_from_cam;    // OpenCV camera axes (x right, y down, z forward), NED world
};

class TartanAirSequence {
 public:
  // A sequence folder in either layout (detected). Throws scal3r::Error naming the folder when it
  // is neither, or when frames and poses do not pair up.
  static TartanAirSequence Open(const std::filesystem::path& dir);

  const std::filesystem::path& dir() const { return dir_; }
  TartanAirLayout layout() const { return layout_; }
  int64_t size() const { return static_cast<int64_t>(stems_.size()); }
  // Loads frame i. Throws scal3r::Error naming the file for a missing or unreadable image, depth
  // or camera file, or a depth map whose size differs from the image's.
  TartanAirFrame Load(int64_t i) const;

 private:
  std::filesystem::path dir_;
  TartanAirLayout layout_ = TartanAirLayout::kRaw;
  std::vector<std::string> stems_;          // "000000", ...
  std::vector<Eigen::Matrix4f> raw_poses_;  // raw layout: world_from_cam (OpenCV axes)
  // Raw layout: TartanAir's (fx = fy = 320, cx = 320, cy = 240), or an intrinsics.txt next to
  // pose_left.txt ("fx fy cx cy width height", as `scal3r synth` writes it).
  Eigen::Matrix3f raw_intrinsics_;
  int raw_width_ = 0, raw_height_ = 0;  // from intrinsics.txt (0: not checked)
};

// Every sequence folder under `root` (root itself included), in sorted path order.
std::vector<TartanAirSequence> FindTartanAirSequences(const std::filesystem::path& root);

// One line of pose_left.txt (tx ty tz qx qy qz qw: NED body-to-world, body x forward, y right,
// z down) -> camera-to-world with OpenCV camera axes (world stays NED), as the preprocessing
// writes it: c2w_NED * P, P = [e_y e_z e_x].
Eigen::Matrix4d TartanAirWorldFromCam(const double pose_line[7]);

// The dataset loader's masking, in place: depth >= 1000 -> -1 (sky, +inf included), then NaN and
// -inf -> 0, then depths above the 98th percentile (linear) of the positive ones -> 0. Returns the
// threshold (0 without positive depths).
double MaskTartanAirDepth(std::vector<float>* depth);

// One view as the reference dataset returns it.
struct TrainView {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;        // [H, W, 3] after the resize and crop (colour jitter comes later)
  std::vector<float> depth;        // [H, W] masked depth: -1 sky, 0 invalid
  Eigen::Matrix3f intrinsics;
  Eigen::Matrix4f world_from_cam;
  std::vector<float> pts3d;        // [H, W, 3] world points from depth
  std::vector<uint8_t> valid;      // depth > 0 and finite point
  std::vector<uint8_t> sky;        // depth < 0
};

// dust3r's _crop_resize_if_necessary: crop to the largest window centred on the rounded principal
// point, rescale (Lanczos when shrinking, bicubic otherwise; depth nearest) so that the target
// (width + extra_w, height + extra_h) fits, then crop the target size around the principal point;
// intrinsics follow in the half-pixel convention. `frame.depth` must already be masked.
TrainView PrepareTrainView(const TartanAirFrame& frame, int width, int height, int extra_w = 0, int extra_h = 0);

}  // namespace scal3r
