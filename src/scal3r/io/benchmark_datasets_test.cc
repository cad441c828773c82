// The benchmark datasets' readers on tiny sequences written in each real layout by the test.
#include "scal3r/io/benchmark_datasets.h"

#include <cstring>
#include <functional>

#include <gtest/gtest.h>

#include "scal3r/io/benchmark_datasets_testing.h"
#include "scal3r/io/npy.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Positions of t, mean-centred.
Eigen::Matrix3Xd Centred(const Trajectory& t) {
  Eigen::Matrix3Xd p = t.Positions();
  return p.colwise() - p.rowwise().mean();
}

void ExpectPosesOfMiniSequence(const BenchmarkSequence& s, const std::vector<int>& frames, bool centred) {
  ASSERT_EQ(s.ground_truth.size(), frames.size());
  Trajectory expected;
  for (const int i : frames) expected.world_from_cam.push_back(testing::MiniDatasetPose(i));
  for (size_t k = 0; k < frames.size(); ++k) {
    const Eigen::Matrix3d got_r = s.ground_truth.world_from_cam[k].topLeftCorner<3, 3>();
    const Eigen::Matrix3d expected_r = expected.world_from_cam[k].topLeftCorner<3, 3>();
    EXPECT_LT((got_r - expected_r).cwiseAbs().maxCoeff(), 1e-6) << k;
  }
  const Eigen::Matrix3Xd got = centred ? s.ground_truth.Positions() : Centred(s.ground_truth);
  EXPECT_LT((got - Centred(expected)).cwiseAbs().maxCoeff(), 1e-6);
  if (centred) {
    EXPECT_LT(s.ground_truth.Positions().rowwise().mean().norm(), 1e-9);
  }
}

TEST(BenchmarkDatasets, Names) {
  for (const char* n : {"kitti", "vkitti", "sintel", "tum", "scannet", "7scenes"}) {
    EXPECT_EQ(ToString(BenchmarkDatasetFromString(n)), n);
  }
  EXPECT_NE(ErrorOf([] { BenchmarkDatasetFromString("eth3d"); }).find("unknown dataset 'eth3d'"), std::string::npos);
}

TEST(BenchmarkDatasets, Kitti) {
  const fs::path root = testing::MakeTempDir("bench_kitti");
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "05", 6);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "00", 5);
  testing::WriteMiniSequence(BenchmarkDataset::kKitti, root, "11", 5);  // not one of 00-10
  EXPECT_EQ(ListBenchmarkSequences(BenchmarkDataset::kKitti, root), (std::vector<std::string>{"00", "05"}));
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kKitti, root, "05");
  ASSERT_EQ(s.frames.size(), 6u);
  EXPECT_EQ(s.frames[2].filename(), "000002.png");
  ExpectPosesOfMiniSequence(s, {0, 1, 2, 3, 4, 5}, false);
  EXPECT_EQ(s.frame_stamps, (std::vector<double>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(s.ground_truth.timestamps_s, s.frame_stamps);
  // Stride and frame limit.
  BenchmarkSequenceOptions o;
  o.stride = 2;
  o.max_frames = 2;
  const BenchmarkSequence t = LoadBenchmarkSequence(BenchmarkDataset::kKitti, root, "05", o);
  ASSERT_EQ(t.frames.size(), 2u);
  EXPECT_EQ(t.frames[1].filename(), "000002.png");
  ExpectPosesOfMiniSequence(t, {0, 2}, false);
  // A line missing from the ground truth; the ground truth missing.
  std::string poses = ReadFileToString(root / "poses" / "05.txt");
  WriteFileAtomically(root / "poses" / "05.txt", poses.substr(0, poses.rfind('\n', poses.size() - 2) + 1));
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kKitti, root, "05"); })
                .find("05.txt: 5 ground-truth poses for 6 frames"),
            std::string::npos);
  fs::remove(root / "poses" / "00.txt");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kKitti, root, "00"); })
                .find("poses/00.txt: KITTI ground truth (poses/00.txt) not found"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kKitti, root, "07"); }).find("image_2) not found"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { ListBenchmarkSequences(BenchmarkDataset::kKitti, root / "nope"); })
                .find("nope: dataset root not found"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { ListBenchmarkSequences(BenchmarkDataset::kTum, root); }).find("no tum sequence"),
            std::string::npos);
}

