// An OpenGL 3.3 core context without a window: EGL on Mesa's surfaceless platform (llvmpipe on a
// machine without GPU or X server; the same code runs on a GPU driver that offers the platform or
// EGL devices). Rendering goes into framebuffer objects only.
#pragma once

#include <memory>
#include <string>

namespace scal3r {
namespace render {

class EglContext {
 public:
  // Creates the display and a core-profile context and makes it current on this thread. Throws
  // scal3r::Error naming what is missing (libEGL, the surfaceless platform, a GL 3.3 core driver;
  // Debian: libegl-dev libegl-mesa0 libgl1-mesa-dri libopengl-dev).
  static std::unique_ptr<EglContext> Create();
  ~EglContext();
  EglContext(const EglContext&) = delete;
  EglContext& operator=(const EglContext&) = delete;

  // Makes the context current on the calling thread (one thread at a time).
  void MakeCurrent() const;
  // "4.5 (Core Profile) Mesa 22.3.6 | llvmpipe (LLVM 15.0.6, 256 bits)".
  const std::string& description() const { return description_; }

 private:
  EglContext() = default;
  void* display_ = nullptr;
  void* context_ = nullptr;
  std::string description_;
};

}  // namespace render
}  // namespace scal3r
