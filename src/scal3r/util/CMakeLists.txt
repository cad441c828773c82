scal3r_add_library(NAME util
  SRCS logging.cc file_util.cc sha256.cc process_stats.cc interrupt.cc net_util.cc
  PUBLIC_DEPS spdlog::spdlog)

# Header-only helpers for tests (util/testing.h): knows where ../shared is.
if(SCAL3R_BUILD_TESTS)
  add_library(scal3r_testing INTERFACE)
  add_library(scal3r::testing ALIAS scal3r_testing)
  target_compile_definitions(scal3r_testing INTERFACE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_libraries(scal3r_testing INTERFACE scal3r::util GTest::gtest)
endif()

scal3r_add_test(MODULE util NAME logging_test SRCS logging_test.cc DEPS scal3r::util)
scal3r_add_test(MODULE util NAME file_util_test SRCS file_util_test.cc DEPS scal3r::util)
scal3r_add_test(MODULE util NAME sha256_test SRCS sha256_test.cc DEPS scal3r::util)
