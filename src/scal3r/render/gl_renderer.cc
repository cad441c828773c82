#include "scal3r/render/gl_renderer.h"

#define GL_GLEXT_PROTOTYPES
#include <GL/gl.h>
#include <GL/glext.h>

#include <cmath>
#include <map>
#include <string>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec2 a_uv;
layout(location = 3) in float a_layer;
uniform mat4 u_cam_from_world;
uniform mat4 u_clip_from_cam;
uniform mat4 u_light_from_world;
out vec3 v_world;
out vec3 v_normal;
out vec2 v_uv;
flat out float v_layer;
out float v_depth;
out vec4 v_light;
void main() {
  vec4 p_cam = u_cam_from_world * vec4(a_position, 1.0);
  v_depth = p_cam.z;
  v_world = a_position;
  v_normal = a_normal;
  v_uv = a_uv;
  v_layer = a_layer;
  v_light = u_light_from_world * vec4(a_position, 1.0);
  gl_Position = u_clip_from_cam * p_cam;
}
)";

const char* kFragmentShader = R"(#version 330 core
in vec3 v_world;
in vec3 v_normal;
in vec2 v_uv;
flat in float v_layer;
in float v_depth;
in vec4 v_light;
uniform sampler2DArray u_textures;
uniform sampler2DShadow u_shadow_map;
uniform int u_use_sun;
uniform int u_use_shadow;
uniform vec3 u_sun_direction;
uniform vec3 u_sun_color;
uniform vec3 u_ambient;
uniform int u_num_lights;
uniform vec3 u_light_position[16];
uniform vec3 u_light_color[16];
uniform vec3 u_camera_position;
uniform vec3 u_gain;
uniform float u_vignette;
uniform vec2 u_image_center;
uniform float u_inv_radius2;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_depth;
void main() {
  vec3 albedo = pow(texture(u_textures, vec3(v_uv, v_layer)).rgb, vec3(2.2));
  vec3 n = normalize(v_normal);
  if (dot(n, u_camera_position - v_world) < 0.0) n = -n;  // two-sided
  vec3 light = u_ambient * (0.75 + 0.25 * n.z);
  if (u_use_sun != 0) {
    float visible = 1.0;
    if (u_use_shadow != 0) {
      vec3 p = v_light.xyz / v_light.w * 0.5 + 0.5;
      if (all(greaterThan(p, vec3(0.0))) && all(lessThan(p, vec3(1.0)))) {
        visible = texture(u_shadow_map, vec3(p.xy, p.z - 0.0015));
      }
    }
    light += u_sun_color * max(dot(n, u_sun_direction), 0.0) * visible;
  }
  for (int i = 0; i < u_num_lights; ++i) {
    vec3 d = u_light_position[i] - v_world;
    float r2 = dot(d, d);
    light += u_light_color[i] * max(dot(n, d * inversesqrt(r2)), 0.0) / (1.0 + 0.35 * r2);
  }
  vec2 q = gl_FragCoord.xy - u_image_center;
  float vignette = 1.0 - u_vignette * dot(q, q) * u_inv_radius2;
  vec3 c = albedo * light * u_gain * vignette;
  o_color = vec4(pow(clamp(c, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
  o_depth = v_depth;
}
)";

// A full-screen triangle; the fragment shader shades the viewing ray's elevation.
const char* kSkyVertexShader = R"(#version 330 core
void main() {
  vec2 p = vec2((gl_VertexID == 1) ? 3.0 : -1.0, (gl_VertexID == 2) ? 3.0 : -1.0);
  gl_Position = vec4(p, 0.0, 1.0);
}
)";

const char* kSkyFragmentShader = R"(#version 330 core
uniform mat3 u_world_from_cam_rotation;
uniform vec4 u_intrinsics;  // fx, fy, cx, cy
uniform vec3 u_zenith;
uniform vec3 u_horizon;
uniform vec3 u_sun_direction;
uniform int u_use_sun;
uniform vec3 u_gain;
uniform float u_cloud_cover;
uniform vec2 u_cloud_offset;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_depth;
float Hash(vec2 p) { return fract(sin(dot(p, vec2(127.1, 311.7))) * 43758.5453); }
float Noise(vec2 p) {
  vec2 i = floor(p), f = fract(p);
  f = f * f * (3.0 - 2.0 * f);
  return mix(mix(Hash(i), Hash(i + vec2(1.0, 0.0)), f.x), mix(Hash(i + vec2(0.0, 1.0)), Hash(i + vec2(1.0, 1.0)), f.x), f.y);
}
void main() {
  vec2 uv = gl_FragCoord.xy - 0.5;
  vec3 ray = normalize(u_world_from_cam_rotation * vec3((uv.x - u_intrinsics.z) / u_intrinsics.x,
                                                        (uv.y - u_intrinsics.w) / u_intrinsics.y, 1.0));
  float t = clamp(ray.z, 0.0, 1.0);
  vec3 c = mix(u_horizon, u_zenith, pow(t, 0.6));
  if (u_use_sun != 0) c += vec3(1.0, 0.9, 0.7) * pow(max(dot(ray, u_sun_direction), 0.0), 200.0);
  if (u_cloud_cover > 0.0 && ray.z > 0.0) {
    // A cloud layer: fractal noise on the plane the ray meets at unit height, faded at the horizon.
    vec2 p = ray.xy / (ray.z + 0.05) * 1.5 + u_cloud_offset;
    float n = 0.5 * Noise(p) + 0.25 * Noise(2.03 * p) + 0.125 * Noise(4.01 * p) + 0.0625 * Noise(8.02 * p);
    float cloud = smoothstep(1.0 - u_cloud_cover, 1.0 - u_cloud_cover + 0.25, n / 0.9375) * smoothstep(0.0, 0.25, ray.z);
    c = mix(c, vec3(0.93, 0.94, 0.96) * (0.8 + 0.2 * n), cloud);
  }
  o_color = vec4(clamp(c * u_gain, 0.0, 1.0), 1.0);
  o_depth = -1.0;
}
)";

