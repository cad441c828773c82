// Procedural, seeded, deterministic worlds for synthetic sequences (same options => identical
// scene): "indoor" (a ring of rooms joined by doors around a closed core, furniture, pictures,
// ceiling lights) and "outdoor" (street blocks: buildings, roads with markings, raised sidewalks,
// trees, street lamps, parked cars, sky and sun). World coordinates: metres, x east, y north, z up.
// Besides the scene, a world carries what camera paths need: closed routes through free space and
// the footprints of everything a camera must not enter.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "scal3r/render/scene.h"

namespace scal3r {
namespace render {

struct WorldOptions {
  std::string kind = "indoor";  // indoor, outdoor, plane (tests: one textured wall), box (tests)
  uint64_t seed = 0;
  // Photographs from an installed package (pictures on walls, billboards); procedural textures
  // only when false or when the folder holds none.
  bool photo_textures = true;
  std::filesystem::path photo_dir = "/usr/share/backgrounds/mate";
  int texture_size = 256;
  // Furniture meshes from a Sweet Home 3D catalogue (sweethome3d-furniture's CC0 set by default)
  // for about half of the indoor furniture; procedural boxes only when false or when missing.
  bool furniture_meshes = true;
  std::filesystem::path furniture_catalog = "/usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f";
  int indoor_cells_x = 4, indoor_cells_y = 3;  // rooms on the grid; the outer ring is walkable
  int outdoor_blocks = 4;                       // blocks per axis (>= 4 for the figure-eight)

  bool Check() const;
};

// A closed route: waypoints of a polygon in the xy plane, traversed in order and back to the start.
struct Route {
  std::vector<Eigen::Vector2d> waypoints;
  double corner_radius_m = 1.0;  // circular fillets at turns
  double lane_offset_m = 0.0;    // drive this far to the right of the route
  double eye_height_m = 1.5;
  std::string motion = "handheld";  // handheld or car
};

struct World {
  WorldOptions options;
  Scene scene;
  // Footprints (xy) of walls, furniture, buildings, trees, poles and cars: a camera stays at least
  // `clearance_m` away from each.
  std::vector<Eigen::AlignedBox2d> obstacles;
  double clearance_m = 0.25;
  // Where the camera may be (xy), empty: anywhere; and the ceiling it must stay below.
  std::vector<Eigen::AlignedBox2d> walkable;
  double ceiling_m = 1e9;
  std::map<std::string, Route> routes;  // indoor: "ring"; outdoor: "figure8", "loop"
  std::string default_route;
  std::vector<std::string> photo_files;  // photographs used as textures (for licences)
  std::vector<std::string> furniture_models;  // catalogue ids of the meshes placed
};

// Throws scal3r::Error for invalid options (unknown kind, too few cells or blocks).
World BuildWorld(const WorldOptions& options);

// The distance (xy) from p to an axis-aligned box (0 inside).
double DistanceToBox(const Eigen::AlignedBox2d& box, const Eigen::Vector2d& p);

}  // namespace render
}  // namespace scal3r
