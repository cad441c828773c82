// Sweet Home 3D catalogue meshes (sweethome3d-furniture's CC0 set, installed by
// scripts/install-deps.sh): entries, normalisation to the catalogue's size, placement in the indoor
// world, and a named error for a file that is no catalogue.
#include <fstream>

#include <gtest/gtest.h>

#include "scal3r/render/camera_path.h"
#include "scal3r/render/furniture.h"
#include "scal3r/render/world.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace render {
namespace {

const std::filesystem::path kCatalog = WorldOptions().furniture_catalog;

TEST(Furniture, ModelsAreNormalisedToTheCatalogueSize) {
  if (!std::filesystem::exists(kCatalog)) GTEST_SKIP() << kCatalog << " not installed (Debian sweethome3d-furniture)";
  const auto catalog = FurnitureCatalog::Open(kCatalog);
  ASSERT_GT(catalog->entries().size(), 100u);
  int checked = 0;
  for (size_t i = 0; i < catalog->entries().size() && checked < 6; i += 17) {
    const FurnitureModel m = catalog->Load(i, 32);
    ASSERT_GT(m.triangles(), 0u) << m.entry.id;
    Eigen::Vector3f lo = m.positions[0], hi = m.positions[0];
    for (const auto& p : m.positions) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    EXPECT_NEAR(hi.x() - lo.x(), m.entry.width_m, 1e-4) << m.entry.id;
    EXPECT_NEAR(hi.y() - lo.y(), m.entry.depth_m, 1e-4) << m.entry.id;
    EXPECT_NEAR(hi.z() - lo.z(), m.entry.height_m, 1e-4) << m.entry.id;
    EXPECT_NEAR(lo.z(), 0.0f, 1e-5) << m.entry.id;              // standing on the floor
    EXPECT_NEAR(lo.x() + hi.x(), 0.0f, 1e-4) << m.entry.id;     // footprint centred
    EXPECT_NEAR(lo.y() + hi.y(), 0.0f, 1e-4) << m.entry.id;
    EXPECT_EQ(m.uvs.size(), m.positions.size());
    for (const auto& n : m.normals) ASSERT_NEAR(n.norm(), 1.0f, 1e-4) << m.entry.id;
    for (const int mat : m.material) ASSERT_LT(static_cast<size_t>(mat), m.textures.size());
    ++checked;
  }
  EXPECT_EQ(checked, 6);
}

TEST(Furniture, IndoorWorldsPlaceMeshesClearOfThePath) {
  if (!std::filesystem::exists(kCatalog)) GTEST_SKIP() << kCatalog << " not installed (Debian sweethome3d-furniture)";
  WorldOptions o;
  o.seed = 3;
  const World with = BuildWorld(o);
  EXPECT_GE(with.furniture_models.size(), 3u);
  CameraPathOptions po;
  po.frames = 3000;  // more than two laps; throws when a pose comes near a mesh's footprint
  EXPECT_NO_THROW(CameraPath(with, po));
  o.furniture_meshes = false;
  const World without = BuildWorld(o);
  EXPECT_TRUE(without.furniture_models.empty());
  EXPECT_GT(with.scene.triangles(), without.scene.triangles() + 1000);
}

TEST(Furniture, NotACatalogueIsNamed) {
  const auto dir = testing::MakeTempDir("furniture");
  const auto bad = dir / "bad.sh3f";
  std::ofstream(bad) << "not a zip";
  try {
    FurnitureCatalog::Open(bad);
    FAIL() << "accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.sh3f"), std::string::npos);
  }
}

}  // namespace
}  // namespace render
}  // namespace scal3r
