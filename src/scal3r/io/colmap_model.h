// COLMAP sparse models (cameras, images, points3D) in COLMAP's text and binary formats, as COLMAP
// 3.8 reads and writes them (src/base/reconstruction.cc). Poses are COLMAP's: world-to-camera
// (cam_from_world) quaternion QW QX QY QZ and translation, OpenCV camera axes; pixel coordinates
// with the top-left pixel's centre at (0.5, 0.5).
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace scal3r {

struct ColmapCamera {
  uint32_t id = 0;
  std::string model = "PINHOLE";  // PINHOLE (fx fy cx cy) or OPENCV (fx fy cx cy k1 k2 p1 p2)
  uint64_t width = 0, height = 0;
  std::vector<double> params;
};

struct ColmapImage {
  uint32_t id = 0;
  Eigen::Vector4d qvec{1, 0, 0, 0};  // w x y z, cam_from_world
  Eigen::Vector3d tvec = Eigen::Vector3d::Zero();
  uint32_t camera_id = 0;
  std::string name;
  std::vector<Eigen::Vector2d> points2d;
  std::vector<int64_t> point3d_ids;  // per 2-D point; -1 for none
};

struct ColmapTrackElement {
  uint32_t image_id = 0;
  uint32_t point2d_idx = 0;
};

struct ColmapPoint3D {
  uint64_t id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  uint8_t r = 0, g = 0, b = 0;
  double error = -1;
  std::vector<ColmapTrackElement> track;
};

struct ColmapModel {
  std::map<uint32_t, ColmapCamera> cameras;
  std::map<uint32_t, ColmapImage> images;
  std::map<uint64_t, ColmapPoint3D> points;
};

// COLMAP's model id of PINHOLE (1) and OPENCV (4); throws for other names.
int ColmapCameraModelId(const std::string& model);
// Number of parameters of a model name (4, 8); throws for other names.
size_t ColmapCameraParamCount(const std::string& model);

// cameras.txt, images.txt, points3D.txt in `dir` (created); doubles written so that they read
// back exactly. Every file is replaced atomically. Throws scal3r::Error naming a file on failure.
void WriteColmapText(const ColmapModel& model, const std::filesystem::path& dir);
// cameras.bin, images.bin, points3D.bin in `dir`.
void WriteColmapBinary(const ColmapModel& model, const std::filesystem::path& dir);
// Readers of both; throw scal3r::Error naming the file (and line) for what does not parse.
ColmapModel ReadColmapText(const std::filesystem::path& dir);
ColmapModel ReadColmapBinary(const std::filesystem::path& dir);

}  // namespace scal3r
