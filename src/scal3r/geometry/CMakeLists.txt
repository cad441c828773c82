scal3r_add_library(NAME geometry
  SRCS so3.cc rigid3.cc sim3.cc rotation.cc umeyama.cc
  PUBLIC_DEPS scal3r::util Eigen3::Eigen)

foreach(name lie_group_test so3_test rigid3_test sim3_test rotation_test umeyama_test)
  scal3r_add_test(MODULE geometry NAME ${name} SRCS ${name}.cc DEPS scal3r::geometry)
endforeach()
