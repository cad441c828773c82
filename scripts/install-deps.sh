#!/usr/bin/env bash
# Installs every Debian package scal3r needs to build, test and run. Idempotent: packages that are
# already installed are left alone, and apt-get is only called when something is missing.
# Usage: sudo bash scripts/install-deps.sh   (run as root; no sudo needed when already root)
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake ninja-build ccache pkg-config git
  # fuzzing (scripts/fuzz.sh): clang with libFuzzer and the sanitizer runtimes; unzip for seeds
  clang libclang-rt-14-dev unzip
  # the training fixture's TartanAir archive (tar -xJf in train_parity_test)
  tar xz-utils
  # numerics and geometry
  libeigen3-dev libceres-dev libsuitesparse-dev libnanoflann-dev
  # CLI, logging, config and data formats
  libcli11-dev libspdlog-dev libfmt-dev nlohmann-json3-dev libyaml-cpp-dev
  # testing and benchmarking
  libgtest-dev libgmock-dev libbenchmark-dev
  # neural network runtime and its fast BLAS (without libopenblas0-pthread libtorch falls back to
  # ATLAS and runs 3-6x slower)
  libtorch-dev libopenblas0-pthread
  # multi-process training and benchmarks (dist/): the headers of the Gloo that libtorch's c10d links
  libgloo-dev
  # place recognition and images
  libfaiss-dev libopencv-dev
  # offscreen rendering of synthetic worlds (scal3r synth): EGL surfaceless on Mesa's llvmpipe
  libegl-dev libegl-mesa0 libgl1-mesa-dri libopengl-dev libgl-dev libzip-dev libtinyobjloader-dev
  # the exports' real-tool checks (export/, exe/export_cli_test: colmap model_analyzer / model_converter)
  colmap
  # the run report: three.js embedded at build time (report/), and the headless browser its test opens
  libjs-three chromium
  # the live view of `scal3r run --serve` (report/live_view.h): a small HTTP server library
  libcpp-httplib-dev
  # photographic textures and CC0 furniture meshes for synthetic worlds, read at run time
  # (optional at run time; see docs/synth.md)
  mate-backgrounds sweethome3d-furniture
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages already installed"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "install-deps: done"
