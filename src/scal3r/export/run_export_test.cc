#include "scal3r/export/run_export.h"

#include <cstdio>
#include <fstream>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/io/image_preprocess.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

constexpr int kWidth = 320, kHeight = 240;
const PinholeIntrinsics kTrue{210.0, 205.0, 161.25, 118.5};  // OpenCV convention

// A run folder as `scal3r run` leaves it: 6 frames circling a cloud of 500 points, cameras.json
// with the true intrinsics, frames 0, 2, 5 keyframes, and the frames themselves.
struct FakeRun {
  std::filesystem::path dir, run, frames;
  Trajectory trajectory;
  std::vector<ColoredPoint> cloud;
};

FakeRun MakeRun(const std::string& name) {
  FakeRun r;
  r.dir = testing::MakeTempDir(name);
  r.run = r.dir / "run";
  r.frames = r.dir / "frames";
  std::filesystem::create_directories(r.run);
  std::filesystem::create_directories(r.frames);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  RunCameras cameras;
  cameras.source = "weiszfeld";
  cameras.network_width = 128;
  cameras.network_height = 96;
  for (int i = 0; i < 6; ++i) {
    const double a = 0.3 * i;
    const Eigen::Matrix3d R =
        (Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(0.1 * u(rng), Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = R;
    T.topRightCorner<3, 1>() = Eigen::Vector3d(u(rng), 0.2 * u(rng), u(rng)) - R * Eigen::Vector3d(0, 0, 4);
    r.trajectory.timestamps_s.push_back(100.0 + i / 30.0);
    r.trajectory.world_from_cam.push_back(T);
    RunFrameCamera f;
    f.index = 2 * i;
    f.name = "frame_" + std::to_string(2 * i) + ".png";
    f.timestamp = r.trajectory.timestamps_s.back();
    f.keyframe = i == 0 || i == 2 || i == 5;
    f.width = kWidth;
    f.height = kHeight;
    f.network = {84.0, 84.0, 64, 48};
    f.original = {kTrue.fx + i, kTrue.fy + i, kTrue.cx, kTrue.cy};  // per frame: a little off
    cameras.frames.push_back(f);
    RgbImage image;
    image.width = kWidth;
    image.height = kHeight;
    image.pixels.assign(static_cast<size_t>(kWidth) * kHeight * 3, static_cast<uint8_t>(20 * i));
    WriteImageRgb(r.frames / f.name, image);
  }
  ComputeMedianIntrinsics(&cameras);
  cameras.median_original = kTrue;  // what the shared camera uses
  WriteRunCameras(r.run / "cameras.json", cameras);
  WriteTumTrajectory(r.run / "trajectory.tum", r.trajectory);
  // Each point seen by row 0, 1 (not a keyframe) or 2, at its pixel through that row's own
  // (original) intrinsics.
  for (int i = 0; i < 500; ++i) {
    ColoredPoint p;
    p.position = Eigen::Vector3f(u(rng), u(rng), u(rng));
    p.r = static_cast<uint8_t>(i % 256);
    p.g = 10;
    p.b = 200;
    p.frame = i % 3;
    const PinholeIntrinsics& k = cameras.frames[static_cast<size_t>(p.frame)].original;
    const Eigen::Vector3d xc =
        r.trajectory.world_from_cam[static_cast<size_t>(p.frame)].inverse().topLeftCorner<3, 4>() *
        p.position.cast<double>().homogeneous();
    p.u = static_cast<float>(k.fx * xc.x() / xc.z() + k.cx);
    p.v = static_cast<float>(k.fy * xc.y() / xc.z() + k.cy);
    r.cloud.push_back(p);
  }
  WritePly(r.run / "points.ply", r.cloud);
  return r;
}

ExportOptions Options(const FakeRun& r, ExportFormat format, const std::string& out) {
  ExportOptions o;
  o.run_dir = r.run;
  o.images = r.frames;
  o.out = r.dir / out;
  o.format = format;
  o.voxel_size = 0;
  return o;
}

TEST(RunExport, ColmapModelHoldsThePosesOfTheTrajectoryAndTheIntrinsicsInColmapPixels) {
  const FakeRun r = MakeRun("export_colmap");
  const ExportSummary s = ExportRun(Options(r, ExportFormat::kColmap, "colmap"));
  EXPECT_EQ(s.images, 6);
  EXPECT_EQ(s.cameras, 1);
  EXPECT_EQ(s.points, 500);
  const auto sparse = r.dir / "colmap" / "sparse" / "0";
  const ColmapModel text = ReadColmapText(sparse), binary = ReadColmapBinary(sparse);
  ASSERT_EQ(text.images.size(), 6u);
  ASSERT_EQ(binary.images.size(), 6u);
  const ColmapCamera& cam = binary.cameras.at(1);
  EXPECT_EQ(cam.model, "PINHOLE");
  EXPECT_EQ(cam.width, static_cast<uint64_t>(kWidth));
  EXPECT_EQ(cam.params, (std::vector<double>{kTrue.fx, kTrue.fy, kTrue.cx + 0.5, kTrue.cy + 0.5}));
  const Trajectory tum = ReadTumTrajectory(r.run / "trajectory.tum");
  for (uint32_t id = 1; id <= 6; ++id) {
    for (const ColmapModel* m : {&text, &binary}) {
      const ColmapImage& im = m->images.at(id);
      EXPECT_EQ(im.name, "frame_" + std::to_string(2 * (id - 1)) + ".png");
      EXPECT_TRUE(std::filesystem::is_regular_file(r.dir / "colmap" / "images" / im.name));
      Eigen::Matrix4d cam_from_world = Eigen::Matrix4d::Identity();
      cam_from_world.topLeftCorner<3, 3>() =
          Eigen::Quaterniond(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]).toRotationMatrix();
      cam_from_world.topRightCorner<3, 1>() = im.tvec;
      const Eigen::Matrix4d world_from_cam = cam_from_world.inverse();
      EXPECT_LE((world_from_cam - tum.world_from_cam[id - 1]).cwiseAbs().maxCoeff(), 1e-9) << "image " << id;
    }
  }
  // Points: the cloud itself (voxel grid off), ids from 1.
  for (size_t i = 0; i < r.cloud.size(); ++i) {
    const ColmapPoint3D& p = binary.points.at(i + 1);
    EXPECT_LE((p.xyz - r.cloud[i].position.cast<double>()).norm(), 1e-7);
    EXPECT_EQ(p.r, r.cloud[i].r);
  }
  // COLMAP's pixel convention: a world point seen by the true OpenCV camera at pixel (u, v)
  // projects with the exported camera to (u + 0.5, v + 0.5).
  const Eigen::Vector3d X(0.3, -0.2, 0.1);
  const ColmapImage& im = binary.images.at(3);
  const Eigen::Vector3d x =
      Eigen::Quaterniond(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]).toRotationMatrix() * X + im.tvec;
  const Eigen::Vector3d xc = tum.world_from_cam[2].inverse().topLeftCorner<3, 4>() * X.homogeneous();
  EXPECT_NEAR(cam.params[0] * x.x() / x.z() + cam.params[2], kTrue.fx * xc.x() / xc.z() + kTrue.cx + 0.5, 1e-9);
  EXPECT_NEAR(cam.params[1] * x.y() / x.z() + cam.params[3], kTrue.fy * xc.y() / xc.z() + kTrue.cy + 0.5, 1e-9);
}