TEST(BenchmarkDatasets, VkittiNpz) {
  const fs::path root = testing::MakeTempDir("bench_vkitti");
  testing::WriteMiniSequence(BenchmarkDataset::kVkitti, root, "Scene02", 4);
  testing::WriteMiniSequence(BenchmarkDataset::kVkitti, root, "Scene01", 3);
  EXPECT_EQ(ListBenchmarkSequences(BenchmarkDataset::kVkitti, root), (std::vector<std::string>{"Scene01", "Scene02"}));
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kVkitti, root, "Scene02");
  ASSERT_EQ(s.frames.size(), 4u);  // the *_depth.png beside them are not frames
  EXPECT_EQ(s.frames[3].filename(), "00003_rgb.jpg");
  ExpectPosesOfMiniSequence(s, {0, 1, 2, 3}, true);
  // The .npz as numpy writes it: both arrays read back (float64 and float32).
  const auto npz = ReadNpz(root / "Scene02" / "clone" / "Camera_0" / "00001_cam.npz");
  ASSERT_EQ(npz.size(), 2u);
  EXPECT_EQ(npz.at("camera_intrinsics").shape, (std::vector<int64_t>{3, 3}));
  EXPECT_FLOAT_EQ(npz.at("camera_intrinsics").values[2], 48.0f);
  fs::remove(root / "Scene02" / "clone" / "Camera_0" / "00002_cam.npz");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kVkitti, root, "Scene02"); })
                .find("00002_cam.npz: vKITTI 2 ground truth of 00002_rgb.jpg not found"),
            std::string::npos);
  WriteNpz(root / "Scene02" / "clone" / "Camera_0" / "00002_cam.npz", {{"pose", FormatNpy({1}, {1.0}, false)}});
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kVkitti, root, "Scene02"); })
                .find("no array 'camera_pose'"),
            std::string::npos);
}

TEST(BenchmarkDatasets, SintelCam) {
  const fs::path root = testing::MakeTempDir("bench_sintel");
  testing::WriteMiniSequence(BenchmarkDataset::kSintel, root, "market_2", 4);
  testing::WriteMiniSequence(BenchmarkDataset::kSintel, root, "alley_2", 3);
  testing::WriteMiniSequence(BenchmarkDataset::kSintel, root, "bamboo_1", 3);  // not in the protocol
  EXPECT_EQ(ListBenchmarkSequences(BenchmarkDataset::kSintel, root), (std::vector<std::string>{"alley_2", "market_2"}));
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kSintel, root, "market_2");
  ExpectPosesOfMiniSequence(s, {0, 1, 2, 3}, true);
  // The binary layout: the tag, 9 intrinsics, world-to-camera.
  const fs::path cam = root / "training" / "camdata_left" / "market_2" / "frame_0002.cam";
  const std::string bytes = ReadFileToString(cam);
  ASSERT_EQ(bytes.size(), 4u + 72u + 96u);
  Eigen::Matrix3d k;
  const Eigen::Matrix4d c2w = ReadSintelCam(cam, &k);
  EXPECT_DOUBLE_EQ(k(0, 0), 1120.0);
  EXPECT_DOUBLE_EQ(k(1, 2), 217.5);
  double w2c[12];
  std::memcpy(w2c, bytes.data() + 76, sizeof(w2c));
  const Eigen::Matrix4d expected = testing::MiniDatasetPose(1);
  EXPECT_TRUE(c2w.isApprox(expected, 1e-12));
  EXPECT_NEAR(w2c[3], -(expected.topLeftCorner<3, 3>().transpose() * expected.topRightCorner<3, 1>())(0), 1e-12);
  WriteFileAtomically(cam, bytes.substr(0, 50));
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kSintel, root, "market_2"); })
                .find("frame_0002.cam: 50 bytes"),
            std::string::npos);
  std::string bad = bytes;
  bad[0] ^= 0x40;
  WriteFileAtomically(cam, bad);
  EXPECT_NE(ErrorOf([&] { ReadSintelCam(cam); }).find("not a Sintel .cam file"), std::string::npos);
  fs::remove(cam);
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kSintel, root, "market_2"); })
                .find("3 ground-truth poses for 4 frames"),
            std::string::npos);
}

TEST(BenchmarkDatasets, TumStamps) {
  const fs::path root = testing::MakeTempDir("bench_tum");
  testing::WriteMiniSequence(BenchmarkDataset::kTum, root, "rgbd_dataset_freiburg3_walking_xyz", 5);
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kTum, root, "rgbd_dataset_freiburg3_walking_xyz");
  ASSERT_EQ(s.frame_stamps.size(), 5u);
  EXPECT_DOUBLE_EQ(s.frame_stamps[3], 1000.3);
  EXPECT_EQ(s.ground_truth.timestamps_s, s.frame_stamps);
  ExpectPosesOfMiniSequence(s, {0, 1, 2, 3, 4}, false);
  // A frame more than poses; then a frame not named by its timestamp.
  const fs::path images = root / "rgbd_dataset_freiburg3_walking_xyz" / "rgb_90";
  cv::imwrite((images / "frame.png").string(), testing::MiniDatasetImage(0, 8, 8));
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kTum, root, "rgbd_dataset_freiburg3_walking_xyz"); })
                .find("5 ground-truth poses for 6 frames"),
            std::string::npos);
  fs::remove(images / "1000.400000.png");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kTum, root, "rgbd_dataset_freiburg3_walking_xyz"); })
                .find("frame.png: a TUM frame is named by its timestamp (got 'frame')"),
            std::string::npos);
}

