// Pinhole intrinsics of a run's frames. The backbones are intrinsics-free: CUT3R's focal is
// estimated from its self point map as the reference's post-processing does (DUSt3R's
// estimate_focal_knowing_depth, focal_mode "weiszfeld": principal point (W // 2, H // 2), one focal
// for x and y, closed-form L2 start, 10 reweighted iterations); STream3R predicts its intrinsics.
// Either is mapped from the network input back to the original frame (crop and resize undone), or
// replaced by a calibration file (MASt3R-SLAM's YAML layout).
//
// Convention everywhere in scal3r: OpenCV pixel coordinates (the centre of the top-left pixel is
// (0, 0)). COLMAP and nerfstudio put it at (0.5, 0.5); their writers add the half pixel.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scal3r/io/image_preprocess.h"

namespace scal3r {

struct PinholeIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

// DUSt3R's Weiszfeld focal for a [height, width, 3] camera-frame point map (row-major xyz) with
// the principal point (cx, cy): argmin_f sum_i |p_i - pp - f (x_i, y_i) / z_i| over every pixel
// (non-finite x/z, y/z count as 0, as the reference's nan_to_num), clipped at 0.
double EstimateFocalWeiszfeld(const float* points_xyz, int width, int height, double cx, double cy,
                              int iterations = 10);

// The reference's estimate: principal point (width / 2, height / 2) in integer division, fx = fy.
// A degenerate point map (focal <= 0, e.g. an untrained model's) gets the focal of a 60-degree
// field of view over the long side, the reference's focal_base, and *fallback = true.
PinholeIntrinsics EstimateIntrinsicsFromPoints(const float* points_xyz, int width, int height,
                                               bool* fallback = nullptr);

// Intrinsics of the network input `pre.image` mapped to the original frame of
// original_width x original_height that `pre` was made from (its resize and crop undone).
PinholeIntrinsics NetworkToOriginalIntrinsics(const PinholeIntrinsics& network, const PreprocessedImage& pre,
                                              int original_width, int original_height);
// A pixel (OpenCV: the top-left pixel's centre is (0, 0)) of the network input mapped the same way.
Eigen::Vector2d NetworkToOriginalPixel(const Eigen::Vector2d& network, const PreprocessedImage& pre,
                                       int original_width, int original_height);

// A calibration file (MASt3R-SLAM's layout):
//   width: 640
//   height: 480
//   calibration: [fx, fy, cx, cy]            # or [fx, fy, cx, cy, k1, k2, p1, p2] (OpenCV)
struct CameraCalibration {
  int width = 0, height = 0;
  PinholeIntrinsics intrinsics;
  std::vector<double> distortion;  // empty, or OpenCV k1 k2 p1 p2
};

// Throws scal3r::Error naming the file and the key for a missing file, YAML that does not parse, a
// missing or non-numeric field, a calibration list that is not 4 or 8 numbers, non-positive
// sizes or focals.
CameraCalibration ReadCameraCalibration(const std::filesystem::path& path);

}  // namespace scal3r