// points.ply's sources become tracks: one observation per exported image, at the recorded pixel
// in COLMAP's convention, with the reprojection error through the exported camera.
TEST(RunExport, TracksObserveEachPointWhereTheRunSawIt) {
  const FakeRun r = MakeRun("export_tracks");
  ExportOptions o = Options(r, ExportFormat::kColmap, "colmap");
  o.per_frame_cameras = true;
  ExportSummary s = ExportRun(o);
  EXPECT_EQ(s.observations, 500);
  EXPECT_LT(s.mean_reprojection_error, 1e-3);  // the per-frame cameras are the ones that saw them
  ColmapModel m = ReadColmapBinary(r.dir / "colmap" / "sparse" / "0");
  for (uint32_t id = 1; id <= 3; ++id) {
    const ColmapImage& im = m.images.at(id);  // rows 0, 1, 2
    EXPECT_EQ(im.points2d.size(), id == 1 ? 167u : 167u - (id == 3));
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      const ColmapPoint3D& p = m.points.at(static_cast<uint64_t>(im.point3d_ids[k]));
      const ColoredPoint& c = r.cloud[p.id - 1];
      EXPECT_EQ(c.frame, static_cast<int32_t>(id - 1));
      EXPECT_NEAR(im.points2d[k].x(), c.u + 0.5, 1e-4);
      EXPECT_NEAR(im.points2d[k].y(), c.v + 0.5, 1e-4);
      ASSERT_EQ(p.track.size(), 1u);
      EXPECT_EQ(p.track[0].image_id, id);
      EXPECT_EQ(p.track[0].point2d_idx, k);
      EXPECT_LT(p.error, 1e-3);
    }
  }
  EXPECT_TRUE(m.images.at(4).points2d.empty());
  // Keyframes only (rows 0, 2, 5): row 1's points keep no track (error -1).
  o.keyframes_only = true;
  o.out = r.dir / "colmap_kf";
  s = ExportRun(o);
  EXPECT_EQ(s.observations, 167 + 166);
  m = ReadColmapText(r.dir / "colmap_kf" / "sparse" / "0");
  EXPECT_TRUE(m.points.at(2).track.empty());  // cloud[1], row 1
  EXPECT_EQ(m.points.at(2).error, -1);
  EXPECT_EQ(m.points.at(3).track.at(0).image_id, 2u);  // cloud[2], row 2 = the second keyframe
  // The shared camera (the median, kTrue) is not row 2's (fx + 2): an honest, non-zero error.
  o.keyframes_only = false;
  o.per_frame_cameras = false;
  o.out = r.dir / "colmap_shared";
  s = ExportRun(o);
  EXPECT_GT(s.mean_reprojection_error, 1e-3);
  EXPECT_LT(s.mean_reprojection_error, 2.0);
  // Voxels of 100 around a cloud in [-1, 1]^3: one point per octant, each seen once by each of
  // rows 0, 1, 2 (the first of its points there).
  o.voxel_size = 100;
  o.out = r.dir / "colmap_voxel";
  s = ExportRun(o);
  EXPECT_EQ(s.points, 8);
  EXPECT_EQ(s.observations, 24);
  m = ReadColmapBinary(r.dir / "colmap_voxel" / "sparse" / "0");
  for (const auto& [id, p] : m.points) {
    ASSERT_EQ(p.track.size(), 3u);
    EXPECT_GT(p.error, 5.0);  // an octant's mean is not where its first points were seen
  }
}

