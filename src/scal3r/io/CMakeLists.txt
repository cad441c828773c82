scal3r_add_library(NAME io
  SRCS trajectory.cc trajectory_io.cc association.cc
  PUBLIC_DEPS scal3r::geometry)

foreach(name trajectory_io_test association_test)
  scal3r_add_test(MODULE io NAME ${name} SRCS ${name}.cc DEPS scal3r::io)
endforeach()