const char* kShadowVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_position;
uniform mat4 u_light_from_world;
void main() { gl_Position = u_light_from_world * vec4(a_position, 1.0); }
)";

const char* kShadowFragmentShader = R"(#version 330 core
void main() {}
)";

// Throws with the info log when a shader's compile or a program's link status is false.
void CheckStatus(unsigned id, GLenum status, void (*get_iv)(GLuint, GLenum, GLint*),
                 void (*get_log)(GLuint, GLsizei, GLsizei*, GLchar*), const char* what) {
  GLint ok = 0;
  get_iv(id, status, &ok);
  if (!ok) {
    char log[4096];
    get_log(id, sizeof(log), nullptr, log);
    SCAL3R_THROW() << "GL: " << what << " failed: " << log;
  }
}

unsigned Compile(unsigned type, const char* source) {
  const unsigned shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  CheckStatus(shader, GL_COMPILE_STATUS, glGetShaderiv, glGetShaderInfoLog, "shader compilation");
  return shader;
}

unsigned Link(const char* vs, const char* fs) {
  const unsigned program = glCreateProgram();
  const unsigned v = Compile(GL_VERTEX_SHADER, vs), f = Compile(GL_FRAGMENT_SHADER, fs);
  glAttachShader(program, v);
  glAttachShader(program, f);
  glLinkProgram(program);
  glDeleteShader(v);
  glDeleteShader(f);
  CheckStatus(program, GL_LINK_STATUS, glGetProgramiv, glGetProgramInfoLog, "program link");
  return program;
}

void CheckGl(const char* what) {
  const GLenum e = glGetError();
  SCAL3R_THROW_CHECK(e == GL_NO_ERROR) << "GL error 0x" << std::hex << e << " in " << what;
}

GLint Loc(unsigned program, const char* name) { return glGetUniformLocation(program, name); }

}  // namespace

bool Intrinsics::Check() const {
  SCAL3R_CHECK_OPTION_GT(fx, 0.0);
  SCAL3R_CHECK_OPTION_GT(fy, 0.0);
  SCAL3R_CHECK_OPTION_GT(width, 0);
  SCAL3R_CHECK_OPTION_GT(height, 0);
  return true;
}

bool RendererOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(shadow_map_size, 256);
  SCAL3R_CHECK_OPTION_GT(near_m, 0.0f);
  SCAL3R_CHECK_OPTION_GT(far_m, near_m);
  return true;
}

