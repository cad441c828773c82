# Training: the relative-pose tokens on a frozen backbone, and CUT3R backbones from scratch (libtorch).
scal3r_add_library(NAME train
  SRCS relpose_loss.cc cut3r_loss.cc backbone_training.cc trainer.cc tartanair_dataset.cc training_run.cc loop_training.cc adamw_util.cc
  PUBLIC_DEPS scal3r::nn scal3r::dist scal3r::io ${TORCH_LIBRARIES})
target_precompile_headers(scal3r_train REUSE_FROM scal3r_nn)

# Parity with the reference's training step on ../shared/fixtures/train_tiny (or $SCAL3R_TRAIN_FIXTURE).
scal3r_add_test(MODULE train NAME train_parity_test SRCS train_parity_test.cc DEPS scal3r::train)
scal3r_add_test(MODULE train NAME tartanair_dataset_test SRCS tartanair_dataset_test.cc DEPS scal3r::train opencv_imgcodecs)
# CUT3R's own objective (cut3r-training.md section 8 properties, finite differences).
scal3r_add_test(MODULE train NAME cut3r_loss_test SRCS cut3r_loss_test.cc DEPS scal3r::train)
# The backbone stage: initialisation, trainable set, overfitting a known scene, resume, depth metrics.
scal3r_add_test(MODULE train NAME backbone_training_test SRCS backbone_training_test.cc DEPS scal3r::train)
# The loop descriptor's training: overlap from depth, the multi-similarity loss and miner, batches, recall.
scal3r_add_test(MODULE train NAME loop_training_test SRCS loop_training_test.cc DEPS scal3r::train)
foreach(t train_parity_test tartanair_dataset_test cut3r_loss_test backbone_training_test loop_training_test)
  if(TARGET scal3r_train_${t})
    target_precompile_headers(scal3r_train_${t} REUSE_FROM scal3r_nn)
  endif()
endforeach()
