# Keyframes and place recognition (no libtorch): FAISS behind PlaceIndex, the loop-candidate logic.
scal3r_add_library(NAME mapping
  SRCS faiss_place_index.cc loop_detector.cc
  PUBLIC_DEPS scal3r::io scal3r::geometry Eigen3::Eigen
  PRIVATE_DEPS faiss)

scal3r_add_test(MODULE mapping NAME loop_detector_test SRCS loop_detector_test.cc DEPS scal3r::mapping)
