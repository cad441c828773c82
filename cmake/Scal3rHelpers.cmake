# Helpers that give every module the same shape: one library per module (scal3r_<module>, alias
# scal3r::<module>), one test binary per _test.cc registered as module/name_test.

# Flags applied per target, never through global CMAKE_CXX_FLAGS.
function(scal3r_target_flags target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  if(SCAL3R_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(SCAL3R_BUILD_FUZZERS)
    # Coverage instrumentation for libFuzzer, and the sanitizers the fuzz targets link.
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
  endif()
  if(SCAL3R_ASAN)
    target_compile_options(${target} PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer)
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endif()
endfunction()

# scal3r_add_library(NAME util SRCS a.cc b.cc PUBLIC_DEPS ... PRIVATE_DEPS ...)
function(scal3r_add_library)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  set(target scal3r_${ARG_NAME})
  add_library(${target} STATIC ${ARG_SRCS})
  add_library(scal3r::${ARG_NAME} ALIAS ${target})
  target_include_directories(${target} PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/src>)
  target_link_libraries(${target} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  scal3r_target_flags(${target})
endfunction()

# scal3r_add_test(MODULE geometry NAME so3_test SRCS so3_test.cc DEPS scal3r::geometry [LABELS ...])
# Registers the ctest test "<module>/<name>". Tests find ../shared through util/testing.h.
function(scal3r_add_test)
  if(NOT SCAL3R_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "MODULE;NAME" "SRCS;DEPS;LABELS" ${ARGN})
  set(target scal3r_${ARG_MODULE}_${ARG_NAME})
  add_executable(${target} ${ARG_SRCS})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS} scal3r::testing GTest::gmock GTest::gtest_main scal3r_preinit)
  scal3r_target_flags(${target})
  add_test(NAME ${ARG_MODULE}/${ARG_NAME} COMMAND ${target})
  # A test binary that skipped a case (GTEST_SKIP, e.g. without ../shared) is reported as skipped.
  set_tests_properties(${ARG_MODULE}/${ARG_NAME} PROPERTIES SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
  if(ARG_LABELS)
    set_tests_properties(${ARG_MODULE}/${ARG_NAME} PROPERTIES LABELS "${ARG_LABELS}")
  endif()
endfunction()
