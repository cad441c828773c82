#include "scal3r/render/world.h"

#include <algorithm>
#include <cmath>

#include "scal3r/render/furniture.h"
#include "scal3r/render/random.h"
#include "scal3r/render/textures.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

using V3 = Eigen::Vector3f;
using V2 = Eigen::Vector2d;
using Box2 = Eigen::AlignedBox2d;

// Texture registry of one world: procedural textures by (kind, variant), photographs by index.
class Textures {
 public:
  Textures(Scene* scene, const WorldOptions& o, World* world) : scene_(scene), options_(o) {
    scene_->texture_size = o.texture_size;
    if (o.photo_textures) photos_ = FindPhotoTextures(o.photo_dir);
    world_ = world;
  }
  int Procedural(ProceduralTexture kind, int variant = 0) {
    const auto key = std::make_pair(static_cast<int>(kind), variant);
    const auto it = ids_.find(key);
    if (it != ids_.end()) return it->second;
    const float hue = static_cast<float>(HashCombine(options_.seed, static_cast<uint64_t>(variant) * 131 + static_cast<uint64_t>(kind)) % 1000) / 1000.0f;
    scene_->textures.push_back(MakeProceduralTexture(kind, options_.texture_size,
                                                     HashCombine(options_.seed, static_cast<uint64_t>(variant) + 1000), hue));
    scene_->textures.back().name += "#" + std::to_string(variant);
    return ids_[key] = static_cast<int>(scene_->textures.size()) - 1;
  }
  // A photograph (picture, billboard), or a procedural stand-in without photographs.
  int Photo(int variant) {
    if (photos_.empty()) return Procedural(ProceduralTexture::kFabric, 100 + variant % 6);
    const size_t index = static_cast<size_t>(HashCombine(options_.seed, static_cast<uint64_t>(variant)) % photos_.size());
    const auto it = photo_ids_.find(index);
    if (it != photo_ids_.end()) return it->second;
    scene_->textures.push_back(LoadPhotoTexture(photos_[index], options_.texture_size));
    world_->photo_files.push_back(photos_[index].string());
    return photo_ids_[index] = static_cast<int>(scene_->textures.size()) - 1;
  }
  int Add(Texture t) {
    scene_->textures.push_back(std::move(t));
    return static_cast<int>(scene_->textures.size()) - 1;
  }

 private:
  Scene* scene_;
  WorldOptions options_;
  World* world_;
  std::vector<std::filesystem::path> photos_;
  std::map<std::pair<int, int>, int> ids_;
  std::map<size_t, int> photo_ids_;
};

Box2 Footprint(const V3& lo, const V3& hi) {
  return Box2(V2(std::min(lo.x(), hi.x()), std::min(lo.y(), hi.y())), V2(std::max(lo.x(), hi.x()), std::max(lo.y(), hi.y())));
}

// Distance from a box to a polyline (closed), sampled along the segments.
double DistanceBoxToPolyline(const Box2& box, const std::vector<V2>& poly) {
  double best = 1e18;
  for (size_t i = 0; i < poly.size(); ++i) {
    const V2& a = poly[i];
    const V2& b = poly[(i + 1) % poly.size()];
    const int steps = std::max(1, static_cast<int>((b - a).norm() / 0.05));
    for (int k = 0; k <= steps; ++k) best = std::min(best, DistanceToBox(box, a + (b - a) * (static_cast<double>(k) / steps)));
  }
  return best;
}

// Meshes of a furniture catalogue placed in a scene: candidates that fit against a wall, loaded
// once each, within a triangle budget.
class MeshFurniture {
 public:
  MeshFurniture(const WorldOptions& o, Scene* scene, Textures* tex, World* world) : scene_(scene), tex_(tex), world_(world) {
    if (!o.furniture_meshes || !std::filesystem::is_regular_file(o.furniture_catalog)) return;
    catalog_ = FurnitureCatalog::Open(o.furniture_catalog);
    texture_size_ = o.texture_size;
    for (size_t i = 0; i < catalog_->entries().size(); ++i) {
      const FurnitureEntry& e = catalog_->entries()[i];
      static const char* rooms[] = {"Living room", "Office", "Bedroom", "Kitchen", "Bathroom", "Miscellaneous"};
      bool room = false;
      for (const char* r : rooms) room = room || e.category == r;
      if (room && !e.door_or_window && e.width_m >= 0.3 && e.width_m <= 2.0 && e.depth_m >= 0.2 && e.depth_m <= 0.95 &&
          e.height_m >= 0.3 && e.elevation_m + e.height_m <= 2.4) {
        candidates_.push_back(i);
      }
    }
  }
  bool available() const { return catalog_ != nullptr && !candidates_.empty(); }
  // A model that fits `max_width` along the wall, or -1.
  int Pick(SplitMix64* rng, double max_width) {
    for (int attempt = 0; attempt < 8 && available(); ++attempt) {
      const size_t i = candidates_[rng->Below(candidates_.size())];
      if (catalog_->entries()[i].width_m > max_width) continue;
      auto it = loaded_.find(i);
      if (it == loaded_.end()) {
        FurnitureModel m = catalog_->Load(i, texture_size_);
        if (m.triangles() > 3000) m.positions.clear();  // too heavy for a software rasteriser
        it = loaded_.emplace(i, std::move(m)).first;
      }
      if (it->second.positions.empty() || budget_ < static_cast<int64_t>(it->second.triangles())) continue;
      return static_cast<int>(i);
    }
    return -1;
  }
  const FurnitureEntry& entry(int i) const { return catalog_->entries()[static_cast<size_t>(i)]; }
  // Places model i with its footprint centred at `centre` and its front towards `yaw` (radians;
  // 0: the front faces -y).
  void Place(int i, const Eigen::Vector2d& centre, double yaw) {
    FurnitureModel& m = loaded_.at(static_cast<size_t>(i));
    auto layers = layers_.find(static_cast<size_t>(i));
    if (layers == layers_.end()) {
      std::vector<int> ids;
      for (const Texture& t : m.textures) ids.push_back(tex_->Add(t));
      layers = layers_.emplace(static_cast<size_t>(i), ids).first;
      world_->furniture_models.push_back(m.entry.id);
    }
    const Eigen::Matrix3f R = Eigen::AngleAxisf(static_cast<float>(yaw), Eigen::Vector3f::UnitZ()).toRotationMatrix();
    const Eigen::Vector3f t(static_cast<float>(centre.x()), static_cast<float>(centre.y()),
                            static_cast<float>(m.entry.elevation_m));
    for (size_t k = 0; k < m.positions.size(); ++k) {
      Vertex v;
      const Eigen::Vector3f p = R * m.positions[k] + t, n = R * m.normals[k];
      for (int c = 0; c < 3; ++c) {
        v.position[c] = p[c];
        v.normal[c] = n[c];
      }
      v.uv[0] = m.uvs[k].x();
      v.uv[1] = m.uvs[k].y();
      v.layer = static_cast<float>(layers->second[static_cast<size_t>(m.material[k / 3])]);
      scene_->vertices.push_back(v);
    }
    budget_ -= static_cast<int64_t>(m.triangles());
  }

