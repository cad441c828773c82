# The online pipeline (libtorch through nn/).
scal3r_add_library(NAME pipeline
  SRCS online_pipeline.cc reconstruction.cc benchmark.cc
  PUBLIC_DEPS scal3r::nn scal3r::dist scal3r::backend scal3r::mapping scal3r::render scal3r::export scal3r::report scal3r::eval)
target_precompile_headers(scal3r_pipeline REUSE_FROM scal3r_nn)

# Parity with the reference's streaming loop on ../shared/fixtures/cut3r_tiny_pipeline
# ($SCAL3R_PIPELINE_FIXTURE): references, keyframes, overlap scores, chained poses.
scal3r_add_test(MODULE pipeline NAME pipeline_parity_test SRCS pipeline_parity_test.cc
  DEPS scal3r::pipeline nlohmann_json::nlohmann_json)
if(TARGET scal3r_pipeline_pipeline_parity_test)
  target_precompile_headers(scal3r_pipeline_pipeline_parity_test REUSE_FROM scal3r_nn)
endif()
scal3r_add_test(MODULE pipeline NAME loop_injection_test SRCS loop_injection_test.cc DEPS scal3r::pipeline nlohmann_json::nlohmann_json)
if(TARGET scal3r_pipeline_loop_injection_test)
  target_precompile_headers(scal3r_pipeline_loop_injection_test REUSE_FROM scal3r_nn)
endif()
scal3r_add_test(MODULE pipeline NAME online_pipeline_test SRCS online_pipeline_test.cc DEPS scal3r::pipeline)
if(TARGET scal3r_pipeline_online_pipeline_test)
  target_precompile_headers(scal3r_pipeline_online_pipeline_test REUSE_FROM scal3r_nn)
endif()
# The 7-Scenes cloud score on generated depth (OpenCV writes it), KITTI loop settings.
scal3r_add_test(MODULE pipeline NAME benchmark_test SRCS benchmark_test.cc DEPS scal3r::pipeline opencv_core opencv_imgcodecs)
if(TARGET scal3r_pipeline_benchmark_test)
  target_precompile_headers(scal3r_pipeline_benchmark_test REUSE_FROM scal3r_nn)
endif()
# A NaN / Inf in a backbone output drops the view: the pipeline and a whole run (the committed model).
scal3r_add_test(MODULE pipeline NAME non_finite_test SRCS non_finite_test.cc DEPS scal3r::pipeline)
if(TARGET scal3r_pipeline_non_finite_test)
  target_precompile_headers(scal3r_pipeline_non_finite_test REUSE_FROM scal3r_nn)
  target_compile_definitions(scal3r_pipeline_non_finite_test PRIVATE SCAL3R_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# Saved between views and loaded into a fresh pipeline: the same results bit for bit (fixtures).
scal3r_add_test(MODULE pipeline NAME pipeline_checkpoint_test SRCS pipeline_checkpoint_test.cc DEPS scal3r::pipeline nlohmann_json::nlohmann_json)
if(TARGET scal3r_pipeline_pipeline_checkpoint_test)
  target_precompile_headers(scal3r_pipeline_pipeline_checkpoint_test REUSE_FROM scal3r_nn)
endif()
