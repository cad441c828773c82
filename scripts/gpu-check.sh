#!/usr/bin/env bash
# One prepared check of the CUDA path (issue 19), for a machine with a CUDA GPU and a CUDA libtorch,
# e.g. the one inside a pip PyTorch install:
#   bash scripts/gpu-check.sh "$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')/Torch"
# Builds into build-cuda/ against that libtorch, prints `scal3r info` and nvidia-smi, runs the nn/ tests
# (their parity cases run on the CPU side of the CUDA build), runs a few frames of the tiny fixture model
# on the GPU, and prints `bench forward --device cuda` for 512-dpt in fp32 / bf16 / fp16 and STream3R 518
# in fp32. Everything goes to build-cuda/gpu-check.log as well.
# STATUS: written 2026-12-22 without a GPU or a libtorch 2.x at hand: it has never been run; a first run
# may stop at a compile error where the libtorch 2.x API differs from Debian's 1.13.
set -euo pipefail
cd "$(dirname "$0")/.."
torch_dir="${1:?usage: scripts/gpu-check.sh /path/to/libtorch/share/cmake/Torch}"
log=build-cuda/gpu-check.log
mkdir -p build-cuda
exec > >(tee "$log") 2>&1
nvidia-smi || { echo "gpu-check: no nvidia-smi: not a CUDA machine"; exit 2; }
bash scripts/install-deps.sh
cmake -S . -B build-cuda -G Ninja -DCMAKE_BUILD_TYPE=Release -DTorch_DIR="$torch_dir"
cmake --build build-cuda -j "$(nproc)"
build-cuda/scal3r info
ctest --test-dir build-cuda --output-on-failure -j "$(nproc)" -R '^nn/'
fixture="${SCAL3R_CUT3R_FIXTURE:-../shared/fixtures/cut3r_tiny}"
if [ -f "$fixture/model.pth" ] && [ -f "${fixture}_pipeline/sequence.pth" ]; then
  rm -rf build-cuda/gpu-frames build-cuda/gpu-run
  build-cuda/scal3r export-frames --input "${fixture}_pipeline/sequence.pth" --out build-cuda/gpu-frames
  build-cuda/scal3r run --input build-cuda/gpu-frames --weights "$fixture/model.pth" --out build-cuda/gpu-run \
    --device cuda --max-frames 8
fi
build-cuda/scal3r bench forward --device cuda --configs 512-dpt --precision fp32,bf16,fp16 --threads 1 \
  --json build-cuda/forward-512-dpt.json
build-cuda/scal3r bench forward --device cuda --backbone stream3r --configs 518 --threads 1 \
  --json build-cuda/forward-stream3r-518.json
echo "gpu-check: done; figures in build-cuda/*.json, log in $log"
