// The evaluation datasets of the paper, each read in the layout the reference's evaluation reads
// (scal3r-cut3r.md section 6.3; CUT3R's eval/mv_recon for 7-Scenes). `root` is the dataset's own
// folder (the reference's data/<name>):
//
//   kitti    sequences/XX/image_2/*.png, poses/XX.txt (12 numbers per line, row-major 3x4
//            camera-to-world; no camera-0/camera-2 offset). Sequences 00-10.
//   vkitti   SceneNN/clone/Camera_0/*_rgb.jpg + *_cam.npz (key camera_pose, 4x4 camera-to-world),
//            positions mean-centred. Every Scene* folder.
//   sintel   training/final/<seq>/*.png, training/camdata_left/<seq>/*.cam (binary: float32 tag
//            202021.25, 9 float64 intrinsics, 12 float64 world-to-camera 3x4, inverted), positions
//            mean-centred. The reference's 14 sequences (those present).
//   tum      <seq>/rgb_90/*, <seq>/groundtruth_90.txt (TUM text); timestamps are the image stems.
//            Every sub-folder with rgb_90/.
//   scannet  <seq>/color_90/*, <seq>/pose_90.txt (rows of 12 or 16 numbers, row-major
//            camera-to-world); rows holding an inf are dropped with their frames, timestamps are the
//            surviving row indices. Every sub-folder with color_90/.
//   7scenes  <scene>/TestSplit.txt ("sequence3" lines) naming <scene>/seq-03/, whose frames are
//            frame-NNNNNN.color.png, .depth.proj.png (depth registered to the colour camera, uint16
//            millimetres; 65535 and depths outside [1e-3, 10] m are invalid) and .pose.txt (4x4
//            camera-to-world); intrinsics fx = fy = 525, cx = 320, cy = 240 (SimpleRecon's, as
//            CUT3R uses) unless an intrinsics.txt beside the frames ("fx fy cx cy width height",
//            `scal3r synth --layout 7scenes`) gives others. Sequence names are "<scene>/seq-NN".
//
// The frames of a sequence are its images sorted by file name. Every reader is strict: a missing
// folder or ground-truth file, a frame / pose count mismatch, an unreadable or malformed file is a
// scal3r::Error naming the file.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scal3r/io/trajectory.h"

namespace scal3r {

enum class BenchmarkDataset { kKitti, kVkitti, kSintel, kTum, kScannet, kSevenScenes };

// "kitti", "vkitti", "sintel", "tum", "scannet", "7scenes". Throws scal3r::Error naming the value.
BenchmarkDataset BenchmarkDatasetFromString(const std::string& name);
std::string ToString(BenchmarkDataset dataset);

struct BenchmarkSequenceOptions {
  // Every n-th frame of the sequence (the reference's pose_eval_stride; CUT3R's kf_every on 7-Scenes).
  int stride = 1;
  // At most this many frames after the stride (0: all).
  int max_frames = 0;

  bool Check() const;
};

struct BenchmarkSequence {
  std::string name;
  std::vector<std::filesystem::path> frames;  // in order
  // One pose per frame (world_from_cam), with the timestamps the reference gives the ground truth.
  Trajectory ground_truth;
  // TUM: the estimate's timestamps are the frames' file stems; else the frame positions 0, 1, ...
  // (either is replaced by the ground truth's when the counts are equal, as the reference does).
  std::vector<double> frame_stamps;
  // 7-Scenes: per frame the registered depth map, and the colour camera's intrinsics (pixels).
  std::vector<std::filesystem::path> depths;
  Eigen::Matrix3d depth_intrinsics = Eigen::Matrix3d::Identity();
};

// The sequences of `dataset` under `root`, in the reference's order (sorted names). Throws
// scal3r::Error naming root when it is missing or holds no sequence in the dataset's layout.
std::vector<std::string> ListBenchmarkSequences(BenchmarkDataset dataset, const std::filesystem::path& root);

// One sequence: frames and ground truth (images are not read). Throws scal3r::Error naming the file.
BenchmarkSequence LoadBenchmarkSequence(BenchmarkDataset dataset, const std::filesystem::path& root,
                                        const std::string& name, const BenchmarkSequenceOptions& options = {});

// A Sintel .cam file -> camera-to-world (the inverse of its world-to-camera 3x4) and intrinsics.
Eigen::Matrix4d ReadSintelCam(const std::filesystem::path& path, Eigen::Matrix3d* intrinsics = nullptr);
// The bytes of a .cam file for a camera-to-world pose (tests and synthetic data).
std::string FormatSintelCam(const Eigen::Matrix4d& world_from_cam, const Eigen::Matrix3d& intrinsics);

// The text of a 7-Scenes frame-NNNNNN.pose.txt: four rows of four tab-separated numbers.
std::string FormatSevenScenesPose(const Eigen::Matrix4d& world_from_cam);

// A 7-Scenes depth map (16-bit PNG, millimetres) in metres with CUT3R's masking: 65535 -> 0, then
// depths outside [1e-3, 10] m -> 0. Row-major [height, width].
std::vector<float> ReadSevenScenesDepth(const std::filesystem::path& path, int* width, int* height);

}  // namespace scal3r
