scal3r_add_library(NAME io
  SRCS trajectory.cc trajectory_io.cc association.cc
       mapped_file.cc tensor_view.cc zip_archive.cc pickle.cc checkpoint.cc safetensors.cc
       g2o_io.cc image_preprocess.cc ply_writer.cc frame_source.cc live_source.cc npy.cc tartanair.cc benchmark_datasets.cc model_metadata.cc
       camera_intrinsics.cc colmap_model.cc run_cameras.cc
  PUBLIC_DEPS scal3r::geometry nlohmann_json::nlohmann_json
  PRIVATE_DEPS yaml-cpp opencv_core opencv_imgcodecs opencv_imgproc opencv_videoio)
target_include_directories(scal3r_io PRIVATE ${OpenCV_INCLUDE_DIRS})

foreach(name trajectory_io_test association_test pickle_test safetensors_test tensor_view_test npy_test model_metadata_test
    camera_intrinsics_test colmap_model_test ply_writer_test)
  scal3r_add_test(MODULE io NAME ${name} SRCS ${name}.cc DEPS scal3r::io)
endforeach()
# Against ../shared/fixtures/checkpoints (or $SCAL3R_CHECKPOINT_FIXTURE).
scal3r_add_test(MODULE io NAME checkpoint_fixture_test SRCS checkpoint_fixture_test.cc
  DEPS scal3r::io)
# Pillow-exact preprocessing (../shared/fixtures/preprocess or $SCAL3R_PREPROCESS_FIXTURE).
scal3r_add_test(MODULE io NAME preprocess_parity_test SRCS preprocess_parity_test.cc
  DEPS scal3r::io nlohmann_json::nlohmann_json)
# The benchmark datasets' readers on tiny sequences the test writes in each layout (OpenCV images).
scal3r_add_test(MODULE io NAME benchmark_datasets_test SRCS benchmark_datasets_test.cc
  DEPS scal3r::io opencv_core opencv_imgcodecs)
if(SCAL3R_BUILD_TESTS)
  target_include_directories(scal3r_io_benchmark_datasets_test PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
# Live input from an HTTP MJPEG stream served on loopback (httplib), read by OpenCV's FFmpeg backend.
scal3r_add_test(MODULE io NAME live_source_test SRCS live_source_test.cc
  DEPS scal3r::io opencv_core opencv_imgcodecs PkgConfig::HTTPLIB)
if(SCAL3R_BUILD_TESTS)
  target_include_directories(scal3r_io_live_source_test PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
