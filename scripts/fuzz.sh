#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan) into build-fuzz/ and runs each one for
# a while, seeded with the checkpoint fixtures. Not part of CI.
# Usage: bash scripts/fuzz.sh [seconds per target, default 60]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSCAL3R_BUILD_FUZZERS=ON -DSCAL3R_BUILD_TESTS=OFF -DSCAL3R_USE_CCACHE=OFF >/dev/null
cmake --build build-fuzz -j "$(nproc)" --target pickle_fuzzer checkpoint_fuzzer safetensors_fuzzer
fixtures=../shared/fixtures/checkpoints
corpus=$(mktemp -d)
trap 'rm -rf "$corpus"' EXIT
for target in pickle_fuzzer checkpoint_fuzzer safetensors_fuzzer; do
  mkdir -p "$corpus/$target"
  if [ -d "$fixtures" ]; then
    case "$target" in
      safetensors_fuzzer) find "$fixtures" -name '*.safetensors' -exec cp {} "$corpus/$target/" \; ;;
      checkpoint_fuzzer) find "$fixtures" -type f ! -name '*.json' ! -name '*.md' -exec cp {} "$corpus/$target/" \; ;;
      pickle_fuzzer)
        # The data.pkl records of the zip fixtures, cut out with unzip's help where available.
        if command -v unzip >/dev/null; then
          for f in "$fixtures"/*.pth "$fixtures"/*.ckpt; do
            unzip -p "$f" '*/data.pkl' > "$corpus/$target/$(basename "$f").pkl" 2>/dev/null || true
          done
        fi ;;
    esac
  fi
  echo "== $target: ${seconds}s, $(ls "$corpus/$target" | wc -l) seeds"
  "build-fuzz/fuzz/$target" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
    -print_final_stats=1 "$corpus/$target" 2>&1 | tail -n 12
done
