# The pose-graph backend (no libtorch): graph, factors, optimizers, g2o graphs.
find_library(SCAL3R_CHOLMOD_LIBRARY cholmod REQUIRED)
find_path(SCAL3R_CHOLMOD_INCLUDE cholmod.h PATH_SUFFIXES suitesparse REQUIRED)

scal3r_add_library(NAME backend
  SRCS pose_graph.cc pose_graph_optimizer.cc g2o_graph.cc scal3r_factors.cc online_pose_graph.cc
  PUBLIC_DEPS scal3r::io scal3r::geometry
  PRIVATE_DEPS ${SCAL3R_CHOLMOD_LIBRARY} Threads::Threads OpenMP::OpenMP_CXX)
target_include_directories(scal3r_backend PRIVATE ${SCAL3R_CHOLMOD_INCLUDE})

foreach(name pose_graph_test pose_graph_optimizer_test scal3r_factors_test online_pose_graph_test)
  scal3r_add_test(MODULE backend NAME ${name} SRCS ${name}.cc DEPS scal3r::backend)
endforeach()
# Convergence to the Ceres optima of ../shared/data/posegraphs ($SCAL3R_POSEGRAPH_DATA).
scal3r_add_test(MODULE backend NAME posegraph_optima_test SRCS posegraph_optima_test.cc
  DEPS scal3r::backend nlohmann_json::nlohmann_json)
