scal3r_add_library(NAME export
  SRCS run_export.cc
  PUBLIC_DEPS scal3r::io
  PRIVATE_DEPS nlohmann_json::nlohmann_json)

# Against Debian's colmap (skipped, visibly, when it is not installed).
scal3r_add_test(MODULE export NAME run_export_test SRCS run_export_test.cc
  DEPS scal3r::export nlohmann_json::nlohmann_json)
