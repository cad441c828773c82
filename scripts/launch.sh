#!/usr/bin/env bash
# Starts N processes of a scal3r command on this machine as one group (what torchrun does for a
# single node): each gets RANK, LOCAL_RANK, WORLD_SIZE, MASTER_ADDR=127.0.0.1 and MASTER_PORT.
# Rank 0's output is shown; rank r's goes to <logs>/rank<r>.log. Ctrl-C stops every rank. The exit
# code is 0 only when every rank exits 0 (else the first non-zero one).
#
#   scripts/launch.sh 2 build/scal3r train --data worlds --init model.safetensors --out run --threads 1
#   scripts/launch.sh --port 29600 --logs /tmp/ranks 2 build/scal3r benchmark --dataset kitti --root KITTI ...
#
# Several machines: run the command on each with WORLD_SIZE = all ranks, RANK = this process's
# global rank and MASTER_ADDR = rank 0's address (README, "Several processes").
set -euo pipefail
port="${MASTER_PORT:-29500}"
logs="."
while [ $# -gt 0 ]; do
  case "$1" in
    --port) port="$2"; shift 2 ;;
    --logs) logs="$2"; shift 2 ;;
    *) break ;;
  esac
done
if [ $# -lt 2 ] || ! [[ "$1" =~ ^[1-9][0-9]*$ ]]; then
  echo "usage: scripts/launch.sh [--port P] [--logs DIR] N COMMAND [ARGS...]" >&2
  exit 2
fi
n="$1"; shift
mkdir -p "$logs"
pids=()
# Each rank in its own session: a Ctrl-C reaches only this script, which passes it on once to every
# rank as SIGTERM (background processes of a script ignore SIGINT; scal3r run / benchmark / train
# treat SIGTERM as SIGINT: the first stops them cleanly with their outputs saved, a second aborts).
trap 'kill -TERM "${pids[@]}" 2>/dev/null || true' INT TERM
for ((r = 0; r < n; r++)); do
  if [ "$r" -eq 0 ]; then
    RANK=0 LOCAL_RANK=0 WORLD_SIZE="$n" MASTER_ADDR=127.0.0.1 MASTER_PORT="$port" setsid "$@" &
  else
    RANK="$r" LOCAL_RANK="$r" WORLD_SIZE="$n" MASTER_ADDR=127.0.0.1 MASTER_PORT="$port" setsid "$@" > "$logs/rank$r.log" 2>&1 &
  fi
  pids+=($!)
done
code=0
for p in "${pids[@]}"; do
  # wait returns early when a trapped signal arrives: wait again until the rank has exited.
  while :; do
    c=0
    wait "$p" || c=$?
    kill -0 "$p" 2>/dev/null || break
  done
  if [ "$code" -eq 0 ] && [ "$c" -ne 0 ]; then code=$c; fi
done
exit "$code"
