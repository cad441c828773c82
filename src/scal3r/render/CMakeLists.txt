# Offscreen rendering of synthetic worlds (EGL surfaceless + OpenGL 3.3 core; no libtorch).
scal3r_add_library(NAME render
  SRCS egl_context.cc gl_renderer.cc scene.cc textures.cc furniture.cc world.cc camera_path.cc synth.cc
  PUBLIC_DEPS scal3r::io scal3r::geometry nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE_DEPS OpenGL::EGL OpenGL::OpenGL scal3r_libzip tinyobjloader::tinyobjloader opencv_core opencv_imgcodecs opencv_imgproc)
target_include_directories(scal3r_render PRIVATE ${OpenCV_INCLUDE_DIRS})

foreach(name render_geometry_test synth_test furniture_test)
  scal3r_add_test(MODULE render NAME ${name} SRCS ${name}.cc DEPS scal3r::render scal3r::io opencv_core opencv_imgcodecs)
endforeach()
