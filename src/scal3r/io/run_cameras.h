// cameras.json of a `scal3r run` folder: per input frame its file name, timestamp, whether it
// became a keyframe, its original size and pinhole intrinsics at the network input and at the
// original size (OpenCV pixel convention, io/camera_intrinsics.h), plus a sequence estimate (the
// median of each parameter) and the calibration file's values when `--calib` was given (then
// `source` is "calibration" and exports use it). One entry per line of trajectory.tum, in order.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "scal3r/io/camera_intrinsics.h"

namespace scal3r {

struct RunFrameCamera {
  int64_t index = 0;      // position in the input (before --frame-interval)
  std::string name;       // the input's file name ("frame_<n>" for videos)
  double timestamp = 0;   // as in trajectory.tum
  bool keyframe = false;
  int width = 0, height = 0;  // the original frame
  PinholeIntrinsics network, original;
};

struct RunCameras {
  std::string source;  // "weiszfeld" (estimated from the self point maps), "stream3r" (predicted), "calibration"
  int network_width = 0, network_height = 0;
  std::vector<RunFrameCamera> frames;
  PinholeIntrinsics median_network, median_original;
  std::optional<CameraCalibration> calibration;

  // What exports use for frame i: the calibration if any, else the frame's own estimate.
  PinholeIntrinsics FrameIntrinsics(size_t i) const;
  // ... and for one camera shared by every frame: the calibration, else the median.
  PinholeIntrinsics SharedIntrinsics() const;
};

// Per-parameter medians of frames' `network` and `original` intrinsics (RunCameras::median_*).
void ComputeMedianIntrinsics(RunCameras* cameras);

void WriteRunCameras(const std::filesystem::path& path, const RunCameras& cameras);
// Throws scal3r::Error naming the file and key for a missing file or field.
RunCameras ReadRunCameras(const std::filesystem::path& path);

}  // namespace scal3r
