// The offscreen renderer: one static Scene uploaded once, rendered from any camera into a
// framebuffer object with an RGBA8 colour target, an R32F target holding view-space depth in metres
// (written by the fragment shader: exact, no z-buffer linearisation) and a depth buffer; read back
// as RGB bytes and float depth. Lambert shading with the sun (one shadow map, rendered once: the
// scene is static), up to 16 point lights, exposure, white balance and vignetting.
//
// Cameras follow OpenCV: x right, y down, z forward, pixel (u, v) centred at integer coordinates;
// the projection is built from (fx, fy, cx, cy, width, height), so a point X in the camera frame
// lands at u = fx X/Z + cx, v = fy Y/Z + cy exactly as the intrinsics say.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "scal3r/render/egl_context.h"
#include "scal3r/render/scene.h"

namespace scal3r {
namespace render {

struct Intrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;

  bool Check() const;
};

// Per-frame photometric settings (multiply the linear colour; vignetting darkens towards corners
// by up to `vignette` at the image corners).
struct FrameLook {
  float exposure = 1.0f;
  Eigen::Vector3f white_balance = Eigen::Vector3f::Ones();
  float vignette = 0.0f;
};

struct RendererOptions {
  bool shadows = true;
  int shadow_map_size = 4096;
  float near_m = 0.05f, far_m = 3000.0f;

  bool Check() const;
};

struct RenderedFrame {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;   // [H, W, 3]
  std::vector<float> depth;   // [H, W] z in the camera frame (metres); -1 where the sky is seen
};

class GlRenderer {
 public:
  // Creates its own EGL context (throws scal3r::Error when EGL/GL is missing) and uploads the scene.
  GlRenderer(const Scene& scene, const RendererOptions& options);
  ~GlRenderer();
  GlRenderer(const GlRenderer&) = delete;
  GlRenderer& operator=(const GlRenderer&) = delete;

  RenderedFrame Render(const Intrinsics& intrinsics, const Eigen::Matrix4d& world_from_cam, const FrameLook& look = {});
  const std::string& gl_description() const { return context_->description(); }

 private:
  void EnsureTargets(int width, int height);
  void RenderShadowMap(const Scene& scene);
  void SetSceneUniforms(const Scene& scene);

  RendererOptions options_;
  std::unique_ptr<EglContext> context_;
  unsigned program_ = 0, sky_program_ = 0, shadow_program_ = 0;
  unsigned vao_ = 0, vbo_ = 0, empty_vao_ = 0, texture_ = 0;
  unsigned shadow_fbo_ = 0, shadow_texture_ = 0;
  unsigned fbo_ = 0, color_rb_ = 0, depth_tex_rb_ = 0, zbuffer_rb_ = 0;
  int fbo_width_ = 0, fbo_height_ = 0;
  int vertex_count_ = 0;
  // The vertex buffer is sorted into spatial chunks (triangles by centroid on a 4 m grid); each
  // frame draws only the chunks whose bounding box meets the view frustum.
  struct Chunk {
    int first = 0, count = 0;
    Eigen::AlignedBox3f box;
  };
  std::vector<Chunk> chunks_;
  Eigen::Matrix4f light_from_world_ = Eigen::Matrix4f::Identity();
  std::vector<uint8_t> rgba_;
};

}  // namespace render
}  // namespace scal3r
