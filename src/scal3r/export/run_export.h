// Exports of a `scal3r run` folder for the tools people use next: a COLMAP sparse model (to train
// Gaussian splats or NeRFs on) and nerfstudio's transforms.json. Both read the run's
// trajectory.tum (final poses), cameras.json (intrinsics, io/run_cameras.h) and points.ply (the
// fused keyframe cloud), and the input frames from an image folder.
//
// COLMAP (`out/`): images/ (the frames, copied or linked), sparse/0/{cameras,images,points3D} in
// both .txt and .bin; PINHOLE cameras at the original size (OPENCV when the calibration has
// distortion); images with world-to-camera poses (OpenCV axes); points3D from the cloud after a
// voxel grid (mean position and colour per voxel) with tracks: where points.ply records the
// keyframe pixel a point came from, each voxel's point is observed there (one observation per
// exported image, the first point of the voxel seen in it), with its reprojection error through
// the exported camera. Images list those observations as their 2-D points.
// nerfstudio (`out/`): images/, transforms.json (camera_model OPENCV, fl_x fl_y cx cy w h and
// k1 k2 p1 p2, per frame file_path and camera-to-world transform_matrix in the OpenGL convention,
// ply_file_path) and points3D.ply. Pixel coordinates follow each tool (centre of the top-left
// pixel at (0.5, 0.5)); scal3r's own are OpenCV's.
//
// Everything is written into `out.partial` and renamed to `out` at the end, so an interrupted
// export never looks complete.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "scal3r/io/colmap_model.h"

namespace scal3r {

enum class ExportFormat { kColmap, kNerfstudio };
// "colmap" / "nerfstudio"; throws scal3r::Error naming other values.
ExportFormat ExportFormatFromString(const std::string& name);
std::string ToString(ExportFormat format);

struct ExportOptions {
  std::filesystem::path run_dir;
  std::filesystem::path images;  // the run's input frames (file names as in cameras.json)
  std::filesystem::path out;
  ExportFormat format = ExportFormat::kColmap;
  bool keyframes_only = false;     // --frames keyframes
  bool per_frame_cameras = false;  // one camera per image (its own estimate) instead of one shared
  double voxel_size = -1;          // < 0: auto (1/512 of the cloud's 1st-99th percentile box diagonal); 0: off
  bool symlink_images = false;     // link the frames instead of copying them
  bool overwrite = false;          // replace an existing, non-empty `out`

  bool Check() const;
};

struct ExportSummary {
  int64_t images = 0;
  int64_t cameras = 0;
  int64_t points = 0;
  double voxel_size = 0;
  // COLMAP: the 2-D observations of the points' tracks (a point seen by a keyframe pixel the run
  // recorded in points.ply) and their mean reprojection error in pixels.
  int64_t observations = 0;
  double mean_reprojection_error = 0;
};

// Throws scal3r::Error (nothing left at `out`) for a run folder without trajectory.tum,
// cameras.json or points.ply, a trajectory whose length or timestamps differ from cameras.json,
// a frame missing from `images` or of another size than the run saw, and an existing `out`
// without `overwrite`.
ExportSummary ExportRun(const ExportOptions& options);

// The COLMAP model of a run (what ExportRun writes under sparse/0), for tests and other writers.
ColmapModel BuildColmapModel(const ExportOptions& options, ExportSummary* summary = nullptr);

}  // namespace scal3r
