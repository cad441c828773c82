// Input frames for `scal3r run`: an image folder (files sorted by name; jpg, jpeg, png, bmp), a
// video file (decoded with OpenCV), or a live input (io/live_source.h: a camera, `cam:N` or
// /dev/videoN, or a network stream URL that OpenCV's FFmpeg backend opens, rtsp:// or http://
// MJPEG), with a frame interval and a frame limit.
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

  // Live inputs only (files and folders are read at the consumer's pace and never drop a frame).
  // Frames are captured as they come into a queue of `queue_size`; when it is full (the model is
  // slower than the camera), `drop_frames` says which frame goes: "oldest" (the longest-waiting one:
  // the run follows the camera with the least delay), "newest" (the one arriving: the run sees
  // stretches of consecutive frames), or "never" (capture waits: a camera's driver then drops
  // frames itself and a network stream backs up in the socket).
  std::string drop_frames = "oldest";
  int queue_size = 2;
  // A live input that gives no frame for this long has ended (also the time allowed to open it).
  double stream_timeout_s = 10.0;

  bool Check() const;
};

struct SourceFrame {
  RgbImage image;
  std::string name;     // file name, or "frame_<n>" for videos
  int64_t index = 0;    // position in the input (before the interval; a live input counts dropped frames)
  // Capture time in seconds since the Unix epoch (live inputs); else unset.
  std::optional<double> timestamp_s;
};

// What a source read and let go so far (live inputs; a file source drops nothing).
struct FrameSourceStats {
  bool live = false;
  int64_t captured = 0;  // frames read from the camera or stream (after the interval)
  int64_t dropped = 0;   // ... of which dropped by the queue's policy
};

// Whether `input` names a live input: cam:N, /dev/video*, or a URL (scheme://...).
bool IsLiveInput(const std::string& input);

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
  virtual FrameSourceStats stats() const { return {}; }
  // Passes over the next `n` frames without returning them (a resumed run skips the frames it has
  // done); returns how many there were (fewer at the end). Folders and rendered sequences skip
  // without reading, videos without converting; a live input skips nothing (its frames are new).
  virtual int64_t Skip(int64_t n);
};

}  // namespace scal3r
