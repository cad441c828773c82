#include "scal3r/io/colmap_model.h"

#include <cstdio>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

ColmapModel ExampleModel() {
  ColmapModel m;
  m.cameras[1] = {1, "PINHOLE", 640, 480, {525.125, 530.0625, 320.5, 240.25}};
  m.cameras[2] = {2, "OPENCV", 320, 240, {260.1, 261.7, 160.3, 119.9, 0.01, -0.02, 0.001, -0.0005}};
  for (uint32_t id = 1; id <= 3; ++id) {
    ColmapImage im;
    im.id = id;
    const Eigen::Vector4d q(1.0, 0.1 * id, -0.05 * id, 0.02);
    im.qvec = q.normalized();
    im.tvec = Eigen::Vector3d(0.1 * id, -1.0 / 3.0, 2.0 + id);
    im.camera_id = id == 3 ? 2 : 1;
    im.name = "frame_" + std::to_string(id) + ".png";
    if (id != 2) {  // image 2 without observations: its second line stays empty
      im.points2d = {{10.5, 20.25}, {100.125, 7.0 / 3.0}};
      im.point3d_ids = {static_cast<int64_t>(id), -1};
    }
    m.images[id] = im;
  }
  for (uint64_t id = 1; id <= 4; ++id) {
    ColmapPoint3D p;
    p.id = id;
    p.xyz = Eigen::Vector3d(0.1 * id, 1.0 / (id + 2.0), -2.5 * id);
    p.r = static_cast<uint8_t>(60 * id);
    p.g = 7;
    p.b = 255;
    p.error = 0.25 * id;
    if (id == 1) p.track = {{1, 0}};
    if (id == 3) p.track = {{3, 0}};
    m.points[id] = p;
  }
  return m;
}

void ExpectEqualModels(const ColmapModel& a, const ColmapModel& b, double tol) {
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  for (const auto& [id, c] : a.cameras) {
    const ColmapCamera& d = b.cameras.at(id);
    EXPECT_EQ(c.model, d.model);
    EXPECT_EQ(c.width, d.width);
    EXPECT_EQ(c.height, d.height);
    ASSERT_EQ(c.params.size(), d.params.size());
    for (size_t k = 0; k < c.params.size(); ++k) EXPECT_NEAR(c.params[k], d.params[k], tol) << "camera " << id;
  }
  ASSERT_EQ(a.images.size(), b.images.size());
  for (const auto& [id, im] : a.images) {
    const ColmapImage& jm = b.images.at(id);
    EXPECT_EQ(im.name, jm.name);
    EXPECT_EQ(im.camera_id, jm.camera_id);
    EXPECT_LE((im.qvec - jm.qvec).cwiseAbs().maxCoeff(), tol) << "image " << id;
    EXPECT_LE((im.tvec - jm.tvec).cwiseAbs().maxCoeff(), tol) << "image " << id;
    ASSERT_EQ(im.points2d.size(), jm.points2d.size());
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      EXPECT_LE((im.points2d[k] - jm.points2d[k]).cwiseAbs().maxCoeff(), tol);
      EXPECT_EQ(im.point3d_ids[k], jm.point3d_ids[k]);
    }
  }
  ASSERT_EQ(a.points.size(), b.points.size());
  for (const auto& [id, p] : a.points) {
    const ColmapPoint3D& q = b.points.at(id);
    EXPECT_LE((p.xyz - q.xyz).cwiseAbs().maxCoeff(), tol) << "point " << id;
    EXPECT_EQ(p.r, q.r);
    EXPECT_EQ(p.g, q.g);
    EXPECT_EQ(p.b, q.b);
    EXPECT_NEAR(p.error, q.error, tol);
    ASSERT_EQ(p.track.size(), q.track.size());
    for (size_t k = 0; k < p.track.size(); ++k) {
      EXPECT_EQ(p.track[k].image_id, q.track[k].image_id);
      EXPECT_EQ(p.track[k].point2d_idx, q.track[k].point2d_idx);
    }
  }
}

TEST(ColmapModel, TextAndBinaryReadBackExactly) {
  const auto dir = testing::MakeTempDir("colmap_model");
  const ColmapModel m = ExampleModel();
  WriteColmapText(m, dir / "txt");
  WriteColmapBinary(m, dir / "bin");
  ExpectEqualModels(m, ReadColmapText(dir / "txt"), 0.0);
  ExpectEqualModels(m, ReadColmapBinary(dir / "bin"), 0.0);
  // Two lines per image, the second present even when empty.
  const std::string images = ReadFileToString(dir / "txt" / "images.txt");
  EXPECT_NE(images.find("frame_2.png\n\n3 "), std::string::npos) << images;
}

TEST(ColmapModel, NamesTheFileOfATruncatedOrMalformedModel) {
  const auto dir = testing::MakeTempDir("colmap_model_bad");
  WriteColmapBinary(ExampleModel(), dir);
  std::string data = ReadFileToString(dir / "images.bin");
  WriteFileAtomically(dir / "images.bin", data.substr(0, data.size() - 5));
  try {
    ReadColmapBinary(dir);
    FAIL() << "a truncated images.bin was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("images.bin: "), std::string::npos) << e.what();
  }
  WriteColmapText(ExampleModel(), dir);
  WriteFileAtomically(dir / "cameras.txt", "1 PINHOLE 640 480 500 500 320\n");
  EXPECT_THROW(ReadColmapText(dir), Error);
  WriteFileAtomically(dir / "cameras.txt", "1 FISHEYE 640 480 500 500 320 240\n");
  try {
    ReadColmapText(dir);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("FISHEYE"), std::string::npos) << e.what();
  }
}

// Debian's colmap reads what we write, converts it both ways, and its output reads back equal.
TEST(ColmapModel, ColmapReadsConvertsAndAnalysesOurModels) {
  int rc = 0;
  if (!testing::HaveColmap()) GTEST_SKIP() << "colmap is not installed (scripts/install-deps.sh installs Debian's colmap)";
  const auto dir = testing::MakeTempDir("colmap_tool");
  const ColmapModel m = ExampleModel();
  WriteColmapText(m, dir / "ours_txt");
  WriteColmapBinary(m, dir / "ours_bin");
  std::filesystem::create_directories(dir / "colmap_bin");
  std::filesystem::create_directories(dir / "colmap_txt");
  std::string out = testing::RunColmap("model_converter --input_path " + (dir / "ours_txt").string() +
                            " --output_path " + (dir / "colmap_bin").string() + " --output_type BIN",
                        &rc);
  ASSERT_EQ(rc, 0) << out;
  out = testing::RunColmap("model_converter --input_path " + (dir / "ours_bin").string() + " --output_path " +
                (dir / "colmap_txt").string() + " --output_type TXT",
            &rc);
  ASSERT_EQ(rc, 0) << out;
  // Our text -> colmap's binary: our values (the text holds round-trip doubles; COLMAP
  // re-normalises the quaternions, which moves them by an ulp).
  ExpectEqualModels(m, ReadColmapBinary(dir / "colmap_bin"), 1e-15);
  // Our binary -> colmap's text: COLMAP prints 17 significant digits.
  ExpectEqualModels(m, ReadColmapText(dir / "colmap_txt"), 1e-12);
  out = testing::RunColmap("model_analyzer --path " + (dir / "ours_bin").string(), &rc);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("Cameras: 2"), std::string::npos) << out;
  EXPECT_NE(out.find("Images: 3"), std::string::npos) << out;
  EXPECT_NE(out.find("Points: 4"), std::string::npos) << out;
}

}  // namespace
}  // namespace scal3r
