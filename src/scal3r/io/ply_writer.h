// Binary little-endian PLY point clouds: "x y z" float32 and "red green blue" uint8 per vertex,
// which every standard viewer opens, optionally followed by where each point was seen ("frame"
// int32, "u v" float32: viewers ignore them); and the reader of those layouts.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <vector>

#include <Eigen/Core>

namespace scal3r {

struct ColoredPoint {
  Eigen::Vector3f position;
  uint8_t r = 0, g = 0, b = 0;
  // Where the point was seen, when known: the row of the run's trajectory.tum / cameras.json
  // whose frame it came from (-1: unknown) and its pixel in that original frame (OpenCV pixels:
  // the top-left pixel's centre is (0, 0)).
  int32_t frame = -1;
  float u = 0.0f, v = 0.0f;
};

// Replaces `path` atomically; the source properties are written when any point has frame >= 0.
// Throws scal3r::Error naming the path on failure.
void WritePly(const std::filesystem::path& path, const std::vector<ColoredPoint>& points);

// The same, streamed: `count` points that `next` fills one at a time (returning false after the
// last), so that a large cloud need not be held; `sources` says whether the frame/u/v properties
// are written. Throws scal3r::Error naming the path when `next` gives another number of points.
void WritePly(const std::filesystem::path& path, int64_t count, bool sources,
              const std::function<bool(ColoredPoint*)>& next);

// Reads what WritePly writes (binary little-endian; float x, y, z, uchar red, green, blue, and
// optionally int frame, float u, float v).
// Throws scal3r::Error naming the path for another layout, a bad header or a truncated file.
std::vector<ColoredPoint> ReadPly(const std::filesystem::path& path);

}  // namespace scal3r
