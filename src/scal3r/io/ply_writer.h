// Binary little-endian PLY point clouds: "x y z" float32 and "red green blue" uint8 per vertex,
// which every standard viewer opens; and the reader of that layout.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

namespace scal3r {

struct ColoredPoint {
  Eigen::Vector3f position;
  uint8_t r = 0, g = 0, b = 0;
};

// Replaces `path` atomically. Throws scal3r::Error naming the path on failure.
void WritePly(const std::filesystem::path& path, const std::vector<ColoredPoint>& points);

// Reads what WritePly writes (binary little-endian; float x, y, z then uchar red, green, blue).
// Throws scal3r::Error naming the path for another layout, a bad header or a truncated file.
std::vector<ColoredPoint> ReadPly(const std::filesystem::path& path);

}  // namespace scal3r
