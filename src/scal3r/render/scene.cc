#include "scal3r/render/scene.h"

namespace scal3r {
namespace render {

Eigen::AlignedBox3f Scene::Bounds() const {
  Eigen::AlignedBox3f box;
  for (const Vertex& v : vertices) box.extend(Eigen::Vector3f(v.position[0], v.position[1], v.position[2]));
  return box;
}

void SceneBuilder::AddQuad(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
                           const Eigen::Vector3f& d, int layer, float uv_scale) {
  AddQuadUv(a, b, c, d, layer, uv_scale > 0 ? (b - a).norm() / uv_scale : 1.0f,
            uv_scale > 0 ? (d - a).norm() / uv_scale : 1.0f);
}

void SceneBuilder::AddQuadUv(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c,
                             const Eigen::Vector3f& d, int layer, float lu, float lv) {
  const Eigen::Vector3f n = (b - a).cross(d - a).normalized();
  const Eigen::Vector3f p[4] = {a, b, c, d};
  const float uv[4][2] = {{0, 0}, {lu, 0}, {lu, lv}, {0, lv}};
  const int order[6] = {0, 1, 2, 0, 2, 3};
  for (int k : order) {
    Vertex v;
    for (int i = 0; i < 3; ++i) {
      v.position[i] = p[k][i];
      v.normal[i] = n[i];
    }
    v.uv[0] = uv[k][0];
    v.uv[1] = uv[k][1];
    v.layer = static_cast<float>(layer);
    scene_->vertices.push_back(v);
  }
}

void SceneBuilder::AddBox(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, int layer, float uv_scale,
                          int top_layer, bool skip_bottom, bool skip_top) {
  using V = Eigen::Vector3f;
  const float x0 = lo.x(), y0 = lo.y(), z0 = lo.z(), x1 = hi.x(), y1 = hi.y(), z1 = hi.z();
  // Side faces: u horizontal, v up (textures read upright).
  AddQuad(V(x0, y0, z0), V(x1, y0, z0), V(x1, y0, z1), V(x0, y0, z1), layer, uv_scale);  // -y
  AddQuad(V(x1, y0, z0), V(x1, y1, z0), V(x1, y1, z1), V(x1, y0, z1), layer, uv_scale);  // +x
  AddQuad(V(x1, y1, z0), V(x0, y1, z0), V(x0, y1, z1), V(x1, y1, z1), layer, uv_scale);  // +y
  AddQuad(V(x0, y1, z0), V(x0, y0, z0), V(x0, y0, z1), V(x0, y1, z1), layer, uv_scale);  // -x
  if (!skip_top) AddQuad(V(x0, y0, z1), V(x1, y0, z1), V(x1, y1, z1), V(x0, y1, z1), top_layer >= 0 ? top_layer : layer, uv_scale);
  if (!skip_bottom) AddQuad(V(x0, y1, z0), V(x1, y1, z0), V(x1, y0, z0), V(x0, y0, z0), layer, uv_scale);
}

void SceneBuilder::AddInvertedBox(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, int floor_layer,
                                  int wall_layer, int ceiling_layer, float uv_scale) {
  using V = Eigen::Vector3f;
  const float x0 = lo.x(), y0 = lo.y(), z0 = lo.z(), x1 = hi.x(), y1 = hi.y(), z1 = hi.z();
  AddQuad(V(x0, y0, z0), V(x1, y0, z0), V(x1, y1, z0), V(x0, y1, z0), floor_layer, uv_scale);    // floor, up
  AddQuad(V(x0, y1, z1), V(x1, y1, z1), V(x1, y0, z1), V(x0, y0, z1), ceiling_layer, uv_scale);  // ceiling, down
  AddQuad(V(x1, y0, z0), V(x0, y0, z0), V(x0, y0, z1), V(x1, y0, z1), wall_layer, uv_scale);     // +y facing
  AddQuad(V(x0, y1, z0), V(x1, y1, z0), V(x1, y1, z1), V(x0, y1, z1), wall_layer, uv_scale);     // -y facing
  AddQuad(V(x0, y0, z0), V(x0, y1, z0), V(x0, y1, z1), V(x0, y0, z1), wall_layer, uv_scale);     // +x facing
  AddQuad(V(x1, y1, z0), V(x1, y0, z0), V(x1, y0, z1), V(x1, y1, z1), wall_layer, uv_scale);     // -x facing
}

}  // namespace render
}  // namespace scal3r