TEST(BenchmarkDatasets, ScannetDropsInfRows) {
  const fs::path root = testing::MakeTempDir("bench_scannet");
  testing::WriteMiniSequence(BenchmarkDataset::kScannet, root, "scene0707_00", 5);
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kScannet, root, "scene0707_00");
  ASSERT_EQ(s.frames.size(), 4u);
  // Sorted by name ("0.jpg", "10.jpg", "20.jpg", ...); the row with inf (frame 10.jpg) is gone.
  EXPECT_EQ(s.frames[1].filename(), "20.jpg");
  EXPECT_EQ(s.ground_truth.timestamps_s, (std::vector<double>{0, 2, 3, 4}));
  EXPECT_EQ(s.frame_stamps, (std::vector<double>{0, 1, 2, 3}));
  ExpectPosesOfMiniSequence(s, {0, 2, 3, 4}, false);
  WriteFileAtomically(root / "scene0707_00" / "pose_90.txt", "1 0 0 0 0 1 0 0 0 0 1\n");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kScannet, root, "scene0707_00"); })
                .find("pose_90.txt: 1 ground-truth poses for 5 frames"),
            std::string::npos);
  WriteFileAtomically(root / "scene0707_00" / "pose_90.txt", std::string(5, '\n') + "1 0 x\n");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kScannet, root, "scene0707_00"); })
                .find("pose_90.txt:6: not a number: 'x'"),
            std::string::npos);
}

TEST(BenchmarkDatasets, SevenScenes) {
  const fs::path root = testing::MakeTempDir("bench_7scenes");
  testing::WriteMiniSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-03", 3);
  testing::WriteMiniSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-05", 2);
  testing::WriteMiniSequence(BenchmarkDataset::kSevenScenes, root, "fire/seq-04", 2);
  EXPECT_EQ(ListBenchmarkSequences(BenchmarkDataset::kSevenScenes, root),
            (std::vector<std::string>{"chess/seq-03", "chess/seq-05", "fire/seq-04"}));
  const BenchmarkSequence s = LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-03");
  ASSERT_EQ(s.frames.size(), 3u);
  ASSERT_EQ(s.depths.size(), 3u);
  EXPECT_EQ(s.depths[1].filename(), "frame-000001.depth.proj.png");
  EXPECT_DOUBLE_EQ(s.depth_intrinsics(0, 0), 525.0);
  EXPECT_DOUBLE_EQ(s.depth_intrinsics(1, 2), 240.0);
  ExpectPosesOfMiniSequence(s, {0, 1, 2}, false);
  int w = 0, h = 0;
  const std::vector<float> depth = ReadSevenScenesDepth(s.depths[0], &w, &h);
  ASSERT_EQ(w, 640);
  ASSERT_EQ(h, 480);
  EXPECT_FLOAT_EQ(depth[0], 0.0f);  // 65535
  EXPECT_FLOAT_EQ(depth[static_cast<size_t>(100) * 640 + 100], 2.0f);
  // CUT3R's range: > 10 m is invalid, 10 m itself is kept.
  cv::Mat far(4, 4, CV_16UC1, cv::Scalar(10001));
  far.at<uint16_t>(0, 1) = 10000;
  cv::imwrite((root / "far.png").string(), far);
  const std::vector<float> f = ReadSevenScenesDepth(root / "far.png", &w, &h);
  EXPECT_FLOAT_EQ(f[0], 0.0f);
  EXPECT_FLOAT_EQ(f[1], 10.0f);
  // Stride as CUT3R's kf_every.
  BenchmarkSequenceOptions o;
  o.stride = 2;
  EXPECT_EQ(LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-03", o).frames.size(), 2u);
  fs::remove(root / "chess" / "seq-03" / "frame-000002.pose.txt");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-03"); })
                .find("frame-000002.pose.txt: 7-Scenes pose of frame-000002.color.png not found"),
            std::string::npos);
  WriteFileAtomically(root / "chess" / "seq-03" / "frame-000002.pose.txt", "1 0 0\n");
  EXPECT_NE(ErrorOf([&] { LoadBenchmarkSequence(BenchmarkDataset::kSevenScenes, root, "chess/seq-03"); })
                .find("3 numbers (a 4x4 matrix expected)"),
            std::string::npos);
}

}  // namespace
}  // namespace scal3r
