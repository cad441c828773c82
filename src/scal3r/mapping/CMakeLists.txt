# Keyframes and place recognition (no libtorch): FAISS behind PlaceIndex, the loop-candidate logic.
scal3r_add_library(NAME mapping
  SRCS faiss_place_index.cc loop_detector.cc keyframe_selector.cc reference_buffer.cc
  PUBLIC_DEPS scal3r::io scal3r::geometry Eigen3::Eigen
  PRIVATE_DEPS faiss)

scal3r_add_test(MODULE mapping NAME loop_detector_test SRCS loop_detector_test.cc DEPS scal3r::mapping)
# Keyframe decisions of the reference pipeline ($SCAL3R_PIPELINE_FIXTURE, default
# ../shared/fixtures/cut3r_tiny_pipeline).
scal3r_add_test(MODULE mapping NAME keyframe_pipeline_parity_test SRCS keyframe_pipeline_parity_test.cc
  DEPS scal3r::mapping nlohmann_json::nlohmann_json)
scal3r_add_test(MODULE mapping NAME reference_buffer_test SRCS reference_buffer_test.cc
  DEPS scal3r::mapping nlohmann_json::nlohmann_json)
