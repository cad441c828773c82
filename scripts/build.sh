#!/usr/bin/env bash
# Set-up on a fresh machine: installs the Debian packages (scripts/install-deps.sh), configures a
# Release build in build/ and builds everything. The binary is build/scal3r.
# Extra arguments go to CMake's configure step, e.g. -DTorch_DIR=/opt/libtorch/share/cmake/Torch.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release "$@"
cmake --build build -j "$(nproc)"
