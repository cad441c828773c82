// Tests: tiny datasets written in the real layouts of io/benchmark_datasets.h (images, binary
// Sintel .cam, vKITTI .npz, ScanNet rows with inf, 7-Scenes depth PNGs), with a known trajectory.
#pragma once

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/benchmark_datasets.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"

namespace scal3r {
namespace testing {

// Camera-to-world pose i of a gentle forward arc (sequence `seed` shifts it).
inline Eigen::Matrix4d MiniDatasetPose(int i, int seed = 0) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  const double yaw = 0.05 * i + 0.1 * seed;
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(0.1 * std::sin(0.3 * i) + seed, 0.02 * i, 0.25 * i);
  return m;
}

// A w x h BGR frame of a smooth pattern that moves with i.
inline cv::Mat MiniDatasetImage(int i, int w, int h) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((x * 3 + i * 5) % 256), static_cast<uint8_t>((y * 4 + i * 3) % 256),
                                        static_cast<uint8_t>(128 + 100 * std::sin((x + y + i * 4) / 9.0)));
    }
  }
  return m;
}

inline std::string Numbered(const char* format, int i) {
  char name[64];
  std::snprintf(name, sizeof(name), format, i);
  return name;
}

inline std::string MatrixRow(const Eigen::Matrix4d& m, int rows) {
  std::string line;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < 4; ++c) line += (line.empty() ? "" : " ") + FormatDouble(m(r, c));
  }
  return line + "\n";
}

// Writes sequence `name` of `dataset` under `root` with `frames` frames of w x h. For 7-Scenes the
// scene's TestSplit.txt gets the sequence appended (name "<scene>/seq-NN"), the frames are 640 x 480
// whatever w and h, and the depth map of every frame is a fronto-parallel plane at 2 m.
inline void WriteMiniSequence(BenchmarkDataset dataset, const std::filesystem::path& root, const std::string& name,
                              int frames, int seed = 0, int w = 96, int h = 64) {
  namespace fs = std::filesystem;
  Trajectory gt;
  for (int i = 0; i < frames; ++i) {
    gt.world_from_cam.push_back(MiniDatasetPose(i, seed));
    gt.timestamps_s.push_back(1000.0 + 0.1 * i);
  }
  switch (dataset) {
    case BenchmarkDataset::kKitti: {
      const fs::path images = root / "sequences" / name / "image_2";
      fs::create_directories(images);
      fs::create_directories(root / "poses");
      std::string poses;
      for (int i = 0; i < frames; ++i) {
        cv::imwrite((images / Numbered("%06d.png", i)).string(), MiniDatasetImage(i + seed, w, h));
        poses += MatrixRow(gt.world_from_cam[static_cast<size_t>(i)], 3);
      }
      WriteFileAtomically(root / "poses" / (name + ".txt"), poses);
      break;
    }
    case BenchmarkDataset::kVkitti: {
      const fs::path dir = root / name / "clone" / "Camera_0";
      fs::create_directories(dir);
      for (int i = 0; i < frames; ++i) {
        const std::string stem = Numbered("%05d", i);
        cv::imwrite((dir / (stem + "_rgb.jpg")).string(), MiniDatasetImage(i + seed, w, h));
        // A depth image beside the frames, as the processed layout has: not a frame.
        cv::imwrite((dir / (stem + "_depth.png")).string(), cv::Mat(h, w, CV_16UC1, cv::Scalar(1000)));
        const Eigen::Matrix4d& m = gt.world_from_cam[static_cast<size_t>(i)];
        std::vector<double> pose, k = {100, 0, w / 2.0, 0, 100, h / 2.0, 0, 0, 1};
        for (int r = 0; r < 4; ++r) {
          for (int c = 0; c < 4; ++c) pose.push_back(m(r, c));
        }
        WriteNpz(dir / (stem + "_cam.npz"),
                 {{"camera_pose", FormatNpy({4, 4}, pose, true)}, {"camera_intrinsics", FormatNpy({3, 3}, k, false)}});
      }
      break;
    }
    case BenchmarkDataset::kSintel: {
      const fs::path images = root / "training" / "final" / name;
      const fs::path cams = root / "training" / "camdata_left" / name;
      fs::create_directories(images);
      fs::create_directories(cams);
      Eigen::Matrix3d k;
      k << 1120, 0, 511.5, 0, 1120, 217.5, 0, 0, 1;
      for (int i = 0; i < frames; ++i) {
        cv::imwrite((images / Numbered("frame_%04d.png", i + 1)).string(), MiniDatasetImage(i + seed, w, h));
        WriteFileAtomically(cams / Numbered("frame_%04d.cam", i + 1),
                            FormatSintelCam(gt.world_from_cam[static_cast<size_t>(i)], k));
      }
      break;
    }
    case BenchmarkDataset::kTum: {
      const fs::path images = root / name / "rgb_90";
      fs::create_directories(images);
      for (int i = 0; i < frames; ++i) {
        // TUM names frames by their timestamp with six decimals (so that they sort in time).
        char stamp[64];
        std::snprintf(stamp, sizeof(stamp), "%.6f.png", gt.timestamps_s[static_cast<size_t>(i)]);
        cv::imwrite((images / stamp).string(),
                    MiniDatasetImage(i + seed, w, h));
      }
      WriteTumTrajectory(root / name / "groundtruth_90.txt", gt);
      break;
    }
    case BenchmarkDataset::kScannet: {
      const fs::path images = root / name / "color_90";
      fs::create_directories(images);
      std::string rows;
      for (int i = 0; i < frames; ++i) {
        cv::imwrite((images / Numbered("%d.jpg", i * 10)).string(), MiniDatasetImage(i + seed, w, h));
        // The second frame's pose is unknown (ScanNet writes -inf), so it is dropped.
        rows += i == 1 ? std::string("-inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf -inf 0 0 0 1\n")
                       : MatrixRow(gt.world_from_cam[static_cast<size_t>(i)], 4);
      }
      WriteFileAtomically(root / name / "pose_90.txt", rows);
      break;
    }
    case BenchmarkDataset::kSevenScenes: {
      const fs::path dir = root / name;
      fs::create_directories(dir);
      const std::string scene = fs::path(name).parent_path().string();
      const std::string seq = fs::path(name).filename().string();  // seq-NN
      std::ofstream(root / scene / "TestSplit.txt", std::ios::app) << "sequence" << std::stoi(seq.substr(4)) << "\n";
      for (int i = 0; i < frames; ++i) {
        const std::string stem = Numbered("frame-%06d", i);
        cv::imwrite((dir / (stem + ".color.png")).string(), MiniDatasetImage(i + seed, 640, 480));
        cv::Mat depth(480, 640, CV_16UC1, cv::Scalar(2000));
        depth(cv::Rect(0, 0, 8, 8)).setTo(65535);  // invalid corner
        cv::imwrite((dir / (stem + ".depth.proj.png")).string(), depth);
        WriteFileAtomically(dir / (stem + ".pose.txt"), FormatSevenScenesPose(gt.world_from_cam[static_cast<size_t>(i)]));
      }
      break;
    }
  }
}

}  // namespace testing
}  // namespace scal3r
