# Multi-process work on libtorch's c10d: TCPStore rendezvous, Gloo (CPU) or NCCL (CUDA) collectives.
# Gloo's headers come from Debian's libgloo-dev (its code is in libtorch_cpu); NCCL only with a CUDA
# libtorch built with it (-DSCAL3R_WITH_NCCL=ON).
find_path(GLOO_INCLUDE_DIR gloo/algorithm.h)
find_library(GLOO_LIBRARY gloo)
option(SCAL3R_WITH_NCCL "c10d's ProcessGroupNCCL (a CUDA libtorch built with NCCL)" OFF)
scal3r_add_library(NAME dist
  SRCS dist_options.cc process_group.cc
  PUBLIC_DEPS scal3r::util ${TORCH_LIBRARIES})
if(GLOO_INCLUDE_DIR AND GLOO_LIBRARY)
  target_include_directories(scal3r_dist PRIVATE ${GLOO_INCLUDE_DIR})
  target_compile_definitions(scal3r_dist PRIVATE USE_C10D_GLOO)
  target_link_libraries(scal3r_dist PRIVATE ${GLOO_LIBRARY})
else()
  message(WARNING "gloo headers not found (Debian: libgloo-dev): scal3r's multi-process training runs without Gloo")
endif()
if(SCAL3R_WITH_NCCL)
  target_compile_definitions(scal3r_dist PRIVATE USE_C10D_NCCL)
endif()

# Two and three processes on loopback: collectives, the store queue, a killed rank, a rendezvous timeout.
scal3r_add_test(MODULE dist NAME process_group_test SRCS process_group_test.cc DEPS scal3r::dist)