GlRenderer::GlRenderer(const Scene& scene, const RendererOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid RendererOptions";
  SCAL3R_THROW_CHECK(scene.lights.size() <= 16) << "at most 16 point lights (got " << scene.lights.size() << ")";
  SCAL3R_THROW_CHECK(!scene.textures.empty()) << "scene without textures";
  context_ = EglContext::Create();
  program_ = Link(kVertexShader, kFragmentShader);
  sky_program_ = Link(kSkyVertexShader, kSkyFragmentShader);
  shadow_program_ = Link(kShadowVertexShader, kShadowFragmentShader);

  glGenVertexArrays(1, &vao_);
  glGenVertexArrays(1, &empty_vao_);
  glBindVertexArray(vao_);
  glGenBuffers(1, &vbo_);
  glBindBuffer(GL_ARRAY_BUFFER, vbo_);
  {
    // Chunks: triangles grouped by the 4 m grid cell of their centroid (xy), in a stable order.
    const float cell = 4.0f;
    std::map<std::pair<int, int>, std::vector<size_t>> cells;
    for (size_t t = 0; t + 2 < scene.vertices.size(); t += 3) {
      float cx = 0, cy = 0;
      for (int k = 0; k < 3; ++k) {
        cx += scene.vertices[t + static_cast<size_t>(k)].position[0] / 3.0f;
        cy += scene.vertices[t + static_cast<size_t>(k)].position[1] / 3.0f;
      }
      cells[{static_cast<int>(std::floor(cx / cell)), static_cast<int>(std::floor(cy / cell))}].push_back(t);
    }
    std::vector<Vertex> sorted;
    sorted.reserve(scene.vertices.size());
    for (const auto& [key, triangles] : cells) {
      Chunk chunk;
      chunk.first = static_cast<int>(sorted.size());
      for (const size_t t : triangles) {
        for (int k = 0; k < 3; ++k) {
          const Vertex& v = scene.vertices[t + static_cast<size_t>(k)];
          sorted.push_back(v);
          chunk.box.extend(Eigen::Vector3f(v.position[0], v.position[1], v.position[2]));
        }
      }
      chunk.count = static_cast<int>(sorted.size()) - chunk.first;
      chunks_.push_back(chunk);
    }
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(sorted.size() * sizeof(Vertex)), sorted.data(), GL_STATIC_DRAW);
  }
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, sizeof(Vertex), reinterpret_cast<void*>(offsetof(Vertex, position)));
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, sizeof(Vertex), reinterpret_cast<void*>(offsetof(Vertex, normal)));
  glEnableVertexAttribArray(2);
  glVertexAttribPointer(2, 2, GL_FLOAT, GL_FALSE, sizeof(Vertex), reinterpret_cast<void*>(offsetof(Vertex, uv)));
  glEnableVertexAttribArray(3);
  glVertexAttribPointer(3, 1, GL_FLOAT, GL_FALSE, sizeof(Vertex), reinterpret_cast<void*>(offsetof(Vertex, layer)));
  vertex_count_ = static_cast<int>(scene.vertices.size());

  // Texture array with trilinear mipmaps (no anisotropic filtering: slow on llvmpipe).
  const int size = scene.texture_size;
  glGenTextures(1, &texture_);
  glBindTexture(GL_TEXTURE_2D_ARRAY, texture_);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glTexImage3D(GL_TEXTURE_2D_ARRAY, 0, GL_RGB8, size, size, static_cast<GLsizei>(scene.textures.size()), 0, GL_RGB,
               GL_UNSIGNED_BYTE, nullptr);
  for (size_t i = 0; i < scene.textures.size(); ++i) {
    SCAL3R_THROW_CHECK(scene.textures[i].rgb.size() == static_cast<size_t>(size) * size * 3)
        << "texture '" << scene.textures[i].name << "' is not " << size << "x" << size << " RGB";
    glTexSubImage3D(GL_TEXTURE_2D_ARRAY, 0, 0, 0, static_cast<GLint>(i), size, size, 1, GL_RGB, GL_UNSIGNED_BYTE,
                    scene.textures[i].rgb.data());
  }
  glGenerateMipmap(GL_TEXTURE_2D_ARRAY);
  glTexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
  glTexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_WRAP_S, GL_REPEAT);
  glTexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_WRAP_T, GL_REPEAT);
  CheckGl("scene upload");

  if (scene.has_sun && options_.shadows) RenderShadowMap(scene);
  SetSceneUniforms(scene);
}

