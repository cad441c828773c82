// Input frames for `scal3r run`: an image folder (files sorted by name; jpg, jpeg, png, bmp) or a
// video file (decoded with OpenCV), with a frame interval and a frame limit.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "scal3r/io/image_preprocess.h"

namespace scal3r {

struct FrameSourceOptions {
  int frame_interval = 1;  // keep every n-th frame. >= 1
  int max_frames = 0;      // 0: all

  bool Check() const;
};

struct SourceFrame {
  RgbImage image;
  std::string name;     // file name, or "frame_<n>" for videos
  int64_t index = 0;    // position in the input (before the interval)
};

class FrameSource {
 public:
  // Throws scal3r::Error for a missing path, an empty folder or an unreadable video.
  static std::unique_ptr<FrameSource> Open(const std::filesystem::path& path, const FrameSourceOptions& options);
  // These image files in this order (the interval and limit apply). Throws scal3r::Error for an
  // empty list or a missing file (named).
  static std::unique_ptr<FrameSource> FromFiles(const std::vector<std::filesystem::path>& files,
                                                const FrameSourceOptions& options);
  virtual ~FrameSource() = default;
  // The next frame, or nullopt at the end. Throws scal3r::Error naming an unreadable frame.
  virtual std::optional<SourceFrame> Next() = 0;
  // Number of frames that will be returned, when known (folders), else 0.
  virtual int64_t size_hint() const = 0;
};

}  // namespace scal3r
