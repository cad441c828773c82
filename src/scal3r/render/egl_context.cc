#include "scal3r/render/egl_context.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#define GL_GLEXT_PROTOTYPES
#include <GL/gl.h>

#include <cstring>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

const char* kPackages = "Debian packages libegl-dev libegl-mesa0 libgl1-mesa-dri libopengl-dev";

std::string EglErrorName(EGLint e) {
  switch (e) {
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    default: return "EGL error " + std::to_string(e);
  }
}

bool HasExtension(const char* list, const char* name) {
  if (list == nullptr) return false;
  const size_t n = std::strlen(name);
  for (const char* p = list; (p = std::strstr(p, name)) != nullptr; p += n) {
    if ((p == list || p[-1] == ' ') && (p[n] == ' ' || p[n] == '\0')) return true;
  }
  return false;
}

}  // namespace

std::unique_ptr<EglContext> EglContext::Create() {
  const char* client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  SCAL3R_THROW_CHECK(client != nullptr) << "EGL: no client extensions (is libEGL from " << kPackages
                                        << " installed?)";
  auto get_platform_display =
      reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(eglGetProcAddress("eglGetPlatformDisplayEXT"));
  SCAL3R_THROW_CHECK(get_platform_display != nullptr) << "EGL: eglGetPlatformDisplayEXT missing (" << kPackages << ")";
  EGLDisplay display = EGL_NO_DISPLAY;
  if (HasExtension(client, "EGL_MESA_platform_surfaceless")) {
    display = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
  }
  if (display == EGL_NO_DISPLAY && HasExtension(client, "EGL_EXT_platform_device")) {
    auto query_devices = reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
    EGLDeviceEXT devices[8];
    EGLint count = 0;
    if (query_devices != nullptr && query_devices(8, devices, &count) && count > 0) {
      display = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[0], nullptr);
    }
  }
  SCAL3R_THROW_CHECK(display != EGL_NO_DISPLAY)
      << "EGL: neither the surfaceless platform (EGL_MESA_platform_surfaceless) nor an EGL device is available; "
      << "install " << kPackages << " (Mesa's llvmpipe renders without GPU or X server)";
  EGLint major = 0, minor = 0;
  SCAL3R_THROW_CHECK(eglInitialize(display, &major, &minor))
      << "EGL: eglInitialize failed (" << EglErrorName(eglGetError()) << "); is libgl1-mesa-dri installed?";
  SCAL3R_THROW_CHECK(eglBindAPI(EGL_OPENGL_API)) << "EGL: desktop OpenGL is not available (" << kPackages << ")";
  const EGLint attributes[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 3,
                               EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
  EGLConfig config = nullptr;  // EGL_NO_CONFIG_KHR: surfaceless contexts need no config
  if (!HasExtension(eglQueryString(display, EGL_EXTENSIONS), "EGL_KHR_no_config_context")) {
    const EGLint config_attributes[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLint n = 0;
    SCAL3R_THROW_CHECK(eglChooseConfig(display, config_attributes, &config, 1, &n) && n == 1)
        << "EGL: no OpenGL config";
  }
  EGLContext context = eglCreateContext(display, config, EGL_NO_CONTEXT, attributes);
  SCAL3R_THROW_CHECK(context != EGL_NO_CONTEXT) << "EGL: cannot create an OpenGL 3.3 core context ("
                                                << EglErrorName(eglGetError()) << ")";
  std::unique_ptr<EglContext> result(new EglContext());
  result->display_ = display;
  result->context_ = context;
  result->MakeCurrent();
  const char* version = reinterpret_cast<const char*>(glGetString(GL_VERSION));
  const char* renderer = reinterpret_cast<const char*>(glGetString(GL_RENDERER));
  result->description_ = std::string(version ? version : "?") + " | " + (renderer ? renderer : "?");
  return result;
}

EglContext::~EglContext() {
  if (display_ != nullptr) {
    eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    if (context_ != nullptr) eglDestroyContext(display_, context_);
    // The display is shared by every context of the process: left initialised.
  }
}

void EglContext::MakeCurrent() const {
  SCAL3R_THROW_CHECK(eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_))
      << "EGL: eglMakeCurrent failed (" << EglErrorName(eglGetError()) << ")";
}

}  // namespace render
}  // namespace scal3r