 private:
  Scene* scene_;
  Textures* tex_;
  World* world_;
  std::shared_ptr<FurnitureCatalog> catalog_;
  int texture_size_ = 256;
  std::vector<size_t> candidates_;
  std::map<size_t, FurnitureModel> loaded_;
  std::map<size_t, std::vector<int>> layers_;
  int64_t budget_ = 10000;  // triangles per world (keeps 128x96 above 200 frames/s on llvmpipe)
};

// ---------------------------------------------------------------------------------------------
// Indoor: rooms on an nx x ny grid; the outer ring of rooms is furnished and joined by doors in a
// circuit, the inner rooms are closed.

void BuildIndoor(const WorldOptions& o, World* w) {
  Scene& scene = w->scene;
  SceneBuilder b(&scene);
  Textures tex(&scene, o, w);
  SplitMix64 rng(HashCombine(o.seed, 0x1D00));
  const int nx = o.indoor_cells_x, ny = o.indoor_cells_y;
  std::vector<double> X(nx + 1, 0.0), Y(ny + 1, 0.0);
  for (int i = 0; i < nx; ++i) X[i + 1] = X[i] + rng.Uniform(3.8, 5.6);
  for (int j = 0; j < ny; ++j) Y[j + 1] = Y[j] + rng.Uniform(3.8, 5.6);
  const float H = static_cast<float>(rng.Uniform(2.6, 3.0));
  const float wall_half = 0.06f, door_w = 1.1f, door_h = 2.1f;
  w->ceiling_m = H - 0.25;
  w->clearance_m = 0.25;
  scene.has_sun = false;
  scene.ambient = V3(0.22f, 0.22f, 0.24f);
  scene.sky_zenith = scene.sky_horizon = V3(0.1f, 0.1f, 0.1f);

  // Ring cells in order (counter-clockwise seen from above, starting at (0, 0)).
  std::vector<std::pair<int, int>> ring;
  for (int i = 0; i < nx; ++i) ring.emplace_back(i, 0);
  for (int j = 1; j < ny; ++j) ring.emplace_back(nx - 1, j);
  for (int i = nx - 2; i >= 0; --i) ring.emplace_back(i, ny - 1);
  for (int j = ny - 2; j >= 1; --j) ring.emplace_back(0, j);
  std::map<std::pair<int, int>, int> ring_index;
  for (size_t k = 0; k < ring.size(); ++k) ring_index[ring[k]] = static_cast<int>(k);
  auto in_ring = [&](int i, int j) { return ring_index.count({i, j}) > 0; };

  // Per-room materials.
  std::map<std::pair<int, int>, int> wall_tex;
  for (const auto& cell : ring) {
    const uint64_t r = rng.Below(10);
    const int variant = static_cast<int>(rng.Below(6));
    wall_tex[cell] = r < 6 ? tex.Procedural(ProceduralTexture::kPlaster, variant)
                   : r < 8 ? tex.Procedural(ProceduralTexture::kBrick, variant % 2)
                           : tex.Procedural(ProceduralTexture::kTiles, variant % 3);
    const uint64_t f = rng.Below(3);
    const int floor = f == 0 ? tex.Procedural(ProceduralTexture::kWoodFloor, variant % 3)
                    : f == 1 ? tex.Procedural(ProceduralTexture::kTiles, 10 + variant % 3)
                             : tex.Procedural(ProceduralTexture::kCarpet, variant % 4);
    const float x0 = static_cast<float>(X[cell.first]), x1 = static_cast<float>(X[cell.first + 1]);
    const float y0 = static_cast<float>(Y[cell.second]), y1 = static_cast<float>(Y[cell.second + 1]);
    b.AddQuad(V3(x0, y0, 0), V3(x1, y0, 0), V3(x1, y1, 0), V3(x0, y1, 0), floor, 2.0f);
    b.AddQuad(V3(x0, y1, H), V3(x1, y1, H), V3(x1, y0, H), V3(x0, y0, H), tex.Procedural(ProceduralTexture::kCeiling), 2.4f);
    // Ceiling lamp: a bright panel and a point light below it.
    const float cx = 0.5f * (x0 + x1), cy = 0.5f * (y0 + y1);
    b.AddBox(V3(cx - 0.3f, cy - 0.3f, H - 0.04f), V3(cx + 0.3f, cy + 0.3f, H), tex.Procedural(ProceduralTexture::kLamp), 1.0f, -1,
             false, true);
    if (scene.lights.size() < 16) {
      PointLight l;
      l.position = V3(cx, cy, H - 0.3f);
      const float warm = static_cast<float>(rng.Uniform(0.0, 0.15));
      l.color = V3(2.4f + warm, 2.3f, 2.1f - warm) * static_cast<float>(1.0 + 0.04 * ((X[1] - X[0]) + (Y[1] - Y[0])));
      scene.lights.push_back(l);
    }
    w->walkable.emplace_back(V2(X[cell.first], Y[cell.second]), V2(X[cell.first + 1], Y[cell.second + 1]));
  }

  // Walls on the grid lines next to ring cells; a door where two consecutive ring cells meet.
  struct Door {
    V2 centre;
    V2 normal;  // from ring cell k into k + 1
  };
  std::vector<Door> doors(ring.size());
  auto add_wall = [&](bool vertical, double at, double from, double to, bool door, int texture, Door* out_door,
                      const V2& normal) {
    // vertical: the wall runs along y at x = at; else along x at y = at.
    auto box = [&](double a0, double a1, float z0, float z1, bool bottom = false) {
      const V3 lo = vertical ? V3(static_cast<float>(at) - wall_half, static_cast<float>(a0), z0)
                             : V3(static_cast<float>(a0), static_cast<float>(at) - wall_half, z0);
      const V3 hi = vertical ? V3(static_cast<float>(at) + wall_half, static_cast<float>(a1), z1)
                             : V3(static_cast<float>(a1), static_cast<float>(at) + wall_half, z1);
      b.AddBox(lo, hi, texture, 2.0f, -1, !bottom, z1 >= H);
      if (z0 <= 0.0f) w->obstacles.push_back(Footprint(lo, hi));
    };
    if (!door) {
      box(from, to, 0.0f, H);
      return;
    }
    const double len = to - from;
    const double c = from + 0.5 * len + rng.Uniform(-1.0, 1.0) * std::max(0.0, 0.5 * len - door_w - 0.4);
    box(from, c - 0.5 * door_w, 0.0f, H);
    box(c + 0.5 * door_w, to, 0.0f, H);
    box(c - 0.5 * door_w, c + 0.5 * door_w, door_h, H, true);
    // Door frame (a dark trim) for texture at the opening.
    const int trim = tex.Procedural(ProceduralTexture::kWood, 7);
    for (double e : {c - 0.5 * door_w, c + 0.5 * door_w}) {
      const V3 lo = vertical ? V3(static_cast<float>(at) - wall_half - 0.02f, static_cast<float>(e) - 0.04f, 0.0f)
                             : V3(static_cast<float>(e) - 0.04f, static_cast<float>(at) - wall_half - 0.02f, 0.0f);
      const V3 hi = vertical ? V3(static_cast<float>(at) + wall_half + 0.02f, static_cast<float>(e) + 0.04f, door_h + 0.02f)
                             : V3(static_cast<float>(e) + 0.04f, static_cast<float>(at) + wall_half + 0.02f, door_h + 0.02f);
      b.AddBox(lo, hi, trim, 1.0f);
      w->obstacles.push_back(Footprint(lo, hi));
    }
    out_door->centre = vertical ? V2(at, c) : V2(c, at);
    out_door->normal = normal;
  };
  // The wall between cells a and b (at least one on the ring): a door when they follow each other
  // on the circuit; `normal` points from a into b.
  auto wall_between = [&](std::pair<int, int> a, std::pair<int, int> b, V2 normal, bool vertical, double at,
                          double from, double to) {
    const bool in_a = in_ring(a.first, a.second), in_b = in_ring(b.first, b.second);
    if (!in_a && !in_b) return;
    Door* door = nullptr;
    if (in_a && in_b) {
      const int ka = ring_index[a], kb = ring_index[b], n = static_cast<int>(ring.size());
      if ((ka + 1) % n == kb) {
        door = &doors[static_cast<size_t>(ka)];
      } else if ((kb + 1) % n == ka) {
        door = &doors[static_cast<size_t>(kb)];
        normal = -normal;
      }
    }
    add_wall(vertical, at, from, to, door != nullptr, wall_tex[in_b ? b : a], door, normal);
  };
  for (int j = 0; j < ny; ++j) {
    for (int i = 0; i <= nx; ++i) wall_between({i - 1, j}, {i, j}, V2(1, 0), true, X[i], Y[j], Y[j + 1]);
  }
  for (int i = 0; i < nx; ++i) {
    for (int j = 0; j <= ny; ++j) wall_between({i, j - 1}, {i, j}, V2(0, 1), false, Y[j], X[i], X[i + 1]);
  }

  // The circuit: room centres (jittered) and straight passages through each door.
  Route route;
  route.corner_radius_m = 0.7;
  route.eye_height_m = 1.5;
  route.motion = "handheld";
  for (size_t k = 0; k < ring.size(); ++k) {
    const auto [i, j] = ring[k];
    const V2 centre(0.5 * (X[i] + X[i + 1]) + rng.Uniform(-0.3, 0.3), 0.5 * (Y[j] + Y[j + 1]) + rng.Uniform(-0.3, 0.3));
    route.waypoints.push_back(centre);
    route.waypoints.push_back(doors[k].centre - 0.8 * doors[k].normal);
    route.waypoints.push_back(doors[k].centre + 0.8 * doors[k].normal);
  }
  w->routes["ring"] = route;
  w->default_route = "ring";

  // Furniture against the walls, clear of the circuit (>= 1.0 m) and of the doors: catalogue
  // meshes for about half of the pieces when installed, else composed boxes.
  MeshFurniture meshes(o, &scene, &tex, w);
  const float keep = 1.0f;
  int picture = 0;
  for (const auto& cell : ring) {
    const double x0 = X[cell.first] + wall_half, x1 = X[cell.first + 1] - wall_half;
    const double y0 = Y[cell.second] + wall_half, y1 = Y[cell.second + 1] - wall_half;
    const int items = 3 + static_cast<int>(rng.Below(3));
    for (int attempt = 0, placed = 0; attempt < 40 && placed < items; ++attempt) {
      const int side = static_cast<int>(rng.Below(4));  // 0: y0 wall, 1: x1, 2: y1, 3: x0
      int type = static_cast<int>(rng.Below(6));  // table, shelf, cabinet, sofa, plant, boxes; 6: a mesh
      const double widths[] = {1.2, 0.9, 1.0, 1.8, 0.5, 0.7}, depths[] = {0.7, 0.35, 0.5, 0.8, 0.5, 0.6};
      double wdt = widths[type], dep = depths[type];
      const double along_len = (side % 2 == 0) ? (x1 - x0) : (y1 - y0);
      int mesh = -1;
      if (meshes.available() && rng.Below(2) == 0) {
        mesh = meshes.Pick(&rng, along_len - 0.4);
        if (mesh >= 0) {
          type = 6;
          wdt = meshes.entry(mesh).width_m;
          dep = meshes.entry(mesh).depth_m;
        }
      }
      if (along_len < wdt + 0.4) continue;
      const double t = rng.Uniform(0.2 + 0.5 * wdt, along_len - 0.2 - 0.5 * wdt);
      const double gap = 0.02;
      V2 lo, hi;
      if (side == 0) { lo = V2(x0 + t - 0.5 * wdt, y0 + gap); hi = V2(x0 + t + 0.5 * wdt, y0 + gap + dep); }
      if (side == 2) { lo = V2(x0 + t - 0.5 * wdt, y1 - gap - dep); hi = V2(x0 + t + 0.5 * wdt, y1 - gap); }
      if (side == 1) { lo = V2(x1 - gap - dep, y0 + t - 0.5 * wdt); hi = V2(x1 - gap, y0 + t + 0.5 * wdt); }
      if (side == 3) { lo = V2(x0 + gap, y0 + t - 0.5 * wdt); hi = V2(x0 + gap + dep, y0 + t + 0.5 * wdt); }
      const Box2 fp(lo, hi);
      if (DistanceBoxToPolyline(fp, route.waypoints) < keep + 0.1) continue;
      bool blocked = false;
      for (const Box2& other : w->obstacles) {
        if (other.intersects(Box2(lo - V2(0.05, 0.05), hi + V2(0.05, 0.05))) && other.volume() < 4.0 &&
            (other.sizes().minCoeff() > 0.2)) blocked = true;  // other furniture (walls are thin)
      }
      if (blocked) continue;
      const V3 L(static_cast<float>(lo.x()), static_cast<float>(lo.y()), 0.0f);
      const V3 U(static_cast<float>(hi.x()), static_cast<float>(hi.y()), 0.0f);
      const int variant = static_cast<int>(rng.Below(4));
      // The front faces the room: away from wall 0 (y0) is +y, from 1 (x1) -x, from 2 (y1) -y, from 3 (x0) +x.
      const double yaws[4] = {M_PI, -0.5 * M_PI, 0.0, 0.5 * M_PI};
      switch (type) {
        case 6:
          meshes.Place(mesh, 0.5 * (lo + hi), yaws[side]);
          break;
        case 0: {  // table: top and four legs
          const int wood = tex.Procedural(ProceduralTexture::kWood, variant);
          b.AddBox(V3(L.x(), L.y(), 0.72f), V3(U.x(), U.y(), 0.76f), wood, 0.8f, -1, false);
          for (int c = 0; c < 4; ++c) {
            const float lx = (c & 1) ? U.x() - 0.07f : L.x() + 0.02f, ly = (c & 2) ? U.y() - 0.07f : L.y() + 0.02f;
            b.AddBox(V3(lx, ly, 0.0f), V3(lx + 0.05f, ly + 0.05f, 0.72f), wood, 0.8f);
          }
          // Something on the table.
          b.AddBox(V3(L.x() + 0.2f, L.y() + 0.15f, 0.76f), V3(L.x() + 0.45f, L.y() + 0.4f, 0.9f),
                   tex.Procedural(ProceduralTexture::kFabric, variant + 3), 0.3f);
          break;
        }
        case 1: {  // shelf with boards and rows of books
          const int wood = tex.Procedural(ProceduralTexture::kWood, variant);
          const float top = 1.9f;
          b.AddBox(V3(L.x(), L.y(), 0.0f), V3(U.x(), U.y(), top), wood, 0.8f);
          for (int s = 0; s < 4; ++s) {
            const float z = 0.15f + 0.45f * s;
            const bool along_x = side % 2 == 0;
            const float inset = 0.03f;
            const V3 blo = along_x ? V3(L.x() + 0.05f, side == 0 ? U.y() : L.y() - inset, z)
                                   : V3(side == 1 ? L.x() - inset : U.x(), L.y() + 0.05f, z);
            const V3 bhi = along_x ? V3(U.x() - 0.05f, side == 0 ? U.y() + inset : L.y(), z + 0.3f)
                                   : V3(side == 1 ? L.x() : U.x() + inset, U.y() - 0.05f, z + 0.3f);
            b.AddBox(blo, bhi, tex.Procedural(ProceduralTexture::kFabric, static_cast<int>(rng.Below(8))), 0.25f);
          }
          break;
        }
        case 2:  // cabinet
          b.AddBox(V3(L.x(), L.y(), 0.0f), V3(U.x(), U.y(), 0.9f), tex.Procedural(ProceduralTexture::kMetal, variant), 0.6f,
                   tex.Procedural(ProceduralTexture::kWood, variant));
          break;
        case 3: {  // sofa: seat and back
          const int fabric = tex.Procedural(ProceduralTexture::kFabric, variant + 10);
          b.AddBox(V3(L.x(), L.y(), 0.0f), V3(U.x(), U.y(), 0.45f), fabric, 0.5f);
          const V3 blo = side == 0 ? V3(L.x(), L.y(), 0.45f) : side == 2 ? V3(L.x(), U.y() - 0.2f, 0.45f)
                       : side == 1 ? V3(U.x() - 0.2f, L.y(), 0.45f) : V3(L.x(), L.y(), 0.45f);
          const V3 bhi = side == 0 ? V3(U.x(), L.y() + 0.2f, 0.9f) : side == 2 ? V3(U.x(), U.y(), 0.9f)
                       : side == 1 ? V3(U.x(), U.y(), 0.9f) : V3(L.x() + 0.2f, U.y(), 0.9f);
          b.AddBox(blo, bhi, fabric, 0.5f);
          break;
        }
        case 4:  // plant: pot and foliage
          b.AddBox(V3(L.x() + 0.1f, L.y() + 0.1f, 0.0f), V3(U.x() - 0.1f, U.y() - 0.1f, 0.4f),
                   tex.Procedural(ProceduralTexture::kConcrete), 0.4f);
          b.AddBox(V3(L.x(), L.y(), 0.4f), V3(U.x(), U.y(), 1.3f), tex.Procedural(ProceduralTexture::kLeaves, variant), 0.5f, -1, false);
          break;
        default:  // stacked boxes
          b.AddBox(V3(L.x(), L.y(), 0.0f), V3(U.x(), U.y(), 0.5f), tex.Procedural(ProceduralTexture::kWood, 5), 0.5f);
          b.AddBox(V3(L.x() + 0.1f, L.y() + 0.05f, 0.5f), V3(U.x() - 0.05f, U.y() - 0.1f, 0.85f),
                   tex.Procedural(ProceduralTexture::kWood, 6), 0.5f);
          break;
      }
      w->obstacles.push_back(fp);
      ++placed;
    }
    // Pictures on two walls (photographs when installed), 1 cm off the wall.
    for (int p = 0; p < 2; ++p) {
      const int side = static_cast<int>(rng.Below(4));
      const float pw = static_cast<float>(rng.Uniform(0.7, 1.2)), ph = static_cast<float>(rng.Uniform(0.5, 0.8));
      const float z0 = static_cast<float>(rng.Uniform(1.2, 1.5)), z1 = z0 + ph;
      const double along = (side % 2 == 0) ? (x1 - x0) : (y1 - y0);
      const float t = static_cast<float>(rng.Uniform(0.6, std::max(0.7, along - 0.6 - pw)));
      const int layer = tex.Photo(picture++);
      const float e = 0.01f;
      const float fx0 = static_cast<float>(x0), fx1 = static_cast<float>(x1), fy0 = static_cast<float>(y0), fy1 = static_cast<float>(y1);
      if (side == 0) b.AddQuad(V3(fx0 + t, fy0 + e, z0), V3(fx0 + t + pw, fy0 + e, z0), V3(fx0 + t + pw, fy0 + e, z1), V3(fx0 + t, fy0 + e, z1), layer, 0.0f);
      if (side == 2) b.AddQuad(V3(fx0 + t + pw, fy1 - e, z0), V3(fx0 + t, fy1 - e, z0), V3(fx0 + t, fy1 - e, z1), V3(fx0 + t + pw, fy1 - e, z1), layer, 0.0f);
      if (side == 1) b.AddQuad(V3(fx1 - e, fy0 + t, z0), V3(fx1 - e, fy0 + t + pw, z0), V3(fx1 - e, fy0 + t + pw, z1), V3(fx1 - e, fy0 + t, z1), layer, 0.0f);
      if (side == 3) b.AddQuad(V3(fx0 + e, fy0 + t + pw, z0), V3(fx0 + e, fy0 + t, z0), V3(fx0 + e, fy0 + t, z1), V3(fx0 + e, fy0 + t + pw, z1), layer, 0.0f);
    }
    // A rug in some rooms.
    if (rng.Below(2) == 0) {
      const float cx = static_cast<float>(0.5 * (x0 + x1)), cy = static_cast<float>(0.5 * (y0 + y1));
      const float rw = static_cast<float>(rng.Uniform(0.8, 1.4)), rh = static_cast<float>(rng.Uniform(0.6, 1.1));
      b.AddQuad(V3(cx - rw, cy - rh, 0.004f), V3(cx + rw, cy - rh, 0.004f), V3(cx + rw, cy + rh, 0.004f), V3(cx - rw, cy + rh, 0.004f),
                tex.Procedural(ProceduralTexture::kCarpet, 10 + static_cast<int>(rng.Below(4))), 0.0f);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Outdoor: a grid of street blocks.

void BuildOutdoor(const WorldOptions& o, World* w) {
  Scene& scene = w->scene;
  SceneBuilder b(&scene);
  Textures tex(&scene, o, w);
  SplitMix64 rng(HashCombine(o.seed, 0x0D00));
  const int nb = o.outdoor_blocks;
  const double street = 14.0, road_half = 4.5, walk = street / 2 - road_half;  // 2.5 m sidewalks
  std::vector<double> S(nb + 1, 0.0);  // street centre lines (both axes share them)
  for (int i = 0; i < nb; ++i) S[i + 1] = S[i] + street + rng.Uniform(32.0, 48.0);
  w->clearance_m = 0.8;
  scene.has_sun = true;
  const double sun_azimuth = rng.Uniform(0.0, 2.0 * M_PI), sun_elevation = rng.Uniform(0.5, 1.0);
  scene.sun_direction = V3(static_cast<float>(std::cos(sun_azimuth) * std::cos(sun_elevation)),
                           static_cast<float>(std::sin(sun_azimuth) * std::cos(sun_elevation)),
                           static_cast<float>(std::sin(sun_elevation)));
  scene.ambient = V3(0.33f, 0.36f, 0.43f);
  SplitMix64 sky(HashCombine(o.seed, 0xC10D));  // its own stream: the rest of the world does not move
  scene.cloud_cover = static_cast<float>(sky.Uniform(0.25, 0.6));
  scene.cloud_offset = Eigen::Vector2f(static_cast<float>(sky.Uniform(0.0, 100.0)), static_cast<float>(sky.Uniform(0.0, 100.0)));
  scene.shadow_box = Eigen::AlignedBox3f(V3(static_cast<float>(S[0] - 20), static_cast<float>(S[0] - 20), 0.0f),
                                         V3(static_cast<float>(S[nb] + 20), static_cast<float>(S[nb] + 20), 45.0f));
  const float lo_all = static_cast<float>(S[0] - 400), hi_all = static_cast<float>(S[nb] + 400);
  b.AddQuad(V3(lo_all, lo_all, 0), V3(hi_all, lo_all, 0), V3(hi_all, hi_all, 0), V3(lo_all, hi_all, 0),
            tex.Procedural(ProceduralTexture::kGrass), 4.0f);

  const int road = tex.Procedural(ProceduralTexture::kRoad), asphalt = tex.Procedural(ProceduralTexture::kAsphalt),
            crossing = tex.Procedural(ProceduralTexture::kCrossing), paving = tex.Procedural(ProceduralTexture::kPaving),
            concrete = tex.Procedural(ProceduralTexture::kConcrete), roof = tex.Procedural(ProceduralTexture::kRoof),
            bark = tex.Procedural(ProceduralTexture::kBark), metal = tex.Procedural(ProceduralTexture::kMetal, 1);
  const float zr = 0.02f, rh = static_cast<float>(road_half);
  // Streets: segments between intersections, intersections, zebra crossings.
  for (int line = 0; line <= nb; ++line) {
    for (int seg = 0; seg < nb; ++seg) {
      const float c = static_cast<float>(S[line]);
      const float a0 = static_cast<float>(S[seg] + road_half), a1 = static_cast<float>(S[seg + 1] - road_half);
      const float len = a1 - a0;
      // Along x (y = c): u across the road, v along.
      b.AddQuadUv(V3(a0, c + rh, zr), V3(a0, c - rh, zr), V3(a1, c - rh, zr), V3(a1, c + rh, zr), road, 1.0f, len / 9.0f);
      b.AddQuadUv(V3(c - rh, a0, zr), V3(c + rh, a0, zr), V3(c + rh, a1, zr), V3(c - rh, a1, zr), road, 1.0f, len / 9.0f);
      // Zebra crossings at both ends of the x-street segment.
      for (float e : {a0, a1 - 3.0f}) {
        b.AddQuadUv(V3(e, c - rh, zr + 0.005f), V3(e, c + rh, zr + 0.005f), V3(e + 3.0f, c + rh, zr + 0.005f),
                    V3(e + 3.0f, c - rh, zr + 0.005f), crossing, 1.0f, 1.0f);
      }
    }
    for (int other = 0; other <= nb; ++other) {
      const float x = static_cast<float>(S[line]), y = static_cast<float>(S[other]);
      b.AddQuad(V3(x - rh, y - rh, zr), V3(x + rh, y - rh, zr), V3(x + rh, y + rh, zr), V3(x - rh, y + rh, zr), asphalt, 6.0f);
    }
  }

  // Blocks: a raised sidewalk slab, buildings on a lot grid, trees, lamps, parked cars.
  int billboard = 0;
  for (int bi = 0; bi < nb; ++bi) {
    for (int bj = 0; bj < nb; ++bj) {
      const double x0 = S[bi] + road_half, x1 = S[bi + 1] - road_half, y0 = S[bj] + road_half, y1 = S[bj + 1] - road_half;
      b.AddBox(V3(static_cast<float>(x0), static_cast<float>(y0), 0.0f), V3(static_cast<float>(x1), static_cast<float>(y1), 0.15f),
               concrete, 1.0f, paving);
      const double bx0 = x0 + walk, bx1 = x1 - walk, by0 = y0 + walk, by1 = y1 - walk;  // building area
      const int lots_x = 2 + static_cast<int>(rng.Below(2)), lots_y = 2 + static_cast<int>(rng.Below(2));
      for (int lx = 0; lx < lots_x; ++lx) {
        for (int ly = 0; ly < lots_y; ++ly) {
          const bool edge = lx == 0 || ly == 0 || lx == lots_x - 1 || ly == lots_y - 1;
          if (!edge && rng.Below(3) == 0) continue;
          const double ax0 = bx0 + (bx1 - bx0) * lx / lots_x, ax1 = bx0 + (bx1 - bx0) * (lx + 1) / lots_x;
          const double ay0 = by0 + (by1 - by0) * ly / lots_y, ay1 = by0 + (by1 - by0) * (ly + 1) / lots_y;
          const double m = 0.6;
          const V3 lo(static_cast<float>(ax0 + (lx == 0 ? rng.Uniform(0.2, 1.5) : rng.Uniform(m, 2.5))),
                      static_cast<float>(ay0 + (ly == 0 ? rng.Uniform(0.2, 1.5) : rng.Uniform(m, 2.5))), 0.15f);
          const V3 hi(static_cast<float>(ax1 - (lx == lots_x - 1 ? rng.Uniform(0.2, 1.5) : rng.Uniform(m, 2.5))),
                      static_cast<float>(ay1 - (ly == lots_y - 1 ? rng.Uniform(0.2, 1.5) : rng.Uniform(m, 2.5))),
                      static_cast<float>(rng.Uniform(7.0, 38.0)));
          const int facade = tex.Procedural(rng.Below(5) == 0 ? ProceduralTexture::kBrick : ProceduralTexture::kFacade,
                                            static_cast<int>(rng.Below(8)));
          b.AddBox(lo, hi, facade, 9.0f, roof);
          w->obstacles.push_back(Footprint(lo, hi));
          // Ground-floor shop front or billboard on some street-facing walls.
          if (rng.Below(3) == 0 && (ly == 0 || lx == 0)) {
            const int layer = tex.Photo(billboard++);
            const float bw = std::min(6.0f, 0.6f * (ly == 0 ? hi.x() - lo.x() : hi.y() - lo.y()));
            const float z0 = static_cast<float>(rng.Uniform(2.5, 4.0)), z1 = z0 + bw * 0.6f;
            if (ly == 0) {
              const float c = 0.5f * (lo.x() + hi.x()), y = lo.y() - 0.05f;
              b.AddQuad(V3(c - bw / 2, y, z0), V3(c + bw / 2, y, z0), V3(c + bw / 2, y, z1), V3(c - bw / 2, y, z1), layer, 0.0f);
            } else {
              const float c = 0.5f * (lo.y() + hi.y()), x = lo.x() - 0.05f;
              b.AddQuad(V3(x, c + bw / 2, z0), V3(x, c - bw / 2, z0), V3(x, c - bw / 2, z1), V3(x, c + bw / 2, z1), layer, 0.0f);
            }
          }
        }
      }
      // Street furniture along the four kerbs, away from the corners.
      const double kerb_in = 1.0;  // from the kerb line into the sidewalk
      for (int side = 0; side < 4; ++side) {
        const bool horizontal = side % 2 == 0;
        const double from = (horizontal ? x0 : y0) + 9.0, to = (horizontal ? x1 : y1) - 9.0;
        const double line = side == 0 ? y0 + kerb_in : side == 1 ? x1 - kerb_in : side == 2 ? y1 - kerb_in : x0 + kerb_in;
        for (double t = from + rng.Uniform(0.0, 6.0); t < to; t += rng.Uniform(9.0, 16.0)) {
          const V2 p = horizontal ? V2(t, line) : V2(line, t);
          const float px = static_cast<float>(p.x()), py = static_cast<float>(p.y());
          if (rng.Below(3) != 0) {  // tree: trunk and crown
            b.AddBox(V3(px - 0.15f, py - 0.15f, 0.15f), V3(px + 0.15f, py + 0.15f, 2.8f), bark, 1.0f);
            const float r = static_cast<float>(rng.Uniform(1.0, 1.6));
            b.AddBox(V3(px - r, py - r, 2.8f), V3(px + r, py + r, 2.8f + 2.0f * r), tex.Procedural(ProceduralTexture::kLeaves, static_cast<int>(rng.Below(3))),
                     1.2f, -1, false);
            w->obstacles.emplace_back(V2(p.x() - 0.15, p.y() - 0.15), V2(p.x() + 0.15, p.y() + 0.15));
          } else {  // street lamp
            b.AddBox(V3(px - 0.08f, py - 0.08f, 0.15f), V3(px + 0.08f, py + 0.08f, 5.5f), metal, 1.0f);
            b.AddBox(V3(px - 0.3f, py - 0.3f, 5.5f), V3(px + 0.3f, py + 0.3f, 5.7f), metal, 1.0f, -1, false);
            w->obstacles.emplace_back(V2(p.x() - 0.08, p.y() - 0.08), V2(p.x() + 0.08, p.y() + 0.08));
          }
        }
        // Parked cars in the kerb lane, on some segments.
        const double lane = side == 0 ? y0 - 0.9 - 0.2 : side == 1 ? x1 + 0.9 + 0.2 : side == 2 ? y1 + 0.9 + 0.2 : x0 - 0.9 - 0.2;
        for (double t = from + rng.Uniform(0.0, 8.0); t + 4.2 < to; t += rng.Uniform(6.0, 20.0)) {
          if (rng.Below(2) != 0) continue;
          const V2 c = horizontal ? V2(t + 2.1, lane) : V2(lane, t + 2.1);
          const V2 half = horizontal ? V2(2.1, 0.9) : V2(0.9, 2.1);
          const int paint = tex.Procedural(ProceduralTexture::kMetal, 10 + static_cast<int>(rng.Below(6)));
          const V3 lo(static_cast<float>(c.x() - half.x()), static_cast<float>(c.y() - half.y()), 0.25f);
          const V3 hi(static_cast<float>(c.x() + half.x()), static_cast<float>(c.y() + half.y()), 0.95f);
          b.AddBox(lo, hi, paint, 1.5f);
          const V3 cab_lo = lo + V3(horizontal ? 0.9f : 0.1f, horizontal ? 0.1f : 0.9f, 0.7f);
          const V3 cab_hi = hi - V3(horizontal ? 1.0f : 0.1f, horizontal ? 0.1f : 1.0f, -0.55f);
          b.AddBox(cab_lo, cab_hi, tex.Procedural(ProceduralTexture::kFacade, 20), 1.2f, paint);
          // Wheels.
          for (int k = 0; k < 4; ++k) {
            const double along = (k & 1) ? 1.4 : -1.4, across = (k & 2) ? 0.8 : -0.8;
            const V2 wc = c + (horizontal ? V2(along, across) : V2(across, along));
            b.AddBox(V3(static_cast<float>(wc.x()) - 0.3f, static_cast<float>(wc.y()) - 0.12f, 0.0f),
                     V3(static_cast<float>(wc.x()) + 0.3f, static_cast<float>(wc.y()) + 0.12f, 0.5f), asphalt, 1.0f);
          }
          w->obstacles.emplace_back(c - half, c + half);
        }
      }
    }
  }

  // Routes on the street grid (intersections), driven on the right.
  auto node = [&](int i, int j) { return V2(S[i], S[j]); };
  const int a = nb / 2 - 1, c = nb / 2, d = nb / 2 + 1;
  Route figure8;
  figure8.corner_radius_m = 6.5;
  figure8.lane_offset_m = 1.6;
  figure8.eye_height_m = 1.65;
  figure8.motion = "car";
  figure8.waypoints = {node(c, c), node(c, a), node(a, a), node(a, c), node(c, c), node(d, c), node(d, d), node(c, d)};
  w->routes["figure8"] = figure8;
  Route loop = figure8;
  loop.waypoints = {node(a, a), node(d, a), node(d, d), node(a, d)};
  w->routes["loop"] = loop;
  w->default_route = "figure8";
}

// Analytic test worlds: a textured wall x = 5 facing -x ("plane"), or a box [3, 5] x [-1, 1] x
// [0, 2] on a ground plane z = 0 ("box").
void BuildTestWorld(const WorldOptions& o, World* w) {
  SceneBuilder b(&w->scene);
  Textures tex(&w->scene, o, w);
  w->scene.has_sun = false;
  w->scene.ambient = V3(1.0f, 1.0f, 1.0f);
  if (o.kind == "plane") {
    b.AddQuad(V3(5, 50, -50), V3(5, -50, -50), V3(5, -50, 50), V3(5, 50, 50), tex.Procedural(ProceduralTexture::kBrick), 1.0f);
  } else {
    b.AddQuad(V3(-50, -50, 0), V3(50, -50, 0), V3(50, 50, 0), V3(-50, 50, 0), tex.Procedural(ProceduralTexture::kTiles), 1.0f);
    b.AddBox(V3(3, -1, 0), V3(5, 1, 2), tex.Procedural(ProceduralTexture::kWood), 0.5f);
  }
}

}  // namespace

bool WorldOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(texture_size, 16);
  SCAL3R_CHECK_OPTION_GE(indoor_cells_x, 3);
  SCAL3R_CHECK_OPTION_GE(indoor_cells_y, 3);
  SCAL3R_CHECK_OPTION_GE(outdoor_blocks, 4);
  return true;
}

double DistanceToBox(const Eigen::AlignedBox2d& box, const Eigen::Vector2d& p) {
  const V2 d = (box.min() - p).cwiseMax(p - box.max()).cwiseMax(V2::Zero());
  return d.norm();
}

World BuildWorld(const WorldOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid WorldOptions";
  World w;
  w.options = o;
  if (o.kind == "indoor") {
    BuildIndoor(o, &w);
  } else if (o.kind == "outdoor") {
    BuildOutdoor(o, &w);
  } else if (o.kind == "plane" || o.kind == "box") {
    BuildTestWorld(o, &w);
  } else {
    SCAL3R_THROW() << "unknown world '" << o.kind << "' (indoor, outdoor)";
  }
  return w;
}

}  // namespace render
}  // namespace scal3r
