#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan) into build-fuzz/ and runs each one,
# seeded with the checkpoint fixtures, the shared trajectories and pose graphs, and the outputs
# of a small `scal3r run` (build/scal3r, when built: PLY, cameras.json, COLMAP, .npy). Not part
# of CI.
# Usage: bash scripts/fuzz.sh [seconds per target, default 60] [runs per target, default: no limit]
#        (FUZZ_TARGETS="ply_fuzzer g2o_fuzzer" bash scripts/fuzz.sh ... runs only those)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
runs="${2:--1}"
checkpoint_targets=(pickle_fuzzer checkpoint_fuzzer safetensors_fuzzer)
reader_targets=(ply_fuzzer calib_fuzzer npy_fuzzer npz_fuzzer tum_fuzzer kitti_fuzzer euroc_fuzzer g2o_fuzzer
                colmap_text_fuzzer colmap_bin_fuzzer run_cameras_fuzzer)
CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSCAL3R_BUILD_FUZZERS=ON -DSCAL3R_BUILD_TESTS=OFF -DSCAL3R_USE_CCACHE=OFF >/dev/null
cmake --build build-fuzz -j "$(nproc)" --target "${checkpoint_targets[@]}" "${reader_targets[@]}"
fixtures=../shared/fixtures/checkpoints
data=../shared/data
corpus=$(mktemp -d)
trap 'rm -rf "$corpus"' EXIT

# Seeds for the readers: a tiny run of the embedded model (48x32 frames, every 8th pixel).
run_dir="$corpus/run"
if [ -x build/scal3r ]; then
  build/scal3r run --input 'synth:indoor?seed=9&frames=3&size=48x32' --out "$run_dir" --point-subsample 8 \
    --save-maps --export colmap >/dev/null 2>&1 || true
fi
seed() {  # seed TARGET FILE...
  mkdir -p "$corpus/$1"
  local target=$1
  shift
  for f in "$@"; do [ -f "$f" ] && cp "$f" "$corpus/$target/$(basename "$f")"; done
  return 0
}
colmap_seed() {  # colmap_seed TARGET EXT MARKER: the three files joined at the markers
  local sparse="$run_dir/colmap/sparse/0"
  mkdir -p "$corpus/$1"
  if [ -f "$sparse/cameras.$2" ]; then
    { cat "$sparse/cameras.$2"; printf '%b' "$3"; cat "$sparse/images.$2"; printf '%b' "$3"; \
      head -c 4000 "$sparse/points3D.$2"; } > "$corpus/$1/model"
  fi
}
for target in "${checkpoint_targets[@]}" "${reader_targets[@]}"; do mkdir -p "$corpus/$target"; done
if [ -d "$fixtures" ]; then
  find "$fixtures" -name '*.safetensors' -exec cp {} "$corpus/safetensors_fuzzer/" \;
  find "$fixtures" -type f ! -name '*.json' ! -name '*.md' -exec cp {} "$corpus/checkpoint_fuzzer/" \;
  # The data.pkl records of the zip fixtures, cut out with unzip's help where available.
  if command -v unzip >/dev/null; then
    for f in "$fixtures"/*.pth "$fixtures"/*.ckpt; do
      unzip -p "$f" '*/data.pkl' > "$corpus/pickle_fuzzer/$(basename "$f").pkl" 2>/dev/null || true
    done
  fi
fi
seed ply_fuzzer "$run_dir/points.ply"
printf 'width: 640\nheight: 480\ncalibration: [535.4, 539.2, 320.1, 247.6]\n' > "$corpus/calib_fuzzer/calib.yaml"
printf 'width: 64\nheight: 48\ncalibration: [50, 50, 32, 24, 0.1, -0.01, 0.001, 0.002]\n' > "$corpus/calib_fuzzer/dist.yaml"
seed npy_fuzzer "$(ls "$run_dir"/maps/*_conf.npy 2>/dev/null | head -n 1)"
# .npz: a zip of those arrays (python3's zipfile, stored and deflated).
if command -v python3 >/dev/null && ls "$run_dir"/maps/*.npy >/dev/null 2>&1; then
  python3 - "$corpus/npz_fuzzer" "$run_dir"/maps/*.npy <<'PY'
import sys, zipfile
out, arrays = sys.argv[1], sys.argv[2:4]
for name, mode in (("stored.npz", zipfile.ZIP_STORED), ("deflated.npz", zipfile.ZIP_DEFLATED)):
    with zipfile.ZipFile(f"{out}/{name}", "w", mode) as z:
        for i, a in enumerate(arrays):
            z.write(a, f"arr_{i}.npy")
PY
fi
seed tum_fuzzer "$data/trajectories/fr2_desk_groundtruth.txt" "$run_dir/trajectory.tum"
seed kitti_fuzzer "$data/trajectories/KITTI_00_gt.txt"
printf '#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n1403636579758555392,4.68,-1.78,0.79,0.53,-0.15,-0.82,-0.08\n' \
  > "$corpus/euroc_fuzzer/data.csv"
seed g2o_fuzzer "$data/posegraphs/smallGrid3D.g2o"
colmap_seed colmap_text_fuzzer txt '\n@@\n'
colmap_seed colmap_bin_fuzzer bin '@@@@'
seed run_cameras_fuzzer "$run_dir/cameras.json"
rm -rf "$run_dir"

for target in ${FUZZ_TARGETS:-${checkpoint_targets[*]} ${reader_targets[*]}}; do
  echo "== $target: ${seconds}s, $(ls "$corpus/$target" | wc -l) seeds"
  "build-fuzz/fuzz/$target" -max_total_time="$seconds" -runs="$runs" -max_len=65536 -rss_limit_mb=2048 \
    -print_final_stats=1 "$corpus/$target" 2>&1 | grep -E "^stat::number_of_executed_units|^stat::peak_rss|ERROR|SUMMARY|Done" || true
done
rm -rf /dev/shm/scal3r_fuzz_*