TEST(RunExport, DebianColmapAcceptsTheExportAndItsConversionReadsBackEqual) {
  int rc = 0;
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed (scripts/install-deps.sh installs Debian's colmap)";
  const FakeRun r = MakeRun("export_colmap_tool");
  ExportOptions o = Options(r, ExportFormat::kColmap, "colmap");
  o.per_frame_cameras = true;
  ExportRun(o);
  const auto sparse = r.dir / "colmap" / "sparse" / "0";
  std::string out = testing::RunColmap("model_analyzer --path " + sparse.string(), &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("Cameras: 6"), std::string::npos) << out;
  EXPECT_NE(out.find("Registered images: 6"), std::string::npos) << out;
  EXPECT_NE(out.find("Points: 500"), std::string::npos) << out;
  EXPECT_NE(out.find("Observations: 500"), std::string::npos) << out;
  EXPECT_NE(out.find("Mean track length: 1"), std::string::npos) << out;
  std::filesystem::create_directories(r.dir / "converted");
  out = testing::RunColmap("model_converter --input_path " + sparse.string() + " --output_path " +
                       (r.dir / "converted").string() + " --output_type BIN",
                   &rc);
  ASSERT_EQ(rc, 0) << out;
  const ColmapModel ours = ReadColmapBinary(sparse), theirs = ReadColmapBinary(r.dir / "converted");
  ASSERT_EQ(theirs.images.size(), ours.images.size());
  for (const auto& [id, im] : ours.images) {
    EXPECT_EQ(theirs.images.at(id).name, im.name);
    EXPECT_LE((theirs.images.at(id).qvec - im.qvec).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_EQ(theirs.images.at(id).tvec, im.tvec);
    EXPECT_EQ(theirs.cameras.at(im.camera_id).params, ours.cameras.at(im.camera_id).params);
  }
  ASSERT_EQ(theirs.points.size(), ours.points.size());
  for (const auto& [id, p] : ours.points) {
    EXPECT_EQ(theirs.points.at(id).xyz, p.xyz);
    ASSERT_EQ(theirs.points.at(id).track.size(), p.track.size());
    EXPECT_EQ(theirs.points.at(id).track[0].image_id, p.track[0].image_id);
    EXPECT_EQ(theirs.points.at(id).track[0].point2d_idx, p.track[0].point2d_idx);
  }
  for (const auto& [id, im] : ours.images) {
    EXPECT_EQ(theirs.images.at(id).points2d, im.points2d);
    EXPECT_EQ(theirs.images.at(id).point3d_ids, im.point3d_ids);
  }
}

// nerfstudio's ray for pixel (i, j): origin c2w[:3, 3], direction c2w[:3, :3] ((i + 0.5 - cx) / fx,
// -(j + 0.5 - cy) / fy, -1) (cameras.py / rays in the OpenGL convention). A world point the true
// OpenCV camera sees at pixel (i, j) must lie on that ray.
TEST(RunExport, NerfstudioRaysThroughAPixelHitThePointsThatProjectThere) {
  const FakeRun r = MakeRun("export_nerfstudio");
  ExportOptions o = Options(r, ExportFormat::kNerfstudio, "ns");
  o.keyframes_only = true;
  const ExportSummary s = ExportRun(o);
  EXPECT_EQ(s.images, 3);
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(r.dir / "ns" / "transforms.json"));
  EXPECT_EQ(j["camera_model"], "OPENCV");
  EXPECT_EQ(j["w"], kWidth);
  EXPECT_EQ(j["h"], kHeight);
  EXPECT_EQ(j["ply_file_path"], "points3D.ply");
  EXPECT_EQ(ReadPly(r.dir / "ns" / "points3D.ply").size(), 500u);
  ASSERT_EQ(j["frames"].size(), 3u);
  const std::vector<int> keyframes = {0, 2, 5};
  const double fx = j["fl_x"], fy = j["fl_y"], cx = j["cx"], cy = j["cy"];
  for (size_t n = 0; n < 3; ++n) {
    const auto& f = j["frames"][n];
    EXPECT_EQ(f["file_path"], "images/frame_" + std::to_string(2 * keyframes[n]) + ".png");
    EXPECT_TRUE(std::filesystem::is_regular_file(r.dir / "ns" / f["file_path"].get<std::string>()));
    Eigen::Matrix4d c2w;
    for (int a = 0; a < 4; ++a) {
      for (int b = 0; b < 4; ++b) c2w(a, b) = f["transform_matrix"][a][b];
    }
    const Eigen::Matrix4d& cv_c2w = r.trajectory.world_from_cam[keyframes[n]];
    for (const Eigen::Vector3d& X : {Eigen::Vector3d(0.3, -0.2, 0.1), Eigen::Vector3d(-0.5, 0.4, 0.6)}) {
      const Eigen::Vector3d xc = cv_c2w.inverse().topLeftCorner<3, 4>() * X.homogeneous();
      const double i = kTrue.fx * xc.x() / xc.z() + kTrue.cx, jj = kTrue.fy * xc.y() / xc.z() + kTrue.cy;
      const Eigen::Vector3d dir_cam((i + 0.5 - cx) / fx, -(jj + 0.5 - cy) / fy, -1.0);
      const Eigen::Vector3d dir = c2w.topLeftCorner<3, 3>() * dir_cam;
      const Eigen::Vector3d to_point = X - c2w.topRightCorner<3, 1>();
      EXPECT_LE(dir.normalized().cross(to_point.normalized()).norm(), 1e-9) << "frame " << n;
      EXPECT_GT(dir.dot(to_point), 0.0) << "the point is in front";
    }
  }
}

TEST(RunExport, VoxelGridAveragesPointsAndAutoSizeFollowsTheCloud) {
  const FakeRun r = MakeRun("export_voxel");
  ExportOptions o = Options(r, ExportFormat::kColmap, "coarse");
  o.voxel_size = 1.0;  // the cloud spans [-1, 1]^3: 8 cells
  ExportSummary s = ExportRun(o);
  EXPECT_EQ(s.points, 8);
  const ColmapModel m = ReadColmapBinary(r.dir / "coarse" / "sparse" / "0");
  for (const auto& [id, p] : m.points) EXPECT_LE(p.xyz.cwiseAbs().maxCoeff(), 1.0);
  o.out = r.dir / "auto";
  o.voxel_size = -1;
  s = ExportRun(o);
  EXPECT_NEAR(s.voxel_size, std::sqrt(12.0) / 512.0, 0.2 * std::sqrt(12.0) / 512.0);
  EXPECT_EQ(s.points, 500);  // random points are far apart at that size
}

std::string ErrorOf(const ExportOptions& o) {
  try {
    ExportRun(o);
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

// Frames of two sizes (a run of such a folder): one shared camera cannot describe them, in
// either format; per-frame cameras can.
TEST(RunExport, FramesOfTwoSizesNeedPerFrameCameras) {
  const FakeRun r = MakeRun("export_sizes");
  RunCameras cameras = ReadRunCameras(r.run / "cameras.json");
  cameras.frames[3].width = 160;
  cameras.frames[3].height = 120;
  WriteRunCameras(r.run / "cameras.json", cameras);
  RgbImage half;
  half.width = 160;
  half.height = 120;
  half.pixels.assign(160 * 120 * 3, 0);
  WriteImageRgb(r.frames / cameras.frames[3].name, half);
  for (const ExportFormat format : {ExportFormat::kColmap, ExportFormat::kNerfstudio}) {
    ExportOptions o = Options(r, format, ToString(format));
    const std::string e = ErrorOf(o);
    EXPECT_NE(e.find("frame_6.png: 160x120 differs from the first frame's 320x240 (use per-frame cameras)"),
              std::string::npos)
        << e;
    EXPECT_FALSE(std::filesystem::exists(o.out));
    o.per_frame_cameras = true;
    EXPECT_EQ(ExportRun(o).images, 6);
  }
  const nlohmann::json ns = nlohmann::json::parse(ReadFileToString(r.dir / "nerfstudio" / "transforms.json"));
  EXPECT_EQ(ns["frames"][3]["w"], 160);
  EXPECT_EQ(ns["frames"][0]["w"], 320);
}

TEST(RunExport, BadInputIsNamedAndLeavesNothingThatLooksComplete) {
  const FakeRun r = MakeRun("export_bad");
  ExportOptions o = Options(r, ExportFormat::kColmap, "out");
  // A frame of another size.
  RgbImage small;
  small.width = 32;
  small.height = 24;
  small.pixels.assign(32 * 24 * 3, 0);
  WriteImageRgb(r.frames / "frame_2.png", small);
  std::string e = ErrorOf(o);
  EXPECT_NE(e.find("frame_2.png: 32x24, but the run read it as 320x240"), std::string::npos) << e;
  EXPECT_FALSE(std::filesystem::exists(o.out));
  EXPECT_FALSE(std::filesystem::exists(r.dir / "out.partial"));
  // A missing frame.
  std::filesystem::remove(r.frames / "frame_2.png");
  e = ErrorOf(o);
  EXPECT_NE(e.find("frame_2.png: frame 2 of the run is missing"), std::string::npos) << e;
  // A trajectory of another length.
  o.keyframes_only = true;  // frame 2 is no keyframe
  Trajectory shorter = r.trajectory;
  shorter.timestamps_s.pop_back();
  shorter.world_from_cam.pop_back();
  WriteTumTrajectory(r.run / "trajectory.tum", shorter);
  e = ErrorOf(o);
  EXPECT_NE(e.find("5 poses, but cameras.json lists 6 frames"), std::string::npos) << e;
  // No trajectory at all.
  std::filesystem::remove(r.run / "trajectory.tum");
  e = ErrorOf(o);
  EXPECT_NE(e.find("trajectory.tum: not found"), std::string::npos) << e;
  WriteTumTrajectory(r.run / "trajectory.tum", r.trajectory);
  // An existing, non-empty output folder is kept unless overwrite.
  std::filesystem::create_directories(o.out);
  WriteFileAtomically(o.out / "mine.txt", "keep me");
  e = ErrorOf(o);
  EXPECT_NE(e.find("exists and is not empty (pass --overwrite"), std::string::npos) << e;
  EXPECT_EQ(ReadFileToString(o.out / "mine.txt"), "keep me");
  o.overwrite = true;
  EXPECT_EQ(ExportRun(o).images, 3);
  EXPECT_FALSE(std::filesystem::exists(o.out / "mine.txt"));
  // An output folder that holds the run or the frames is refused (it would be replaced).
  ExportOptions inside = o;
  inside.out = r.dir;
  e = ErrorOf(inside);
  EXPECT_NE(e.find("would contain the run folder or the frames"), std::string::npos) << e;
  EXPECT_TRUE(std::filesystem::is_regular_file(r.run / "trajectory.tum"));
  inside.out = r.frames;
  EXPECT_NE(ErrorOf(inside).find("would contain"), std::string::npos);
  // cameras.json missing: named.
  std::filesystem::remove(r.run / "cameras.json");
  e = ErrorOf(o);
  EXPECT_NE(e.find("cameras.json: not found"), std::string::npos) << e;
}

TEST(RunExport, SymlinkedFramesAndADistortedCalibrationGiveOpenCvCameras) {
  FakeRun r = MakeRun("export_calib");
  RunCameras cameras = ReadRunCameras(r.run / "cameras.json");
  CameraCalibration calib;
  calib.width = kWidth;
  calib.height = kHeight;
  calib.intrinsics = {300, 301, 160, 120};
  calib.distortion = {0.1, -0.05, 0.001, 0.002};
  cameras.calibration = calib;
  cameras.source = "calibration";
  WriteRunCameras(r.run / "cameras.json", cameras);
  ExportOptions o = Options(r, ExportFormat::kColmap, "colmap");
  o.symlink_images = true;
  ExportRun(o);
  EXPECT_TRUE(std::filesystem::is_symlink(r.dir / "colmap" / "images" / "frame_0.png"));
  const ColmapModel m = ReadColmapText(r.dir / "colmap" / "sparse" / "0");
  EXPECT_EQ(m.cameras.at(1).model, "OPENCV");
  EXPECT_EQ(m.cameras.at(1).params, (std::vector<double>{300, 301, 160.5, 120.5, 0.1, -0.05, 0.001, 0.002}));
  o.format = ExportFormat::kNerfstudio;
  o.out = r.dir / "ns";
  ExportRun(o);
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(r.dir / "ns" / "transforms.json"));
  EXPECT_EQ(j["fl_x"], 300.0);
  EXPECT_EQ(j["cx"], 160.5);
  EXPECT_EQ(j["k1"], 0.1);
  EXPECT_EQ(j["p2"], 0.002);
}

}  // namespace
}  // namespace scal3r
