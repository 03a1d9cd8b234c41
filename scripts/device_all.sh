#!/usr/bin/env bash
# One device call that does as much as fits: the paper's experiments (scripts/device_paper.sh,
# with a GPU-made checkpoint), then the benchmark sweep (scripts/device_bench.sh) in the time
# left. PAPER_S and BENCH_S are the seconds each stage may take.
#   OUT=... SESSIONS=50 JOBS=7 PAPER_S=330 BENCH_S=200 bash scripts/device_all.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/device}
mkdir -p "$OUT"
source scripts/device_env.sh
export OUT
# stage SECONDS CMD...: run CMD in its own process group; past SECONDS, kill the whole group
# (the parallel runs of a stage must not go on into the next one's timings)
stage() {
  local limit=$1; shift
  local t=$(date +%s)
  setsid "$@" &
  local pid=$!
  ( sleep "$limit"; kill -TERM -- -"$pid" 2>/dev/null; sleep 5; kill -KILL -- -"$pid" 2>/dev/null ) &
  local killer=$!
  wait "$pid"; local rc=$?
  kill "$killer" 2>/dev/null
  kill -KILL -- -"$pid" 2>/dev/null
  echo "stage $*: exit $rc, $(( $(date +%s) - t )) s"
}
GPU_CHECKPOINT=${GPU_CHECKPOINT-1} stage "${PAPER_S:-330}" bash scripts/device_paper.sh
tar czf "$OUT/paper.tar.gz" --exclude=checkpoints -C "$OUT" paper 2>/dev/null
tail -n 60 "$OUT/paper/reproduce.log" 2>/dev/null | grep -v "^started\|warp"
stage "${BENCH_S:-200}" bash scripts/device_bench.sh
[ -d /tmp/bench ] && tar czf "$OUT/bench.tar.gz" -C /tmp bench
ls -la "$OUT"
