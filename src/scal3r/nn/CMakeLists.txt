# libtorch lives here (and in pipeline/, train/, exe/) only.
scal3r_add_library(NAME nn
  SRCS model_string.cc torch_util.cc precision.cc flop_counter.cc layers.cc dpt_head.cc cut3r_model.cc state_update.cc cut3r_stream.cc
       cut3r_loader.cc loop_descriptor.cc state_dict.cc stream3r_model.cc
       stream3r_loader.cc stream3r_stream.cc backbone.cc
  PUBLIC_DEPS scal3r::io ${TORCH_LIBRARIES})
target_precompile_headers(scal3r_nn PRIVATE <torch/torch.h>)

scal3r_add_test(MODULE nn NAME model_string_test SRCS model_string_test.cc DEPS scal3r::nn)
scal3r_add_test(MODULE nn NAME layers_test SRCS layers_test.cc DEPS scal3r::nn)
scal3r_add_test(MODULE nn NAME cut3r_loader_test SRCS cut3r_loader_test.cc DEPS scal3r::nn)
# Parity with the reference on ../shared/fixtures/cut3r_tiny (or $SCAL3R_CUT3R_FIXTURE).
scal3r_add_test(MODULE nn NAME cut3r_parity_test SRCS cut3r_parity_test.cc DEPS scal3r::nn)
# The TTT3R state update against the reference (../shared/fixtures/cut3r_tiny_ttt3r or $SCAL3R_TTT3R_FIXTURE).
scal3r_add_test(MODULE nn NAME ttt3r_parity_test SRCS ttt3r_parity_test.cc
  DEPS scal3r::nn nlohmann_json::nlohmann_json)
# The full configurations' key -> shape lists (../shared/fixtures/manifests, or $SCAL3R_MANIFESTS).
scal3r_add_test(MODULE nn NAME cut3r_manifest_test SRCS cut3r_manifest_test.cc
  DEPS scal3r::nn nlohmann_json::nlohmann_json)
# Loop-closure descriptor parity (../shared/fixtures/salad_tiny or $SCAL3R_SALAD_FIXTURE).
scal3r_add_test(MODULE nn NAME salad_parity_test SRCS salad_parity_test.cc
  DEPS scal3r::nn nlohmann_json::nlohmann_json)
# Parity with the reference on ../shared/fixtures/stream3r_tiny (or $SCAL3R_STREAM3R_FIXTURE).
scal3r_add_test(MODULE nn NAME stream3r_parity_test SRCS stream3r_parity_test.cc DEPS scal3r::nn)
# The full-size Scal3R-STream3R key -> shape list (../shared/fixtures/manifests/scal3r_stream3r.json).
scal3r_add_test(MODULE nn NAME stream3r_manifest_test SRCS stream3r_manifest_test.cc
  DEPS scal3r::nn nlohmann_json::nlohmann_json)
scal3r_add_test(MODULE nn NAME stream3r_stream_test SRCS stream3r_stream_test.cc DEPS scal3r::nn)
# bf16 autocast on the CPU: float32 outputs close to float32's on a random model.
scal3r_add_test(MODULE nn NAME precision_test SRCS precision_test.cc DEPS scal3r::nn)
foreach(t precision_test stream3r_stream_test stream3r_parity_test stream3r_manifest_test model_string_test layers_test cut3r_loader_test cut3r_parity_test ttt3r_parity_test cut3r_manifest_test
          salad_parity_test)
  if(TARGET scal3r_nn_${t})
    target_precompile_headers(scal3r_nn_${t} REUSE_FROM scal3r_nn)
  endif()
endforeach()
# The FLOP counter of bench forward: products, convolutions, stages, autocast counted once.
scal3r_add_test(MODULE nn NAME flop_counter_test SRCS flop_counter_test.cc DEPS scal3r::nn)
