// A static scene for the renderer: textured triangles in world coordinates (metres, z up), a
// texture array, and the lights. Built by the world generators (world.h); knows nothing of GL.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace scal3r {
namespace render {

struct Vertex {
  float position[3];
  float normal[3];
  float uv[2];
  float layer;  // index into Scene::textures
};

// RGB texture of Scene::texture_size squared pixels, row-major.
struct Texture {
  std::string name;    // "brick", "photo:/usr/share/backgrounds/...", ...
  std::vector<uint8_t> rgb;
};

struct PointLight {
  Eigen::Vector3f position = Eigen::Vector3f::Zero();
  Eigen::Vector3f color = Eigen::Vector3f::Ones();  // radiance scale, linear
};

struct Scene {
  std::vector<Vertex> vertices;  // triangle list (3 vertices a triangle)
  std::vector<Texture> textures;
  int texture_size = 256;

  // Lighting (linear RGB). The sun is a directional light with one shadow map.
  bool has_sun = false;
  Eigen::Vector3f sun_direction = Eigen::Vector3f(0.3f, 0.2f, 0.93f);  // towards the sun, unit
  Eigen::Vector3f sun_color = Eigen::Vector3f(2.2f, 2.1f, 1.9f);
  Eigen::Vector3f ambient = Eigen::Vector3f(0.35f, 0.38f, 0.45f);
  std::vector<PointLight> lights;  // at most 16
  // Background (sky): vertical gradient by the elevation of the viewing ray. Sky pixels get depth -1.
  Eigen::Vector3f sky_zenith = Eigen::Vector3f(0.25f, 0.45f, 0.85f);
  Eigen::Vector3f sky_horizon = Eigen::Vector3f(0.75f, 0.82f, 0.92f);
  // Procedural clouds in the sky (0: none), shifted by a seeded offset.
  float cloud_cover = 0.0f;
  Eigen::Vector2f cloud_offset = Eigen::Vector2f::Zero();
  // The region the sun's shadow map covers (empty: the whole scene).
  Eigen::AlignedBox3f shadow_box;

  size_t triangles() const { return vertices.size() / 3; }
  Eigen::AlignedBox3f Bounds() const;
};

// Mesh building. `uv_scale` is metres per texture repeat.
class SceneBuilder {
 public:
  explicit SceneBuilder(Scene* scene) : scene_(scene) {}
  // A quad with corners a, b, c, d (counter-clockwise seen from the side its normal points to);
  // u runs along a->b, v along a->d, in metres / uv_scale (or stretched once over the quad when
  // uv_scale <= 0).
  void AddQuad(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
               const Eigen::Vector3f& d, int layer, float uv_scale);
  // The same with explicit texture extents: u runs 0..u_max along a->b, v 0..v_max along a->d.
  void AddQuadUv(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
                 const Eigen::Vector3f& d, int layer, float u_max, float v_max);
  // An axis-aligned box; every face gets `layer` (the top face `top_layer` when >= 0). Faces can be
  // dropped with `skip_bottom` / `skip_top`.
  void AddBox(const Eigen::Vector3f& min, const Eigen::Vector3f& max, int layer, float uv_scale, int top_layer = -1,
              bool skip_bottom = true, bool skip_top = false);
  // The inside of a box (normals pointing inwards): floor, ceiling and walls of a room.
  void AddInvertedBox(const Eigen::Vector3f& min, const Eigen::Vector3f& max, int floor_layer, int wall_layer,
                      int ceiling_layer, float uv_scale);

 private:
  Scene* scene_;
};

}  // namespace render
}  // namespace scal3r