void GlRenderer::SetSceneUniforms(const Scene& scene) {
  // What does not change between frames is set once: programs keep their uniforms.
  const Eigen::Vector3f sun = scene.sun_direction.normalized();
  glUseProgram(sky_program_);
  glUniform3fv(Loc(sky_program_, "u_zenith"), 1, scene.sky_zenith.data());
  glUniform3fv(Loc(sky_program_, "u_horizon"), 1, scene.sky_horizon.data());
  glUniform3fv(Loc(sky_program_, "u_sun_direction"), 1, sun.data());
  glUniform1i(Loc(sky_program_, "u_use_sun"), scene.has_sun ? 1 : 0);
  glUniform1f(Loc(sky_program_, "u_cloud_cover"), scene.cloud_cover);
  glUniform2fv(Loc(sky_program_, "u_cloud_offset"), 1, scene.cloud_offset.data());
  glUseProgram(program_);
  glUniformMatrix4fv(Loc(program_, "u_light_from_world"), 1, GL_FALSE, light_from_world_.data());
  glUniform1i(Loc(program_, "u_textures"), 0);
  glUniform1i(Loc(program_, "u_shadow_map"), 1);
  glUniform1i(Loc(program_, "u_use_sun"), scene.has_sun ? 1 : 0);
  glUniform1i(Loc(program_, "u_use_shadow"), shadow_texture_ != 0 ? 1 : 0);
  glUniform3fv(Loc(program_, "u_sun_direction"), 1, sun.data());
  glUniform3fv(Loc(program_, "u_sun_color"), 1, scene.sun_color.data());
  glUniform3fv(Loc(program_, "u_ambient"), 1, scene.ambient.data());
  const int num_lights = static_cast<int>(scene.lights.size());
  glUniform1i(Loc(program_, "u_num_lights"), num_lights);
  for (int i = 0; i < num_lights; ++i) {
    const std::string index = "[" + std::to_string(i) + "]";
    glUniform3fv(Loc(program_, ("u_light_position" + index).c_str()), 1, scene.lights[i].position.data());
    glUniform3fv(Loc(program_, ("u_light_color" + index).c_str()), 1, scene.lights[i].color.data());
  }
  CheckGl("scene uniforms");
}

GlRenderer::~GlRenderer() {
  if (!context_) return;
  context_->MakeCurrent();
  glDeleteFramebuffers(1, &fbo_);
  glDeleteRenderbuffers(1, &color_rb_);
  glDeleteRenderbuffers(1, &depth_tex_rb_);
  glDeleteRenderbuffers(1, &zbuffer_rb_);
  glDeleteFramebuffers(1, &shadow_fbo_);
  glDeleteTextures(1, &shadow_texture_);
  glDeleteTextures(1, &texture_);
  glDeleteBuffers(1, &vbo_);
  glDeleteVertexArrays(1, &vao_);
  glDeleteVertexArrays(1, &empty_vao_);
  glDeleteProgram(program_);
  glDeleteProgram(sky_program_);
  glDeleteProgram(shadow_program_);
}

void GlRenderer::RenderShadowMap(const Scene& scene) {
  const Eigen::AlignedBox3f box = scene.shadow_box.isEmpty() ? scene.Bounds() : scene.shadow_box;
  const Eigen::Vector3f centre = box.center();
  const float radius = 0.5f * box.diagonal().norm() + 1.0f;
  // Orthographic view from the sun: z axis towards the scene.
  const Eigen::Vector3f forward = -scene.sun_direction.normalized();
  Eigen::Vector3f up = std::abs(forward.z()) > 0.9f ? Eigen::Vector3f::UnitX() : Eigen::Vector3f::UnitZ();
  const Eigen::Vector3f right = forward.cross(up).normalized();
  up = right.cross(forward);
  Eigen::Matrix4f view = Eigen::Matrix4f::Identity();
  view.block<1, 3>(0, 0) = right.transpose();
  view.block<1, 3>(1, 0) = up.transpose();
  view.block<1, 3>(2, 0) = forward.transpose();
  view.block<3, 1>(0, 3) = -view.block<3, 3>(0, 0) * (centre - forward * radius);
  Eigen::Matrix4f ortho = Eigen::Matrix4f::Identity();
  ortho(0, 0) = 1.0f / radius;
  ortho(1, 1) = 1.0f / radius;
  ortho(2, 2) = 1.0f / radius;  // z in [0, 2 radius] -> [-1, 1]
  ortho(2, 3) = -1.0f;
  light_from_world_ = ortho * view;

  const int n = options_.shadow_map_size;
  glGenTextures(1, &shadow_texture_);
  glBindTexture(GL_TEXTURE_2D, shadow_texture_);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT24, n, n, 0, GL_DEPTH_COMPONENT, GL_FLOAT, nullptr);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_MODE, GL_COMPARE_REF_TO_TEXTURE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_COMPARE_FUNC, GL_LEQUAL);
  glGenFramebuffers(1, &shadow_fbo_);
  glBindFramebuffer(GL_FRAMEBUFFER, shadow_fbo_);
  glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D, shadow_texture_, 0);
  glDrawBuffer(GL_NONE);
  glReadBuffer(GL_NONE);
  SCAL3R_THROW_CHECK(glCheckFramebufferStatus(GL_FRAMEBUFFER) == GL_FRAMEBUFFER_COMPLETE) << "GL: shadow framebuffer incomplete";
  glViewport(0, 0, n, n);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glClear(GL_DEPTH_BUFFER_BIT);
  glEnable(GL_POLYGON_OFFSET_FILL);
  glPolygonOffset(1.5f, 4.0f);
  glUseProgram(shadow_program_);
  glUniformMatrix4fv(Loc(shadow_program_, "u_light_from_world"), 1, GL_FALSE, light_from_world_.data());
  glBindVertexArray(vao_);
  glDrawArrays(GL_TRIANGLES, 0, vertex_count_);
  glDisable(GL_POLYGON_OFFSET_FILL);
  glFinish();
  CheckGl("shadow map");
}

