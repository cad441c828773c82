#!/usr/bin/env bash
# The architecture sweep of the embedded model (docs/training.md): each preset trains from scratch
# for the same wall-clock budget on the same synthetic worlds, two at a time with one thread each
# (on this 2-core machine one thread per small model is faster than two), then prints parameters,
# samples/s and the validation figures from each train.json.
#   scripts/backbone_sweep.sh SCAL3R DATA_DIR VAL_DIR OUT_DIR MINUTES "preset@WxH preset@WxH ..."
set -euo pipefail
scal3r=$1 data=$2 val=$3 out=$4 minutes=$5 configs=$6
mkdir -p "$out"
run() {
  local preset=${1%@*} res=${1#*@}
  "$scal3r" train --stage backbone --model "$preset" --data "$data" --val-data "$val" --val-batches 4 \
    --out "$out/$preset@$res" --resolution "$res" --batch 8 --samples-per-epoch 800 --epochs 1000 \
    --warmup-epochs 0.25 --lr 2e-4 --min-lr 2e-4 --max-minutes "$minutes" --threads 1 --workers 1 --seed 0 \
    --log-every 20 > "$out/$preset@$res.log" 2>&1
}
set -- $configs
while (($#)); do
  run "$1" & a=$!
  if (($# > 1)); then run "$2" & b=$!; wait $b; shift; fi
  wait $a; shift
done
printf '%-22s %10s %10s %8s %10s %10s %8s\n' config params samples/s steps val_loss AbsRel delta1
for d in "$out"/*@*/; do
  python3 - "$d" <<'PY'
import json, sys, os
d = sys.argv[1]; j = json.load(open(os.path.join(d, "train.json"))); s = j["summary"]
print("%-22s %10d %10.2f %8d %10.4f %10.4f %8.4f" % (os.path.basename(d.rstrip("/")), j["parameters"], s["samples_per_s"],
      s["steps"], s["final_eval"]["loss"], s["final_eval"]["abs_rel"], s["final_eval"]["delta1"]))
PY
done
