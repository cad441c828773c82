scal3r_add_library(NAME util
  SRCS logging.cc file_util.cc sha256.cc process_stats.cc process_tuning.cc interrupt.cc net_util.cc
  PUBLIC_DEPS spdlog::spdlog)

# The pre-initialiser every scal3r executable links (util/process_tuning.h): an object, so that its
# .preinit_array entry is not left out of the link as an unreferenced archive member.
add_library(scal3r_preinit OBJECT process_tuning_preinit.cc)
target_include_directories(scal3r_preinit PRIVATE ${PROJECT_SOURCE_DIR}/src)
scal3r_target_flags(scal3r_preinit)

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
scal3r_add_test(MODULE util NAME process_tuning_test SRCS process_tuning_test.cc DEPS scal3r::util)