void GlRenderer::EnsureTargets(int width, int height) {
  if (fbo_ != 0 && width == fbo_width_ && height == fbo_height_) return;
  if (fbo_ != 0) {
    glDeleteFramebuffers(1, &fbo_);
    glDeleteRenderbuffers(1, &color_rb_);
    glDeleteRenderbuffers(1, &depth_tex_rb_);
    glDeleteRenderbuffers(1, &zbuffer_rb_);
  }
  glGenFramebuffers(1, &fbo_);
  glBindFramebuffer(GL_FRAMEBUFFER, fbo_);
  glGenRenderbuffers(1, &color_rb_);
  glBindRenderbuffer(GL_RENDERBUFFER, color_rb_);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, width, height);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, color_rb_);
  glGenRenderbuffers(1, &depth_tex_rb_);
  glBindRenderbuffer(GL_RENDERBUFFER, depth_tex_rb_);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_R32F, width, height);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT1, GL_RENDERBUFFER, depth_tex_rb_);
  glGenRenderbuffers(1, &zbuffer_rb_);
  glBindRenderbuffer(GL_RENDERBUFFER, zbuffer_rb_);
  glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, width, height);
  glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, zbuffer_rb_);
  const GLenum buffers[2] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
  glDrawBuffers(2, buffers);
  SCAL3R_THROW_CHECK(glCheckFramebufferStatus(GL_FRAMEBUFFER) == GL_FRAMEBUFFER_COMPLETE)
      << "GL: framebuffer " << width << "x" << height << " incomplete";
  fbo_width_ = width;
  fbo_height_ = height;
  CheckGl("framebuffer");
}

