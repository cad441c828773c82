cmake_minimum_required(VERSION 3.16)
project(scal3r VERSION 0.1.0 LANGUAGES CXX)

# Build options (see docs/architecture.md).
option(SCAL3R_BUILD_TESTS "Build the GoogleTest suites and register them with ctest" ON)
option(SCAL3R_BUILD_BENCHMARKS "Build the google-benchmark binaries under benchmark/" OFF)
option(SCAL3R_WERROR "Treat compiler warnings as errors" OFF)
option(SCAL3R_ASAN "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SCAL3R_BUILD_FUZZERS "Build the libFuzzer targets under fuzz/ (clang only)" OFF)
option(SCAL3R_USE_CCACHE "Use ccache as compiler launcher when it is installed" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(SCAL3R_USE_CCACHE)
  find_program(SCAL3R_CCACHE ccache)
  if(SCAL3R_CCACHE)
    set(CMAKE_CXX_COMPILER_LAUNCHER "${SCAL3R_CCACHE}")
  endif()
endif()

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(FindDependencies)
include(Scal3rHelpers)

if(SCAL3R_BUILD_TESTS)
  enable_testing()
endif()

add_subdirectory(src)
if(SCAL3R_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
