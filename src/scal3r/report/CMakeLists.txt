# The HTML run report. three.js (Debian's libjs-three) is embedded when found; without it the
# report keeps its SVG plots and a static view of the cloud.
find_file(SCAL3R_THREE_JS three.min.js PATHS /usr/share/javascript/three NO_DEFAULT_PATH)
find_file(SCAL3R_ORBIT_CONTROLS_JS OrbitControls.js PATHS /usr/share/javascript/three/examples/js/controls
          NO_DEFAULT_PATH)
set(report_srcs report_page.cc svg_plot.cc run_report.cc live_view.cc)
if(SCAL3R_THREE_JS AND SCAL3R_ORBIT_CONTROLS_JS)
  enable_language(ASM)
  configure_file(report_assets.S.in ${CMAKE_CURRENT_BINARY_DIR}/report_assets.S @ONLY)
  list(APPEND report_srcs ${CMAKE_CURRENT_BINARY_DIR}/report_assets.S)
  message(STATUS "report: three.js from ${SCAL3R_THREE_JS}")
else()
  message(STATUS "report: libjs-three not found; reports get static plots only")
endif()
scal3r_add_library(NAME report
  SRCS ${report_srcs}
  PUBLIC_DEPS scal3r::eval scal3r::io
  PRIVATE_DEPS nlohmann_json::nlohmann_json PkgConfig::HTTPLIB)
if(SCAL3R_THREE_JS AND SCAL3R_ORBIT_CONTROLS_JS)
  target_compile_definitions(scal3r_report PRIVATE SCAL3R_REPORT_THREE_JS)
  set_source_files_properties(${CMAKE_CURRENT_BINARY_DIR}/report_assets.S PROPERTIES
    OBJECT_DEPENDS "${SCAL3R_THREE_JS};${SCAL3R_ORBIT_CONTROLS_JS}")
endif()

# Renders the report of a generated run in Debian's headless chromium (skipped, visibly, without it).
scal3r_add_test(MODULE report NAME run_report_test SRCS run_report_test.cc
  DEPS scal3r::report nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs)

# The live view's server on loopback: the page, the event stream read by httplib's client, and
# the page in headless chromium filled from the stream.
scal3r_add_test(MODULE report NAME live_view_test SRCS live_view_test.cc
  DEPS scal3r::report nlohmann_json::nlohmann_json PkgConfig::HTTPLIB)