RenderedFrame GlRenderer::Render(const Intrinsics& K, const Eigen::Matrix4d& world_from_cam, const FrameLook& look) {
  SCAL3R_THROW_CHECK(K.Check()) << "invalid Intrinsics";
  context_->MakeCurrent();
  EnsureTargets(K.width, K.height);
  glBindFramebuffer(GL_FRAMEBUFFER, fbo_);
  glViewport(0, 0, K.width, K.height);

  // Image row v is drawn at window row v (the read-back starts at window row 0), so the image is
  // not flipped; this mirrors the winding, which does not matter without face culling.
  const Eigen::Matrix4d cam_from_world = world_from_cam.inverse();
  const double n = options_.near_m, f = options_.far_m;
  Eigen::Matrix4d clip = Eigen::Matrix4d::Zero();
  clip(0, 0) = 2.0 * K.fx / K.width;
  clip(0, 2) = 2.0 * (K.cx + 0.5) / K.width - 1.0;
  clip(1, 1) = 2.0 * K.fy / K.height;
  clip(1, 2) = 2.0 * (K.cy + 0.5) / K.height - 1.0;
  clip(2, 2) = (f + n) / (f - n);
  clip(2, 3) = -2.0 * f * n / (f - n);
  clip(3, 2) = 1.0;
  const Eigen::Matrix4f cam_from_world_f = cam_from_world.cast<float>(), clip_f = clip.cast<float>();
  const Eigen::Vector3f camera_position = world_from_cam.topRightCorner<3, 1>().cast<float>();
  const Eigen::Vector3f gain = look.white_balance * look.exposure;

  const float clear_depth[1] = {-1.0f};
  const float clear_color[4] = {0, 0, 0, 1};
  glClearBufferfv(GL_COLOR, 0, clear_color);
  glClearBufferfv(GL_COLOR, 1, clear_depth);
  glClear(GL_DEPTH_BUFFER_BIT);

  // Sky.
  glDisable(GL_DEPTH_TEST);
  glDepthMask(GL_FALSE);
  glUseProgram(sky_program_);
  const Eigen::Matrix3f rotation = world_from_cam.topLeftCorner<3, 3>().cast<float>();
  glUniformMatrix3fv(Loc(sky_program_, "u_world_from_cam_rotation"), 1, GL_FALSE, rotation.data());
  glUniform4f(Loc(sky_program_, "u_intrinsics"), static_cast<float>(K.fx), static_cast<float>(K.fy),
              static_cast<float>(K.cx), static_cast<float>(K.cy));
  glUniform3fv(Loc(sky_program_, "u_gain"), 1, gain.data());
  glBindVertexArray(empty_vao_);
  glDrawArrays(GL_TRIANGLES, 0, 3);

  // Scene.
  glEnable(GL_DEPTH_TEST);
  glDepthMask(GL_TRUE);
  glDepthFunc(GL_LESS);
  glDisable(GL_CULL_FACE);
  glUseProgram(program_);
  glUniformMatrix4fv(Loc(program_, "u_cam_from_world"), 1, GL_FALSE, cam_from_world_f.data());
  glUniformMatrix4fv(Loc(program_, "u_clip_from_cam"), 1, GL_FALSE, clip_f.data());
  glActiveTexture(GL_TEXTURE0);
  glBindTexture(GL_TEXTURE_2D_ARRAY, texture_);
  glActiveTexture(GL_TEXTURE1);
  glBindTexture(GL_TEXTURE_2D, shadow_texture_);
  glActiveTexture(GL_TEXTURE0);
  glUniform3fv(Loc(program_, "u_camera_position"), 1, camera_position.data());
  glUniform3fv(Loc(program_, "u_gain"), 1, gain.data());
  glUniform1f(Loc(program_, "u_vignette"), look.vignette);
  glUniform2f(Loc(program_, "u_image_center"), 0.5f * K.width, 0.5f * K.height);
  glUniform1f(Loc(program_, "u_inv_radius2"), 4.0f / (static_cast<float>(K.width) * K.width + static_cast<float>(K.height) * K.height));
  glBindVertexArray(vao_);
  // Frustum culling of the chunks (conservative: a chunk is skipped only when all eight corners of
  // its box lie behind the near plane or outside one side plane of the view).
  const double left = -(K.cx + 0.5) / K.fx, right = (K.width - 0.5 - K.cx) / K.fx;
  const double top = -(K.cy + 0.5) / K.fy, bottom = (K.height - 0.5 - K.cy) / K.fy;
  for (const Chunk& chunk : chunks_) {
    bool out_near = true, out_left = true, out_right = true, out_top = true, out_bottom = true;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3f corner = chunk.box.corner(static_cast<Eigen::AlignedBox3f::CornerType>(c));
      const Eigen::Vector4d p = cam_from_world * Eigen::Vector4d(corner.x(), corner.y(), corner.z(), 1.0);
      out_near = out_near && p.z() < n;
      out_left = out_left && p.x() < left * p.z();
      out_right = out_right && p.x() > right * p.z();
      out_top = out_top && p.y() < top * p.z();
      out_bottom = out_bottom && p.y() > bottom * p.z();
    }
    if (out_near || out_left || out_right || out_top || out_bottom) continue;
    glDrawArrays(GL_TRIANGLES, chunk.first, chunk.count);
  }

  RenderedFrame out;
  out.width = K.width;
  out.height = K.height;
  const size_t pixels = static_cast<size_t>(K.width) * K.height;
  rgba_.resize(pixels * 4);
  out.rgb.resize(pixels * 3);
  out.depth.resize(pixels);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glReadPixels(0, 0, K.width, K.height, GL_RGBA, GL_UNSIGNED_BYTE, rgba_.data());
  glReadBuffer(GL_COLOR_ATTACHMENT1);
  glReadPixels(0, 0, K.width, K.height, GL_RED, GL_FLOAT, out.depth.data());
  CheckGl("render");
  for (size_t i = 0; i < pixels; ++i) {
    out.rgb[3 * i] = rgba_[4 * i];
    out.rgb[3 * i + 1] = rgba_[4 * i + 1];
    out.rgb[3 * i + 2] = rgba_[4 * i + 2];
  }
  return out;
}

}  // namespace render
}  // namespace scal3r
