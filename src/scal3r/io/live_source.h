// Live frames for `scal3r run`: a camera (`cam:N`, or its device `/dev/videoN`: OpenCV's V4L2
// backend) or a network stream (a URL such as rtsp://host/path or an http:// MJPEG stream: OpenCV's
// FFmpeg backend). A capture thread reads frames as the camera delivers them into a bounded queue
// (FrameSourceOptions::queue_size); when the consumer is slower than the camera the queue's policy
// (FrameSourceOptions::drop_frames) decides which frames are dropped, counted in stats(). Every
// frame carries its capture time (Unix seconds). The stream ends when the camera or server stops, or
// gives no frame for FrameSourceOptions::stream_timeout_s; Next() also ends (returns nullopt) once
// util/interrupt.h's InterruptRequested() turns true, so Ctrl-C ends a run on a stalled stream.
#pragma once

#include <memory>
#include <string>

#include "scal3r/io/frame_source.h"

namespace scal3r {

// Opens the camera or stream now (in the caller's thread), then starts capturing. Throws
// scal3r::Error naming the input when it cannot be opened (no such device, connection refused, no
// answer within stream_timeout_s, not a video stream).
std::unique_ptr<FrameSource> OpenLiveSource(const std::string& input, const FrameSourceOptions& options);

// Capture threads still running: those of open sources, and those of sources destroyed while a
// read was blocked on a silent stream (not waited for; each ends when its read returns).
int64_t RunningLiveCaptures();

}  // namespace scal3r
