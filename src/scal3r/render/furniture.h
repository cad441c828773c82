// Furniture meshes from Sweet Home 3D catalogues (.sh3f: a zip of OBJ/MTL models and textures with
// PluginFurnitureCatalog.properties), as installed by Debian's sweethome3d-furniture (read at run
// time, never copied into the repository). Models are normalised the way Sweet Home 3D does it:
// the catalogue's modelRotation, then the bounding box scaled to width x height x depth (cm).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scal3r/render/scene.h"

namespace scal3r {
namespace render {

struct FurnitureEntry {
  std::string id, name, category, creator, model;  // model: the OBJ's path inside the archive
  double width_m = 0, depth_m = 0, height_m = 0;
  double elevation_m = 0;  // height of the bottom above the floor (wall cabinets, hoods)
  Eigen::Matrix3d model_rotation = Eigen::Matrix3d::Identity();
  bool door_or_window = false;
};

// A model in its placement frame: x right, front facing -y, z up, the footprint centred on the
// origin, the bottom at z = 0; extents exactly width x depth x height.
struct FurnitureModel {
  FurnitureEntry entry;
  std::vector<Eigen::Vector3f> positions;  // 3 per triangle
  std::vector<Eigen::Vector3f> normals;    // per vertex
  std::vector<Eigen::Vector2f> uvs;        // per vertex
  std::vector<int> material;               // per triangle: index into textures
  std::vector<Texture> textures;           // one per material: its diffuse map, else its colour
  size_t triangles() const { return material.size(); }
};

class FurnitureCatalog {
 public:
  // Reads the catalogue's entries (not the models). Throws scal3r::Error naming the file when it is
  // not a readable .sh3f archive.
  static std::shared_ptr<FurnitureCatalog> Open(const std::filesystem::path& sh3f);
  ~FurnitureCatalog();
  const std::filesystem::path& path() const { return path_; }
  const std::vector<FurnitureEntry>& entries() const { return entries_; }
  // Loads and normalises model i; textures are resized to `texture_size`. Throws naming the entry.
  FurnitureModel Load(size_t i, int texture_size) const;

 private:
  std::string Read(const std::string& name) const;  // an archive member; throws when missing
  bool Has(const std::string& name) const;
  std::filesystem::path path_;
  void* zip_ = nullptr;
  std::vector<FurnitureEntry> entries_;
};

}  // namespace render
}  // namespace scal3r
