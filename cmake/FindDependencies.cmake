# Every find_package of the project lives here. All packages come from Debian (see
# scripts/install-deps.sh); nothing is vendored or downloaded.

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.9 REQUIRED)
find_package(yaml-cpp REQUIRED)  # calibration files (io/camera_intrinsics.h)
find_package(Threads REQUIRED)
# libtorch: Debian's libtorch-dev (CPU) by default; -DTorch_DIR=... selects another build (CUDA).
find_package(Torch REQUIRED)
find_package(Ceres 2.1 REQUIRED)
find_package(OpenMP REQUIRED)  # faiss links OpenMP::OpenMP_CXX
find_package(faiss REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc videoio)
# Offscreen rendering (render/): GLVND's libOpenGL + libEGL (Debian libopengl-dev, libegl-dev).
set(OpenGL_GL_PREFERENCE GLVND)
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
# Furniture meshes of Sweet Home 3D catalogues (render/furniture.h): zip archives of OBJ models.
# (libzip's CMake config references the zipcmp tools, a package of its own: find the library.)
find_library(SCAL3R_LIBZIP NAMES zip REQUIRED)
find_path(SCAL3R_LIBZIP_INCLUDE zip.h REQUIRED)
add_library(scal3r_libzip INTERFACE)
target_link_libraries(scal3r_libzip INTERFACE ${SCAL3R_LIBZIP})
target_include_directories(scal3r_libzip INTERFACE ${SCAL3R_LIBZIP_INCLUDE})
find_package(tinyobjloader REQUIRED)
# The live view's HTTP server (report/live_view.h): Debian's cpp-httplib, through its pkg-config
# file (its flags say which build of the library it is: OpenSSL, zlib and brotli support).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

if(SCAL3R_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()

if(SCAL3R_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()
