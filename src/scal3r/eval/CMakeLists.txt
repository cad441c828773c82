scal3r_add_library(NAME eval
  SRCS statistics.cc trajectory_alignment.cc trajectory_metrics.cc trajectory_evaluation.cc reconstruction_metrics.cc
  PUBLIC_DEPS scal3r::io scal3r::geometry)

foreach(name statistics_test trajectory_alignment_test trajectory_metrics_test reconstruction_metrics_test)
  scal3r_add_test(MODULE eval NAME ${name} SRCS ${name}.cc DEPS scal3r::eval)
endforeach()
# Against evo's own numbers on KITTI 00 / TUM fr2-desk (../shared/data/trajectories, or
# $SCAL3R_TRAJECTORY_DATA).
scal3r_add_test(MODULE eval NAME evo_parity_test SRCS evo_parity_test.cc
  DEPS scal3r::eval nlohmann_json::nlohmann_json)
