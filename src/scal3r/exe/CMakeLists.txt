scal3r_add_library(NAME exe_commands
  SRCS command.cc info.cc run.cc export.cc report.cc export_frames.cc eval.cc checkpoint.cc pgo.cc bench.cc bench_forward.cc bench_pgo.cc bench_loop.cc bench_train.cc bench_synth.cc bench_soak.cc synth.cc train.cc train_loop.cc demo.cc benchmark.cc
  PUBLIC_DEPS scal3r::eval scal3r::render scal3r::pipeline scal3r::train scal3r::backend scal3r::mapping scal3r::nn scal3r::util
  PRIVATE_DEPS nlohmann_json::nlohmann_json Ceres::ceres)
target_link_libraries(scal3r_exe_commands PUBLIC CLI11::CLI11)
# The source tree's models/ is the last place FindModelFile looks (a build tree finds it there).
target_compile_definitions(scal3r_exe_commands PRIVATE SCAL3R_SOURCE_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")

target_precompile_headers(scal3r_exe_commands REUSE_FROM scal3r_nn)

add_executable(scal3r scal3r.cc)
target_link_libraries(scal3r PRIVATE scal3r::exe_commands scal3r_preinit)
target_compile_definitions(scal3r PRIVATE SCAL3R_VERSION="${PROJECT_VERSION}")
scal3r_target_flags(scal3r)
# The binary lands at build/scal3r, as the README promises.
set_target_properties(scal3r PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}")
# cmake --install: <prefix>/bin/scal3r and the embedded models in <prefix>/share/scal3r/models.
install(TARGETS scal3r RUNTIME DESTINATION bin)
install(DIRECTORY "${PROJECT_SOURCE_DIR}/models/" DESTINATION share/scal3r/models
        FILES_MATCHING PATTERN "*.safetensors" PATTERN "README.md")

# Tests that run the real binary as a user does (exit codes, messages, outputs).
function(scal3r_add_cli_test name)
  scal3r_add_test(MODULE exe NAME ${name} SRCS ${name}.cc
    DEPS scal3r::util nlohmann_json::nlohmann_json ${ARGN})
  if(SCAL3R_BUILD_TESTS)
    target_compile_definitions(scal3r_exe_${name} PRIVATE SCAL3R_BINARY="$<TARGET_FILE:scal3r>")
    add_dependencies(scal3r_exe_${name} scal3r)
  endif()
endfunction()

scal3r_add_cli_test(eval_cli_test)
scal3r_add_cli_test(checkpoint_cli_test)
scal3r_add_cli_test(pgo_cli_test)
scal3r_add_cli_test(run_cli_test opencv_core opencv_imgcodecs opencv_videoio)
scal3r_add_cli_test(export_cli_test scal3r::io opencv_core opencv_imgcodecs)
scal3r_add_cli_test(run_stream3r_cli_test opencv_core opencv_imgcodecs)
scal3r_add_cli_test(train_cli_test scal3r::io opencv_core opencv_imgcodecs Eigen3::Eigen)
scal3r_add_cli_test(bench_cli_test)
scal3r_add_cli_test(info_cli_test)
scal3r_add_cli_test(synth_cli_test)
# `benchmark`: mini-datasets in every layout, shards + merge = one run, resume after kill -9.
scal3r_add_cli_test(benchmark_cli_test scal3r::io opencv_core opencv_imgcodecs Eigen3::Eigen)
# `run --serve`: the live view of a run read on loopback (httplib's client).
scal3r_add_cli_test(serve_cli_test scal3r::io scal3r::report PkgConfig::HTTPLIB)
# The committed demonstration model (models/): metadata, a run without --weights, depth bounds.
scal3r_add_cli_test(embedded_model_test scal3r::io)
if(SCAL3R_BUILD_TESTS)
  target_compile_definitions(scal3r_exe_embedded_model_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# `train` as a group of processes on loopback (Gloo): 2 x batch 2 = 1 x batch 4, resume, a killed rank.
scal3r_add_cli_test(train_dist_cli_test scal3r::io opencv_core opencv_imgcodecs Eigen3::Eigen)
if(SCAL3R_BUILD_TESTS)
  target_compile_definitions(scal3r_exe_train_dist_cli_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# kill -9 of `run` at many moments: every output present is readable (the committed model).
scal3r_add_cli_test(run_kill_test scal3r::io)
if(SCAL3R_BUILD_TESTS)
  target_compile_definitions(scal3r_exe_run_kill_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# --checkpoint-every / --resume: killed and interrupted runs resume to the uninterrupted outputs.
scal3r_add_cli_test(run_resume_test scal3r::util)
if(SCAL3R_BUILD_TESTS)
  target_compile_definitions(scal3r_exe_run_resume_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# `run` on a live input: an HTTP MJPEG stream on loopback (drops, SIGTERM, bad streams).
scal3r_add_cli_test(run_live_cli_test scal3r::io opencv_core opencv_imgcodecs Eigen3::Eigen PkgConfig::HTTPLIB)
if(SCAL3R_BUILD_TESTS)
  target_compile_definitions(scal3r_exe_run_live_cli_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
